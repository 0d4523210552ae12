"""validate_flux: Great Expectations (1.x, ephemeral context, in memory) on the canonical table.

The expectation runner, the check records and the report are the core's (:mod:`pernn.checks`);
this module only says what to expect of a flux table. Every expectation is *critical* (a
failure stops the pipeline with a :class:`~pernn.errors.DataError` naming the file, column, how
many rows and examples) or a *warning* (recorded in the report only):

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
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from pernn import schema
from pernn.checks import Check, ChecksReport, Severity, Spec, log_warnings, range_specs, run_specs
from pernn.checks import report_markdown as checks_markdown
from pernn.flux.config import ValidateConfig

log = logging.getLogger(__name__)

INTERVAL, DT_NEXT, DT_GRID = "_interval_min", "_dt_next_min", "_dt_grid"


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
        specs += range_specs(col, lo, hi, cfg.range_critical_fraction, unit)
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
    """Run every check on ``df`` (does not raise; see :func:`pernn.checks.raise_on_critical`)."""
    checks = timestamp_checks(df, utc_offset_hours)
    if all(c.success for c in checks):
        frame = derived_frame(df, step_minutes)
        specs = build_specs(df, site_id, cfg, step_minutes)
        checks += run_specs(frame, specs, cfg.n_examples, index_column=schema.TIMESTAMP_START)
    report = ValidationReport(source, len(df), checks, column_stats(df), site_id=site_id)
    log_warnings(report, log)
    return report


def report_markdown(report: ValidationReport) -> str:
    """A readable summary: verdict, failed checks with examples, then column coverage."""
    period = []
    if "first_start" in report.stats:
        period.append(f"period: {report.stats['first_start']} .. {report.stats['last_start']}")

    def fmt(v: float | None) -> str:
        return "" if v is None else f"{v:.4g}"

    rows = [
        [col, f"{s['coverage']:.3f}", fmt(s["min"]), fmt(s["max"])]
        for col, s in report.stats.items()
        if isinstance(s, dict)
    ]
    return checks_markdown(
        report,
        report.site_id,
        ["column", "coverage", "min", "max"],
        rows,
        notes=period,
        pct_digits=2,
    )
