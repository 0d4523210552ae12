"""validate_flux: Great Expectations (1.x, ephemeral context, in memory) on the canonical table.

Every expectation is *critical* (a failure stops the pipeline with a
:class:`~pernn.errors.DataError` naming the file, column, how many rows and examples) or a
*warning* (recorded in the report only):

=====================  ========================================================  ==========
check                  what                                                      severity
=====================  ========================================================  ==========
table.rows             at least one row                                          critical
schema.<col>           every canonical column exists, float64 / Int8 / str       critical
time.*                 tz-aware timestamps in the site's UTC offset, none         critical
                       missing, unique, strictly increasing, each interval one
                       step long, rows on the step grid, and at least
                       ``min_regular_fraction`` of row-to-row steps exactly one
                       step (a 60-minute file where 30 was expected fails here)
qc.<col>               SSITC flags in {0, 1, 2}                                  critical
site_id                one value, the site's id                                  critical
range.<col>.critical   more than ``range_critical_fraction`` outside the         critical
                       physical range (a unit error: K for °C, Pa for kPa, ...)
range.<col>            any value outside the physical range                      warning
missing.<col>.critical a required column is (almost) empty                       critical
missing.<col>          more than ``max_missing_fraction`` missing                warning
=====================  ========================================================  ==========

The timestamp dtype checks run in Python before GE (GE 1.24 cannot test tz-aware dtypes); the
step checks run in GE on derived columns (``_interval_min``, ``_dt_next_min``, ``_dt_grid``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import pandas as pd

from pernn import schema
from pernn.errors import DataError
from pernn.flux.config import ValidateConfig

log = logging.getLogger(__name__)

Severity = Literal["critical", "warning"]
INTERVAL, DT_NEXT, DT_GRID = "_interval_min", "_dt_next_min", "_dt_grid"


@dataclass(frozen=True)
class Check:
    """The outcome of one expectation."""

    id: str
    expectation: str
    severity: Severity
    success: bool
    column: str | None = None
    description: str = ""
    unexpected_count: int | None = None
    unexpected_percent: float | None = None
    observed: str | None = None
    examples: list[str] = field(default_factory=list)


META_KEY = "pernn_check"


@dataclass(frozen=True)
class Spec:
    """One expectation to run; its ``meta`` carries ``id`` so results map back to specs."""

    id: str
    severity: Severity
    expectation: Any  # a great_expectations.expectations.Expectation
    description: str

    def __post_init__(self) -> None:
        self.expectation.meta = {META_KEY: self.id}


@dataclass(frozen=True)
class ChecksReport:
    """The outcome of a run of checks on one table (any case study's validation stage)."""

    source: str
    n_rows: int
    checks: list[Check]
    stats: dict[str, Any]
    stage: ClassVar[str] = "validate"  # named in the error a failed critical check raises

    @property
    def critical_failures(self) -> list[Check]:
        return [c for c in self.checks if c.severity == "critical" and not c.success]

    @property
    def warnings(self) -> list[Check]:
        return [c for c in self.checks if c.severity == "warning" and not c.success]

    @property
    def success(self) -> bool:
        return not self.critical_failures

    def _ident(self) -> dict[str, Any]:
        """Identifying fields that lead the JSON report (a subclass adds its own)."""
        return {}

    def to_dict(self) -> dict[str, Any]:
        """The JSON report (a DVC metric): summary numbers first, then every check by id."""
        return {
            **self._ident(),
            "source": self.source,
            "success": self.success,
            "n_rows": self.n_rows,
            "n_checks": len(self.checks),
            "n_critical_failed": len(self.critical_failures),
            "n_warnings": len(self.warnings),
            "stats": self.stats,
            "checks": {
                c.id: {k: v for k, v in asdict(c).items() if k != "id"} for c in self.checks
            },
        }


@dataclass(frozen=True)
class ValidationReport(ChecksReport):
    """A flux table's validation: the checks plus the site they ran on."""

    site_id: str = ""
    stage: ClassVar[str] = "validate_flux"

    def _ident(self) -> dict[str, Any]:
        return {"site_id": self.site_id}


# --- structural checks (Python) -------------------------------------------------------------
def timestamp_checks(df: pd.DataFrame, utc_offset_hours: float) -> list[Check]:
    """Timestamp columns exist, are tz-aware datetimes and carry the site's UTC offset."""
    out: list[Check] = []
    want = pd.Timedelta(hours=utc_offset_hours)
    for col in (schema.TIMESTAMP_START, schema.TIMESTAMP_END):
        if col not in df.columns:
            out.append(
                Check(
                    f"schema.{col}",
                    "pernn.timestamp_dtype",
                    "critical",
                    False,
                    col,
                    "column exists",
                    observed="missing",
                )
            )
            continue
        dtype = df[col].dtype
        ok = isinstance(dtype, pd.DatetimeTZDtype)
        observed = str(dtype)
        if ok:
            tz = dtype.tz
            sample = df[col].dropna()
            offset = tz.utcoffset(sample.iloc[0].to_pydatetime()) if len(sample) else want
            ok = offset == want
        out.append(
            Check(
                f"schema.{col}",
                "pernn.timestamp_dtype",
                "critical",
                ok,
                col,
                f"tz-aware datetime at UTC{utc_offset_hours:+g} h",
                observed=observed,
            )
        )
    return out


def derived_frame(df: pd.DataFrame, step_minutes: int) -> pd.DataFrame:
    """``df`` plus the columns the step expectations look at (minutes, float)."""
    start = df[schema.TIMESTAMP_START]
    extra = pd.DataFrame(
        {
            INTERVAL: (df[schema.TIMESTAMP_END] - start).dt.total_seconds() / 60.0,
            DT_NEXT: start.diff().dt.total_seconds() / 60.0,
        },
        index=df.index,
    )
    offset_min = (start - start.iloc[0]).dt.total_seconds() / 60.0 if len(df) else start
    extra[DT_GRID] = np.mod(np.asarray(offset_min, dtype=float), step_minutes)
    return pd.concat([df, extra], axis=1)


# --- the suite ------------------------------------------------------------------------------
def build_specs(df: pd.DataFrame, site_id: str, cfg: ValidateConfig, step: int) -> list[Spec]:
    """The expectations for ``df`` (value checks only for columns that exist and are numbers)."""
    import great_expectations.expectations as gxe

    specs: list[Spec] = []

    def add(check: str, severity: Severity, expectation: Any, description: str) -> None:
        specs.append(Spec(check, severity, expectation, description))

    ts = schema.TIMESTAMP_START
    add("table.rows", "critical", gxe.ExpectTableRowCountToBeBetween(min_value=1), "a row")
    add("time.not_null", "critical", gxe.ExpectColumnValuesToNotBeNull(column=ts), "no NaT")
    add(
        "time.unique",
        "critical",
        gxe.ExpectColumnValuesToBeUnique(column=ts),
        "no duplicated timestamps",
    )
    add(
        "time.increasing",
        "critical",
        gxe.ExpectColumnValuesToBeIncreasing(column=ts, strictly=True),
        "timestamps sorted, strictly increasing",
    )
    add(
        "time.interval",
        "critical",
        gxe.ExpectColumnValuesToBeInSet(column=INTERVAL, value_set=[float(step)]),
        f"timestamp_end - timestamp_start = {step} min",
    )
    add(
        "time.grid",
        "critical",
        gxe.ExpectColumnValuesToBeInSet(column=DT_GRID, value_set=[0.0]),
        f"every start on the {step}-min grid of the first",
    )
    add(
        "time.regular",
        "critical",
        gxe.ExpectColumnValuesToBeInSet(
            column=DT_NEXT, value_set=[float(step)], mostly=cfg.min_regular_fraction
        ),
        f">= {cfg.min_regular_fraction:.0%} of row-to-row steps are {step} min",
    )
    add(
        "site_id",
        "critical",
        gxe.ExpectColumnValuesToBeInSet(column=schema.SITE_ID, value_set=[site_id]),
        f"site_id is {site_id}",
    )
    for col in schema.FLUX_TABLE_COLUMNS[2:]:
        add(f"schema.{col}.exists", "critical", gxe.ExpectColumnToExist(column=col), "the column")
    for col, unit in schema.FLUX_COLUMNS.items():
        if col not in df.columns:
            continue
        add(
            f"schema.{col}.dtype",
            "critical",
            gxe.ExpectColumnValuesToBeInTypeList(column=col, type_list=["float64"]),
            "float64 (numbers, NaN where missing)",
        )
        if not pd.api.types.is_float_dtype(df[col]):
            continue  # the values of a column that is not numeric are not checked further
        lo, hi = schema.PHYSICAL_RANGES[col]
        bad = cfg.range_critical_fraction
        add(
            f"range.{col}.critical",
            "critical",
            gxe.ExpectColumnValuesToBeBetween(
                column=col, min_value=lo, max_value=hi, mostly=1.0 - bad
            ),
            f"at most {bad:.1%} outside {lo:g}..{hi:g} {unit} (else a unit error)",
        )
        add(
            f"range.{col}",
            "warning",
            gxe.ExpectColumnValuesToBeBetween(column=col, min_value=lo, max_value=hi),
            f"within {lo:g}..{hi:g} {unit}",
        )
        if col in cfg.required_columns:
            cover = cfg.min_required_coverage
            add(
                f"missing.{col}.critical",
                "critical",
                gxe.ExpectColumnValuesToNotBeNull(column=col, mostly=cover),
                f"a required column, at least {cover:.0%} present",
            )
        most = cfg.max_missing_fraction
        add(
            f"missing.{col}",
            "warning",
            gxe.ExpectColumnValuesToNotBeNull(column=col, mostly=1.0 - most),
            f"at most {most:.0%} missing",
        )
    for col in schema.FLUX_QC_COLUMNS:
        if col not in df.columns:
            continue
        add(
            f"schema.{col}.dtype",
            "critical",
            gxe.ExpectColumnValuesToBeInTypeList(column=col, type_list=["Int8Dtype"]),
            "nullable Int8",
        )
        add(
            f"qc.{col}",
            "critical",
            gxe.ExpectColumnValuesToBeInSet(column=col, value_set=[0, 1, 2]),
            "SSITC flags 0, 1, 2",
        )
    return specs


def _examples(result: dict[str, Any], column: str | None, n: int) -> list[str]:
    out = []
    for item in (result.get("partial_unexpected_index_list") or [])[:n]:
        if isinstance(item, dict):
            ts = item.get(schema.TIMESTAMP_START)
            label = ts.strftime("%Y-%m-%d %H:%M") if isinstance(ts, pd.Timestamp) else str(ts)
            value = item.get(column) if column else None
            out.append(
                f"{label}: {_fmt(value)}" if column and column != schema.TIMESTAMP_START else label
            )
    if not out:
        out = [_fmt(v) for v in (result.get("partial_unexpected_list") or [])[:n]]
    return out


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):g}"
    if isinstance(value, pd.Timestamp):
        return value.strftime("%Y-%m-%d %H:%M")
    return repr(value.item() if isinstance(value, np.generic) else value)


def _batch(frame: pd.DataFrame) -> Any:
    os.environ.setdefault("GX_ANALYTICS_ENABLED", "false")
    import great_expectations as gx
    from great_expectations.data_context.types.base import ProgressBarsConfig

    # GE pins this logger to INFO ("Created temporary directory ... for ephemeral docs site")
    logging.getLogger("great_expectations.data_context.types.base").setLevel(logging.WARNING)
    context = gx.get_context(mode="ephemeral")
    context.variables.progress_bars = ProgressBarsConfig(globally=False)
    return (
        context.data_sources.add_pandas("pandas")
        .add_dataframe_asset("flux")
        .add_batch_definition_whole_dataframe("all")
        .get_batch(batch_parameters={"dataframe": frame})
    )


def _validate(batch: Any, specs: Sequence[Spec], result_format: Any) -> dict[str, Any]:
    """GE results of ``specs`` on ``batch``, by spec id."""
    import great_expectations as gx

    suite = gx.ExpectationSuite(name="flux", expectations=[s.expectation for s in specs])
    result = batch.validate(suite, result_format=result_format)
    return {str((r.expectation_config.meta or {}).get(META_KEY)): r for r in result.results}


def run_specs(frame: pd.DataFrame, specs: Sequence[Spec], n_examples: int) -> list[Check]:
    """Validate ``frame`` against every spec; one :class:`Check` per spec.

    One fast pass (GE's BASIC result format), then the failed value checks again with the
    timestamps of example rows (GE's index lookup is slow, so only where it is needed; missing
    values need no examples)."""
    batch = _batch(frame)
    results = _validate(batch, specs, "BASIC")
    failed = [
        s
        for s in specs
        if s.id in results
        and not results[s.id].success
        and "column" in results[s.id].expectation_config.kwargs
        and results[s.id].expectation_config.type != "expect_column_values_to_not_be_null"
    ]
    if failed and schema.TIMESTAMP_START in frame.columns:
        fmt = {
            "result_format": "SUMMARY",
            "unexpected_index_column_names": [schema.TIMESTAMP_START],
            "partial_unexpected_count": n_examples,
        }
        results.update(_validate(batch, failed, fmt))
    checks: list[Check] = []
    for spec in specs:
        r = results.get(spec.id)
        if r is None:  # pragma: no cover - GE dropped an expectation
            continue
        res = dict(r.result or {})
        column = r.expectation_config.kwargs.get("column")
        exc = (r.exception_info or {}).get("exception_message") if r.exception_info else None
        observed = res.get("observed_value")
        checks.append(
            Check(
                id=spec.id,
                expectation=r.expectation_config.type,
                severity=spec.severity,
                success=bool(r.success),
                column=column,
                description=spec.description,
                unexpected_count=res.get("unexpected_count"),
                unexpected_percent=res.get("unexpected_percent"),
                observed=str(exc or observed) if (exc or observed is not None) else None,
                examples=[] if r.success else _examples(res, column, n_examples),
            )
        )
    return checks


def column_stats(df: pd.DataFrame) -> dict[str, Any]:
    stats: dict[str, Any] = {}
    n = max(len(df), 1)
    for col in (*schema.FLUX_COLUMNS, *schema.FLUX_QC_COLUMNS):
        if col not in df.columns or not pd.api.types.is_numeric_dtype(df[col]):
            continue
        s = df[col].astype("float64")
        stats[col] = {
            "coverage": float(s.notna().sum() / n),
            "min": float(s.min()) if s.notna().any() else None,
            "max": float(s.max()) if s.notna().any() else None,
        }
    if len(df) and isinstance(df[schema.TIMESTAMP_START].dtype, pd.DatetimeTZDtype):
        start = df[schema.TIMESTAMP_START]
        stats["first_start"] = start.min().isoformat()
        stats["last_start"] = start.max().isoformat()
    return stats


def validate_table(
    df: pd.DataFrame,
    site_id: str,
    utc_offset_hours: float,
    step_minutes: int,
    cfg: ValidateConfig,
    source: str = "<table>",
) -> ValidationReport:
    """Run every check on ``df`` (does not raise; see :func:`raise_on_critical`)."""
    checks = timestamp_checks(df, utc_offset_hours)
    if all(c.success for c in checks):
        frame = derived_frame(df, step_minutes)
        checks += run_specs(frame, build_specs(df, site_id, cfg, step_minutes), cfg.n_examples)
    report = ValidationReport(source, len(df), checks, column_stats(df), site_id=site_id)
    for c in report.warnings:
        log.warning("%s: %s: %s (%s rows)", source, c.id, c.description, c.unexpected_count)
    return report


def raise_on_critical(report: ChecksReport, report_md: str | Path | None = None) -> None:
    """A :class:`DataError` for the first failed critical check (the others are counted)."""
    failed = report.critical_failures
    if not failed:
        return
    first = failed[0]
    tail = []
    if len(failed) > 1:
        tail.append(f"{len(failed) - 1} more critical check(s) failed")
    if report_md is not None:
        tail.append(f"see {report_md}")
    raise DataError(
        report.source,
        f"{report.stage}: {first.id} failed",
        column=first.column,
        n_rows=first.unexpected_count,
        examples=first.examples or ([first.observed] if first.observed else None),
        expected="; ".join([first.description, *tail]),
    )


def report_markdown(report: ValidationReport) -> str:
    """A readable summary: verdict, failed checks with examples, then column coverage."""
    verdict = "PASSED" if report.success else "FAILED"
    lines = [
        f"# Validation of {report.site_id}: {verdict}",
        "",
        f"- source: `{report.source}`",
        f"- rows: {report.n_rows}",
        f"- checks: {len(report.checks)}, critical failures: {len(report.critical_failures)}, "
        f"warnings: {len(report.warnings)}",
    ]
    if "first_start" in report.stats:
        lines.append(f"- period: {report.stats['first_start']} .. {report.stats['last_start']}")
    for title, items in (
        ("Critical failures", report.critical_failures),
        ("Warnings", report.warnings),
    ):
        lines += ["", f"## {title}", ""]
        if not items:
            lines.append("none")
        for c in items:
            n = "" if c.unexpected_count is None else f", {c.unexpected_count} rows"
            pct = "" if c.unexpected_percent is None else f" ({c.unexpected_percent:.2f} %)"
            ex = f"; e.g. {', '.join(c.examples[:5])}" if c.examples else ""
            obs = f"; observed {c.observed}" if c.observed and not c.examples else ""
            lines.append(f"- `{c.id}`: expected {c.description}{n}{pct}{ex}{obs}")
    lines += [
        "",
        "## Columns",
        "",
        "| column | coverage | min | max |",
        "| --- | --- | --- | --- |",
    ]
    for col, s in report.stats.items():
        if isinstance(s, dict):
            fmt = lambda v: "" if v is None else f"{v:.4g}"  # noqa: E731
            lines.append(f"| {col} | {s['coverage']:.3f} | {fmt(s['min'])} | {fmt(s['max'])} |")
    return "\n".join(lines) + "\n"
