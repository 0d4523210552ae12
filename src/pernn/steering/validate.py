"""validate_torcs: Great Expectations (1.x, ephemeral, in memory) on the canonical tick table.

The expectation runner, the check records and the report are the core's (:mod:`pernn.checks`);
this module only says what to expect of driving logs.
Every check is *critical* (a failure stops the pipeline with a :class:`~pernn.errors.DataError`
naming the check, column, number of rows and examples) or a *warning* (reported only):

======================  =====================================================  ==========
check                   what                                                   severity
======================  =====================================================  ==========
table.rows              at least one row                                       critical
columns.recorded        every sensor, action and the race clock recorded by    critical
                        every log (ingest_torcs leaves what a foreign log
                        lacks missing and records it; named with its source)
schema.<col>            every canonical column exists; sensors are float64     critical
missing.<col>           no missing value in any id, sensor or action column    critical
ids.*                   scenario among the configured ones; category road,     critical
                        dirt or oval
time.increasing         race time strictly increasing within each episode      critical
time.regular            row-to-row steps of one robot tick (20-22 ms)          warning
range.track_k           range finders in 0..200 m or exactly -1 (off track)    critical
track.all_or_none       all 19 finders at -1 together (SCR's off-track)        warning
range.opponents_k       0..200 m                                               critical
range.angle             abs(angle) <= pi                                       critical
range.steer, accel ..   steering in [-1, 1]; pedals and clutch in [0, 1];      critical
                        gear -1..6, gear command -1..7 (berniw requests a 7th
                        gear that car1-trb1 does not have; TORCS ignores it)
range.speed*, rpm, ..   plausible magnitudes (more than                        critical /
                        ``range_critical_fraction`` outside: a unit error)     warning
======================  =====================================================  ==========

Per-episode time steps and the finder checks run on derived columns (``_dt_next_s``,
``_finders_in_gap``, ``_finders_off``), as the flux validation does for its time grid.

The report records a content hash of the table it checked (``table_digest``, see
:func:`table_digest`): ``pernn steering clean`` cleans only a table whose validation passed
(:func:`pernn.steering.clean.require_validated`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from pernn.checks import Check, ChecksReport, Severity, Spec, log_warnings, range_specs, run_specs
from pernn.checks import raise_on_critical as raise_on_critical  # for stages.run_validate
from pernn.checks import report_markdown as checks_markdown
from pernn.steering import columns as sc
from pernn.steering.config import ValidateConfig

log = logging.getLogger(__name__)

DT_NEXT, IN_GAP, OFF = "_dt_next_s", "_finders_in_gap", "_finders_off"
CATEGORIES = ("road", "dirt", "oval")
ID_STRINGS = (sc.SOURCE, sc.SCENARIO, sc.TRACK, sc.CATEGORY, sc.EPISODE_ID)
REQUIRED = (*sc.ID_COLUMNS, sc.TIME, sc.LAP, *sc.SCR_NAMES)


@dataclass(frozen=True)
class TorcsValidationReport(ChecksReport):
    """The TORCS table's validation: the shared report and the digest of the table checked."""

    table_digest: str = ""
    stage: ClassVar[str] = "validate_torcs"

    def _ident(self) -> dict[str, Any]:
        return {"table_digest": self.table_digest}


def table_digest(df: pd.DataFrame) -> str:
    """sha256 over the column names, dtypes and every value of ``df`` (row order included;
    ~1 s per million rows): the same for the same table however it was stored."""
    h = hashlib.sha256(json.dumps([[str(c), str(t)] for c, t in df.dtypes.items()]).encode())
    h.update(pd.util.hash_pandas_object(df, index=False).to_numpy().tobytes())
    return h.hexdigest()


def recorded_check(df: pd.DataFrame) -> Check:
    """``columns.recorded``: the value columns some logs did not record (absent at ingest),
    named with their sources (the check no expectation can make: it reads the ingest's
    record in ``df.attrs``)."""
    values = [sc.TIME, sc.LAP, *sc.SCR_NAMES]
    missing = sc.unrecorded(df, values)
    cols = [c for c in missing if c in df.columns]
    if len(cols) < len(missing):
        rows = len(df)
    else:
        rows = int(df[cols].isna().any(axis=1).sum()) if cols else 0
    return Check(
        id="columns.recorded",
        expectation="pernn_columns_recorded",
        severity="critical",
        success=not missing,
        column=sc.compact(list(missing)) if missing else None,
        description="every sensor, action and race-clock column recorded by every log "
        "(what a log lacks cannot be checked here nor used by clean_torcs and split_steering: "
        "map it in ingest_torcs.sources[].columns, or leave such logs out)",
        unexpected_count=rows if missing else 0,
        examples=sc.by_place(missing),
    )


def derived_frame(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` plus the per-episode time step to the next tick and per-row finder counts."""
    extra: dict[str, Any] = {}
    if {sc.TIME, sc.EPISODE_ID} <= set(df.columns):
        t = df[sc.TIME].to_numpy(dtype=np.float64)
        ep = df[sc.EPISODE_ID].to_numpy()
        same = np.r_[ep[1:] == ep[:-1], False]
        extra[DT_NEXT] = np.where(same, np.r_[np.diff(t), np.nan], np.nan)
    finders = [c for c in sc.TRACK_FINDERS if c in df.columns]
    if finders and all(pd.api.types.is_float_dtype(df[c]) for c in finders):
        f = df[finders].to_numpy(dtype=np.float64)
        extra[IN_GAP] = ((f > -1.0) & (f < 0.0)).sum(axis=1)
        extra[OFF] = (f == -1.0).sum(axis=1)
    return df.assign(**extra) if extra else df


def _ranges(cfg: ValidateConfig) -> dict[str, tuple[float, float, Severity]]:
    """column -> (min, max, severity of *any* value outside); a share above
    ``range_critical_fraction`` is always critical."""
    v, r = cfg.max_speed_kmh, cfg.max_rpm
    out: dict[str, tuple[float, float, Severity]] = {
        sc.ANGLE: (-math.pi, math.pi, "critical"),
        sc.STEER: (-1.0, 1.0, "critical"),
        "accel": (0.0, 1.0, "critical"),
        "brake": (0.0, 1.0, "critical"),
        "clutch": (0.0, 1.0, "critical"),
        "gear": (-1.0, 6.0, "critical"),
        "gear_cmd": (-1.0, 7.0, "critical"),  # berniw asks for 7th on car1-trb1's 6 gears
        "speedX": (-v, v, "warning"),
        "speedY": (-v, v, "warning"),
        "speedZ": (-v, v, "warning"),
        "rpm": (0.0, r, "warning"),
        sc.DAMAGE: (0.0, 1e5, "warning"),
        "fuel": (0.0, 1e3, "warning"),
        sc.DIST_RACED: (0.0, 1e6, "warning"),
    }
    for c in sc.TRACK_FINDERS:
        out[c] = (-1.0, 200.0, "critical")
    for c in sc.OPPONENTS:
        out[c] = (0.0, 200.0, "critical")
    return out


def build_specs(df: pd.DataFrame, cfg: ValidateConfig) -> list[Spec]:
    import great_expectations.expectations as gxe

    specs: list[Spec] = []

    def add(check: str, severity: Severity, expectation: Any, description: str) -> None:
        specs.append(Spec(check, severity, expectation, description))

    add("table.rows", "critical", gxe.ExpectTableRowCountToBeBetween(min_value=1), "a row")
    for col in REQUIRED:
        add(f"schema.{col}", "critical", gxe.ExpectColumnToExist(column=col), "the column")
    present = [c for c in REQUIRED if c in df.columns]
    for col in present:
        add(
            f"missing.{col}",
            "critical",
            gxe.ExpectColumnValuesToNotBeNull(column=col),
            "no missing value",
        )
    for col in (sc.TIME, *sc.SCR_NAMES):
        if col in df.columns:
            add(
                f"schema.{col}.dtype",
                "critical",
                gxe.ExpectColumnValuesToBeInTypeList(column=col, type_list=["float64"]),
                "float64",
            )
    if sc.SCENARIO in df.columns:
        add(
            "ids.scenario",
            "critical",
            gxe.ExpectColumnValuesToBeInSet(column=sc.SCENARIO, value_set=list(cfg.scenarios)),
            f"scenario in {list(cfg.scenarios)}",
        )
    if sc.CATEGORY in df.columns:
        add(
            "ids.category",
            "critical",
            gxe.ExpectColumnValuesToBeInSet(column=sc.CATEGORY, value_set=list(CATEGORIES)),
            f"category in {list(CATEGORIES)}",
        )
    if DT_NEXT in df.columns:
        lo, hi = cfg.tick_s
        add(
            "time.increasing",
            "critical",
            gxe.ExpectColumnValuesToBeBetween(column=DT_NEXT, min_value=0.0, strict_min=True),
            "race time strictly increasing within each episode",
        )
        add(
            "time.regular",
            "warning",
            gxe.ExpectColumnValuesToBeBetween(
                column=DT_NEXT, min_value=lo, max_value=hi, mostly=cfg.min_regular_fraction
            ),
            f">= {cfg.min_regular_fraction:.0%} of steps one robot tick ({lo:g}..{hi:g} s)",
        )
    if IN_GAP in df.columns:
        add(
            "track.finders",
            "critical",
            gxe.ExpectColumnValuesToBeBetween(column=IN_GAP, min_value=0, max_value=0),
            "no range finder between -1 and 0 m (valid: 0..200 m, or exactly -1 off track)",
        )
        add(
            "track.all_or_none",
            "warning",
            gxe.ExpectColumnValuesToBeInSet(column=OFF, value_set=[0, len(sc.TRACK_FINDERS)]),
            "all finders at -1 together (off track) or none",
        )
    for col, (lo, hi, severity) in _ranges(cfg).items():
        if col in df.columns and pd.api.types.is_float_dtype(df[col]):
            specs += range_specs(col, lo, hi, cfg.range_critical_fraction, outside=severity)
    return specs


def column_stats(df: pd.DataFrame) -> dict[str, Any]:
    stats: dict[str, Any] = {}
    for col in (sc.TIME, sc.ANGLE, sc.TRACK_POS, "speedX", sc.STEER, sc.DAMAGE):
        if col in df.columns and pd.api.types.is_numeric_dtype(df[col]) and len(df):
            s = df[col]
            stats[col] = {"min": float(s.min()), "max": float(s.max()), "mean": float(s.mean())}
    if sc.EPISODE_ID in df.columns:
        stats["episodes"] = int(df[sc.EPISODE_ID].nunique())
    if sc.TRACK in df.columns:
        stats["tracks"] = int(df[sc.TRACK].nunique())
    if sc.SCENARIO in df.columns:
        stats["rows_by_scenario"] = {
            str(k): int(v) for k, v in df[sc.SCENARIO].value_counts().items()
        }
    return stats


def validate_table(
    df: pd.DataFrame, cfg: ValidateConfig, source: str = "<table>"
) -> TorcsValidationReport:
    """Run every check (does not raise; see :func:`raise_on_critical`)."""
    frame = derived_frame(df)
    checks = [recorded_check(df)] + [
        _name_finders(c, df, cfg.n_examples)
        for c in run_specs(frame, build_specs(frame, cfg), cfg.n_examples)
    ]
    report = TorcsValidationReport(
        source, len(df), checks, column_stats(df), table_digest=table_digest(df)
    )
    log_warnings(report, log)
    return report


def _name_finders(check: Check, df: pd.DataFrame, n: int) -> Check:
    """A failed finder-gap check names the finder columns and rows instead of the derived
    count column."""
    if check.id != "track.finders" or check.success:
        return check
    f = df[sc.TRACK_FINDERS]
    bad = (f > -1.0) & (f < 0.0)
    cols = [c for c in sc.TRACK_FINDERS if bool(bad[c].any())]
    rows = np.flatnonzero(bad.any(axis=1).to_numpy())
    examples = []
    for i in rows[:n]:
        col = next(c for c in cols if bool(bad[c].iloc[i]))
        ep = df[sc.EPISODE_ID].iloc[i] if sc.EPISODE_ID in df else "?"
        tick = df[sc.TICK].iloc[i] if sc.TICK in df else i
        examples.append(f"{ep} tick {tick}: {col} = {float(f[col].iloc[i]):g}")
    return replace(check, column=", ".join(cols), examples=examples)


def report_markdown(report: TorcsValidationReport) -> str:
    """A readable summary: verdict, failed checks with examples, then column ranges."""
    rows = [
        [col, f"{s['min']:.4g}", f"{s['max']:.4g}", f"{s['mean']:.4g}"]
        for col, s in report.stats.items()
        if isinstance(s, dict) and "min" in s
    ]
    counts = {k: report.stats.get(k, "–") for k in ("episodes", "tracks")}
    return checks_markdown(
        report,
        "the TORCS driving logs",
        ["column", "min", "max", "mean"],
        rows,
        counts=counts,
        pct_digits=3,
    )
