"""The daytime partitioning against its references (stage ``report_partition``,
reports/partitioning.md).

Per site and calendar year: the pipeline's GPP_DT and Reco_DT annual sums (from each year's
first measured NEE, ``partition_day_flux``'s report), the number of fitted windows and the
window medians of alpha, beta0, k, rb (R_ref at 15 °C) and E0, beside a published reference of
the same method where the repository has one (``references/flux/<site>/reddyproc_daytime.csv``,
see references/README.md), with the relative differences. A site without a reference gets its
own numbers and a line saying so.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from pernn.errors import DataError

REFERENCE_FILE = "reddyproc_daytime.csv"
REFERENCE_COLUMNS = (
    "year",
    "gpp_dt_gc_m2",
    "reco_dt_gc_m2",
    "windows",
    "median_alpha",
    "median_beta0",
    "median_k",
    "median_rref",
    "median_e0",
)
# reference column -> (the stage report's block key, table label, digits)
COMPARED = {
    "gpp_dt_gc_m2": ("gpp_dt_gc_m2", "GPP_DT (g C m-2)", 0),
    "reco_dt_gc_m2": ("reco_dt_gc_m2", "Reco_DT (g C m-2)", 0),
    "windows": ("n_windows_fitted", "windows", 0),
    "median_alpha": ("median_alpha", "alpha", 4),
    "median_beta0": ("median_beta0_umol_m2_s", "beta0", 1),
    "median_k": ("median_k_hpa", "k", 4),
    "median_rref": ("median_rb_umol_m2_s", "rb", 2),
    "median_e0": ("median_e0_k", "E0 (K)", 1),
}
GROUPS = (
    ("Annual sums and fitted windows", ("gpp_dt_gc_m2", "reco_dt_gc_m2", "windows")),
    (
        "Window medians",
        ("median_alpha", "median_beta0", "median_k", "median_rref", "median_e0"),
    ),
)
SUMS = ("gpp_dt_gc_m2", "reco_dt_gc_m2")  # the bar of the parity test: within 5 %


def read_reference(path: Path) -> pd.DataFrame:
    """A reference CSV (:data:`REFERENCE_COLUMNS`, one row per calendar year, numbers)."""
    try:
        ref = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise DataError(path, f"not a readable CSV: {exc}") from None
    missing = [c for c in REFERENCE_COLUMNS if c not in ref.columns]
    if missing:
        raise DataError(
            path, f"missing columns {missing}", expected=f"columns {list(REFERENCE_COLUMNS)}"
        )
    for col in REFERENCE_COLUMNS:
        values = pd.to_numeric(ref[col], errors="coerce")
        bad = values.isna() & ref[col].notna()
        if bad.any():
            row = int(bad.to_numpy().nonzero()[0][0])
            raise DataError(
                path,
                f"line {row + 2}: {ref[col].iloc[row]!r} is not a number",
                column=col,
            )
        ref[col] = values
    if ref["year"].duplicated().any():
        raise DataError(path, "a year appears twice", column="year")
    ref["year"] = ref["year"].astype(int)
    return ref.set_index("year")


def read_day_report(path: Path) -> dict[str, Any]:
    """``partition_day_flux``'s JSON report (site, per-year blocks, annual sums)."""
    try:
        report = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DataError(path, f"not a readable JSON report: {exc}") from None
    for key in ("site", "blocks", "annual_sums"):
        if key not in report:
            raise DataError(path, f"no {key!r} key", expected="partition_day_flux's report")
    return dict(report)


def compare(report: Mapping[str, Any], reference: pd.DataFrame | None) -> pd.DataFrame:
    """One row per calendar year of ``report`` (and of ``reference``): the pipeline's value of
    each compared quantity, the reference's and the relative difference (NaN where either is
    missing). Sums from each year's first measured NEE (``annual_sums``)."""
    years = sorted(
        {int(y) for y in report["blocks"]} | set(reference.index if reference is not None else ())
    )
    rows = []
    for year in years:
        block = report["blocks"].get(str(year), {})
        sums = report["annual_sums"].get(str(year), {})
        rec: dict[str, Any] = {"year": year}
        for col, (key, _, _) in COMPARED.items():
            ours = sums.get(key, block.get(key)) if col in SUMS else block.get(key)
            ours = float(ours) if ours is not None else math.nan
            ref = (
                float(reference.at[year, col])
                if reference is not None and year in reference.index
                else math.nan
            )
            rec[col] = ours
            rec[f"{col}_ref"] = ref
            rec[f"{col}_rel"] = (ours - ref) / abs(ref) if ref and math.isfinite(ref) else math.nan
        rows.append(rec)
    return pd.DataFrame(rows)


def _fmt(v: float, digits: int) -> str:
    return "–" if not math.isfinite(v) else f"{v:,.{digits}f}"


def _rel(v: float) -> str:
    return "–" if not math.isfinite(v) else f"{100 * v:+.1f} %"


def site_markdown(site: str, table: pd.DataFrame, has_reference: bool) -> list[str]:
    lines = [f"## {site}", ""]
    if not has_reference:
        lines += [
            f"No published reference for {site} in references/flux/{site}/: the pipeline's "
            "numbers alone.",
            "",
        ]
    for title, cols in GROUPS:
        head = ["year"]
        for col in cols:
            label = COMPARED[col][1]
            head += [label, "REddyProc", "Δ"] if has_reference else [label]
        lines += [f"{title}:", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for _, r in table.iterrows():
            cells = [str(int(r["year"]))]
            for col in cols:
                digits = COMPARED[col][2]
                cells.append(_fmt(r[col], digits))
                if has_reference:
                    cells += [_fmt(r[f"{col}_ref"], digits), _rel(r[f"{col}_rel"])]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if has_reference:
        worst = max(
            (
                abs(r[f"{c}_rel"])
                for _, r in table.iterrows()
                for c in SUMS
                if math.isfinite(r[f"{c}_rel"])
            ),
            default=math.nan,
        )
        lines += [
            f"Largest difference of an annual sum from the reference: {_rel(worst).lstrip('+')} "
            "(the parity test's bar: 5 %).",
        ]
    return [*lines, ""]


def report_markdown(sites: Mapping[str, tuple[pd.DataFrame, bool]], commit: str) -> str:
    lines = [
        "# Daytime partitioning against its references",
        "",
        f"Generated by `dvc repro report_partition` at commit {commit}. The daytime "
        "partitioning (`partition_day_flux`, Lasslop et al. 2010 as REddyProc 1.3.3's "
        "`sGLFluxPartition`, docs/partitioning.md) per calendar year: annual sums from the "
        "year's first measured NEE, fitted windows, window medians (rb: R_ref at 15 °C). "
        "References: references/README.md. Δ: (pipeline − reference) / reference.",
        "",
    ]
    for site, (table, has_ref) in sites.items():
        lines += site_markdown(site, table, has_ref)
    return "\n".join(lines)


def run_report(
    params: Mapping[str, Any], day_reports: Sequence[Path], references: Path, out: Path
) -> str:
    """Stage ``report_partition``: every site of ``flux_sites`` must have its report among
    ``day_reports`` (the stage's dependencies), else a clear error; writes ``out``."""
    from pernn import io
    from pernn.config import get_section
    from pernn.errors import ConfigError
    from pernn.tracking import git_commit

    by_site = {}
    for path in day_reports:
        report = read_day_report(path)
        by_site[str(report["site"])] = report
    sites = list(get_section(params, "flux_sites"))
    missing = [s for s in sites if s not in by_site]
    if missing:
        raise ConfigError(
            f"report_partition: no partition_day_flux report for {missing} (given: "
            f"{[str(p) for p in day_reports]}); add reports/flux/<site>/partition_day.json to "
            "the stage's deps and --day-report options in dvc.yaml"
        )
    tables = {}
    for site in sites:
        ref_path = Path(references) / site / REFERENCE_FILE
        reference = read_reference(ref_path) if ref_path.is_file() else None
        tables[site] = (compare(by_site[site], reference), reference is not None)
    text = report_markdown(tables, git_commit())
    io.write_text(text, out)
    return text
