"""Nighttime flux partitioning as REddyProc's ``sMRFluxPartition`` (Reichstein et al. 2005).

Per block (a calendar year by default, or the whole record):

1. Night: ``Rg <= 10 W m-2`` and potential radiation ``== 0`` (REddyProc), or ``Rg < 20``
   (the paper). Night NEE with a valid air temperature is the respiration sample.
2. E0: windows of ``2 * 7 + 1`` days centred every 5 days (REddyProc's day counter); a window
   is fitted when it has at least 7 points and a temperature range of at least 5 K. Each fit is
   REddyProc's ``fOptimSingleE0``: non-linear least squares of (rb, E0), residuals outside the
   5th..95th percentiles dropped, refit. A window is accepted when ``E0 - SE > 30 K`` and
   ``E0 + SE < 450 K``; the block's E0 is the mean of the 3 accepted windows with the smallest SE
   (rounded to 0.01 K). Fewer than 3 accepted windows: REddyProc aborts the partitioning; we
   raise :class:`~pernn.errors.DataError` naming the file and year, or, with
   ``e0_fallback: record``, use the E0 of the whole record and flag it.
3. rb: windows of ``2 * 3 + 1`` days every 4 days, E0 fixed, linear regression through the
   origin (at least 3 points); negative rb rejected. Each estimate sits at the mean position of
   its points; linear interpolation in between, constant (nearest) before the first and after
   the last.
4. Reco = LT(rb, E0, Ta) at every half hour with an air temperature; GPP = Reco - NEE.

Everything inside is Kelvin; the input table carries °C (``ta_degc``).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import io, schema
from pernn.errors import DataError
from pernn.flux import lloyd_taylor as lt
from pernn.flux.partition_config import PartitionConfig
from pernn.flux.readers import site_meta_from_attrs
from pernn.flux.solar import local_standard_time, potential_radiation_for_intervals

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

REQUIRED_COLUMNS = (schema.TIMESTAMP_START, schema.NEE, schema.TA, schema.SW_IN)

# Window status values (the per-window table and the report count them).
E0_ACCEPTED = "accepted"
E0_REJECTIONS = (
    "too_few_points",
    "temp_range_too_small",
    "fit_failed",
    "trimmed_fit_failed",
    "e0_out_of_bounds",
    "rel_se_too_large",
)
RB_OK = "ok"
RB_REJECTIONS = ("too_few_points", "negative_rb")

# Row flags.
E0_FROM_YEAR = "fit_year"
E0_FROM_RECORD = "fit_record"
E0_FALLBACK_RECORD = "fallback_record"
RB_WINDOW = "window_fit"
RB_INTERPOLATED = "interpolated"
RB_EXTRAPOLATED = "extrapolated_nearest"
RB_NONE = "none"
E0_NONE = "none"


@dataclass(frozen=True)
class PartitionResult:
    """``table``: the input rows plus the partitioning columns; ``windows``: one row per E0 or rb
    window; ``summary``: the JSON report (per block E0, rb, Reco and window counts)."""

    table: pd.DataFrame
    windows: pd.DataFrame
    summary: dict[str, Any]


@dataclass(frozen=True)
class _Block:
    """Rows of one partitioning block, in time order, with REddyProc's day counter."""

    name: str
    rows: IntArray  # positions in the full table
    pos: IntArray  # half-hour index from local midnight of the block's first day
    day: IntArray  # REddyProc DayCounter: (pos + 1) // steps_per_day
    max_day: int
    origin: pd.Timestamp  # local midnight of the first day (naive local standard time)
    step_min: float  # minutes per row


# --------------------------------------------------------------------------------------------
# public API


def night_mask(rg: FloatArray, potrad: FloatArray, rule: str) -> NDArray[np.bool_]:
    """Night flag from global radiation (W m-2) and potential radiation (W m-2).

    ``reddyproc``: ``Rg <= 10 and PotRad == 0``; ``paper``: ``Rg < 20``. Missing Rg is day (as
    REddyProc, where the NA propagates and the record is not used)."""
    with np.errstate(invalid="ignore"):
        if rule == "reddyproc":
            return np.asarray((rg <= 10.0) & (potrad == 0.0))
        if rule == "paper":
            return np.asarray(rg < 20.0)
    raise ValueError(f"unknown night rule {rule!r}")


def partition_nee(
    df: pd.DataFrame,
    site: schema.SiteMeta,
    cfg: PartitionConfig,
    source: str | Path = "<table>",
) -> PartitionResult:
    """Partition half-hourly NEE into Reco and GPP (see the module docstring)."""
    check_input(df, source)
    n = len(df)
    ts_start = df[schema.TIMESTAMP_START]
    step_min = _step_minutes(df, source)
    spd = round(24 * 60 / step_min)
    ts_end = (
        df[schema.TIMESTAMP_END]
        if schema.TIMESTAMP_END in df.columns
        else ts_start + pd.Timedelta(minutes=step_min)
    )
    potrad = potential_radiation_for_intervals(
        ts_start, ts_end, site.latitude, site.longitude, site.utc_offset_hours, cfg.use_solar_time
    )
    rg = df[schema.SW_IN].to_numpy(dtype=np.float64, na_value=np.nan)
    nee = df[schema.NEE].to_numpy(dtype=np.float64, na_value=np.nan)
    t_k = df[schema.TA].to_numpy(dtype=np.float64, na_value=np.nan) + schema.ZERO_CELSIUS_K
    is_night = night_mask(rg, potrad, cfg.night_rule)
    sample = is_night & np.isfinite(nee) & np.isfinite(t_k)
    local = local_standard_time(ts_start, site.utc_offset_hours).reset_index(drop=True)
    minutes = _minutes(local)

    e0 = np.full(n, np.nan)
    e0_src = np.full(n, E0_NONE, dtype=object)
    rb = np.full(n, np.nan)
    rb_src = np.full(n, RB_NONE, dtype=object)
    tables: list[pd.DataFrame] = []
    blocks_summary: dict[str, Any] = {}
    merged_years: dict[str, list[str]] = {}

    record_block = _make_block("record", np.arange(n), local, minutes, step_min, spd)
    record_e0: dict[str, Any] | None = None

    def get_record_e0() -> dict[str, Any]:
        nonlocal record_e0
        if record_e0 is None:
            record_e0 = _e0_for_block(record_block, t_k, nee, sample, cfg)
            tables.append(record_e0["windows"])
        return record_e0

    if cfg.e0_scope == "record":
        blocks = [record_block]
    else:
        groups = _year_groups(local.dt.year.to_numpy(), spd, 2 * cfg.e0_window_half_days + 1)
        blocks = [_make_block(name, rows, local, minutes, step_min, spd) for name, rows in groups]
        for name, rows in groups:
            merged = sorted(set(local.dt.year.to_numpy()[rows].astype(str)) - {name})
            if merged:
                log.info("%s: year(s) %s shorter than one E0 window, partitioned with %s",
                         source, merged, name)  # fmt: skip
                merged_years[name] = merged

    for block in blocks:
        n_sample = int(sample[block.rows].sum())
        where = "whole record" if block.name == "record" else f"year {block.name}"
        if block.name == "record":
            res = get_record_e0()
            e0_block, source_flag = res["e0"], E0_FROM_RECORD
            if e0_block is None:
                raise _e0_error(source, where, res, n_sample, len(block.rows), cfg, fallback=False)
        else:
            res = _e0_for_block(block, t_k, nee, sample, cfg)
            tables.append(res["windows"])
            e0_block, source_flag = res["e0"], E0_FROM_YEAR
            if e0_block is None:
                if cfg.e0_fallback != "record":
                    raise _e0_error(source, where, res, n_sample, len(block.rows), cfg, True)
                rec = get_record_e0()
                if rec["e0"] is None:
                    raise _e0_error(
                        source, "whole record (fallback)", rec, int(sample.sum()), n, cfg, False
                    )
                e0_block, source_flag = rec["e0"], E0_FALLBACK_RECORD
                log.warning(
                    "%s: %s: %s; using the whole-record E0 = %.2f K (e0_fallback: record)",
                    source,
                    where,
                    res["reason"],
                    e0_block,
                )
        e0[block.rows] = e0_block
        e0_src[block.rows] = source_flag
        rb_vals, rb_flags, rb_table = _rb_for_block(block, t_k, nee, sample, e0_block, cfg)
        rb[block.rows] = rb_vals
        rb_src[block.rows] = rb_flags
        tables.append(rb_table)
        if not np.isfinite(rb_vals).any():
            log.warning("%s: %s: no rb window could be fitted; Reco is missing", source, where)
        blocks_summary[block.name] = {
            "e0_k": e0_block,
            "e0_source": source_flag,
            "e0_windows": _count(res["windows"], E0_REJECTIONS, E0_ACCEPTED),
            "rb_windows": _count(rb_table, RB_REJECTIONS, RB_OK),
            "n_rows": len(block.rows),
            "n_night": int(is_night[block.rows].sum()),
            "n_night_valid": n_sample,
        }
        if block.name in merged_years:
            blocks_summary[block.name]["includes_years"] = merged_years[block.name]

    reco = lt.respiration(rb, e0, t_k, cfg.tref_k, cfg.t0_k)
    gpp = reco - nee
    out = df.copy()
    out[schema.SW_IN_POT] = potrad
    out[schema.IS_NIGHT] = is_night
    out[schema.E0] = e0
    out[schema.E0_SOURCE] = pd.Series(e0_src, index=df.index, dtype="string")
    out[schema.RB] = rb
    out[schema.RB_SOURCE] = pd.Series(rb_src, index=df.index, dtype="string")
    out[schema.RECO] = reco
    out[schema.GPP] = gpp

    for block in blocks:
        rows = block.rows
        blocks_summary[block.name].update(
            {
                "rb_median_umol_m2_s": _nanstat(np.nanmedian, rb[rows]),
                "reco_mean_umol_m2_s": _nanstat(np.nanmean, reco[rows]),
                "gpp_mean_umol_m2_s": _nanstat(np.nanmean, gpp[rows]),
                "n_reco": int(np.isfinite(reco[rows]).sum()),
            }
        )
    windows = pd.concat(tables, ignore_index=True) if tables else _empty_windows()
    summary = {
        "site": site.site_id,
        "night_rule": cfg.night_rule,
        "e0_scope": cfg.e0_scope,
        "n_rows": n,
        "n_night": int(is_night.sum()),
        "n_night_valid": int(sample.sum()),
        "blocks": blocks_summary,
    }
    if record_e0 is not None and cfg.e0_scope == "year":
        summary["record_e0_k"] = record_e0["e0"]
    return PartitionResult(out, windows, summary)


def run_partition(
    inp: Path, out: Path, report: Path, windows_out: Path, cfg: PartitionConfig
) -> PartitionResult:
    """File level (the ``partition_flux`` stage and ``pernn flux partition``): read the clean
    table, partition it with the site metadata it carries, write the partitioned table, the
    JSON report and the per-window CSV (each atomically)."""
    df = io.read_parquet(inp)
    site = site_meta_from_attrs(df.attrs, inp)
    result = partition_nee(df, site, cfg, inp)
    io.write_parquet(result.table, out, stable_floats=True)
    io.write_csv(result.windows, windows_out, index=False, stable_floats=True)
    io.write_json(result.summary, report)
    for name, block in result.summary["blocks"].items():
        log.info(
            "%s %s: E0 = %.2f K (%s), median rb = %.3f, mean Reco = %.3f umol m-2 s-1",
            site.site_id,
            name,
            block["e0_k"],
            block["e0_source"],
            block["rb_median_umol_m2_s"],
            block["reco_mean_umol_m2_s"],
        )
    return result


# --------------------------------------------------------------------------------------------
# E0


def _e0_for_block(
    block: _Block,
    t_k: FloatArray,
    nee: FloatArray,
    sample: NDArray[np.bool_],
    cfg: PartitionConfig,
) -> dict[str, Any]:
    """Fit every E0 window of a block and combine as REddyProc's ``fRegrE0fromShortTerm``."""
    keep = sample[block.rows]
    day = block.day[keep]
    t = t_k[block.rows][keep]
    y = nee[block.rows][keep]
    h, step = cfg.e0_window_half_days, cfg.e0_step_days
    records: list[dict[str, Any]] = []
    for w, mid in enumerate(range(h + 1, block.max_day + 1, step)):
        lo = int(np.searchsorted(day, mid - h, side="left"))
        hi = int(np.searchsorted(day, mid + h, side="right"))
        rec = _window_record("e0", block, w, mid - h, mid + h, hi - lo)
        tw, yw = t[lo:hi], y[lo:hi]
        t_range = float(np.ptp(tw)) if hi > lo else math.nan
        rec["t_range_k"] = t_range
        if hi - lo < cfg.e0_min_points:
            rec["status"] = "too_few_points"
        elif not t_range >= cfg.e0_min_temp_range_k:
            rec["status"] = "temp_range_too_small"
        else:
            first, trimmed = lt.fit_rb_e0_trimmed(
                tw, yw, cfg.e0_trim_percent, cfg.tref_k, cfg.t0_k
            )
            rec.update(
                rb_untrimmed_umol_m2_s=first.rb,
                e0_untrimmed_k=first.e0_k,
                e0_untrimmed_se_k=first.e0_se,
            )
            if trimmed is None:
                rec["status"] = "fit_failed"
                rec["message"] = first.message
            elif not trimmed.converged:
                rec["status"] = "trimmed_fit_failed"
                rec["message"] = trimmed.message
                rec["n_trimmed"] = trimmed.n
            else:
                rec.update(
                    n_trimmed=trimmed.n,
                    rb_umol_m2_s=trimmed.rb,
                    rb_se_umol_m2_s=trimmed.rb_se,
                    e0_k=trimmed.e0_k,
                    e0_se_k=trimmed.e0_se,
                    status=_e0_status(trimmed.e0_k, trimmed.e0_se, cfg),
                )
        records.append(rec)
    windows = pd.DataFrame.from_records(records) if records else _empty_windows()
    if "e0_k" not in windows.columns:
        windows["e0_k"] = np.nan
        windows["e0_se_k"] = np.nan
    windows["used"] = False
    accepted = windows.index[windows["status"] == E0_ACCEPTED]
    n_fitted = int(windows["status"].isin([E0_ACCEPTED, *E0_REJECTIONS[2:]]).sum())
    result: dict[str, Any] = {
        "windows": windows,
        "n_windows": len(windows),
        "n_fitted": n_fitted,
        "n_accepted": len(accepted),
    }
    if len(accepted) < cfg.e0_n_best:
        result["e0"] = None
        result["reason"] = (
            f"only {len(accepted)} E0 window(s) accepted ({n_fitted} fitted of "
            f"{len(windows)}); {cfg.e0_n_best} needed"
        )
        return result
    se = windows.loc[accepted, "e0_se_k"].to_numpy(dtype=np.float64)
    best = accepted[np.argsort(se, kind="stable")[: cfg.e0_n_best]]
    windows.loc[best, "used"] = True
    result["e0"] = round(float(windows.loc[best, "e0_k"].mean()), 2)
    return result


def _e0_status(e0: float, se: float, cfg: PartitionConfig) -> str:
    if not (e0 - se > cfg.e0_min_k and e0 + se < cfg.e0_max_k):
        return "e0_out_of_bounds"
    if cfg.e0_max_rel_se is not None and not abs(se / e0) < cfg.e0_max_rel_se:
        return "rel_se_too_large"
    return E0_ACCEPTED


def _e0_error(
    source: str | Path,
    where: str,
    res: dict[str, Any],
    n_sample: int,
    n_rows: int,
    cfg: PartitionConfig,
    fallback: bool,
) -> DataError:
    hint = (
        "set partition_flux.e0_fallback: record to use the whole-record E0, or relax "
        "partition_flux.e0_min_temp_range_k (REddyProc suggests 3 K)"
        if fallback
        else "relax partition_flux.e0_min_temp_range_k (REddyProc suggests 3 K)"
    )
    if n_sample == 0:
        return DataError(
            source,
            f"{where}: no valid night-time data (night by rule '{cfg.night_rule}' with both NEE "
            "and air temperature present), so E0 and rb cannot be estimated",
            column=schema.NEE,
            n_rows=n_rows,
            expected=f"night-time NEE in every partitioned block; {hint}",
        )
    return DataError(
        source,
        f"{where}: E0 regression failed: {res['reason']} (REddyProc aborts the partitioning "
        f"here; {n_sample} valid night records)",
        column=schema.NEE,
        expected=hint,
    )


# --------------------------------------------------------------------------------------------
# rb


def _rb_for_block(
    block: _Block,
    t_k: FloatArray,
    nee: FloatArray,
    sample: NDArray[np.bool_],
    e0: float,
    cfg: PartitionConfig,
) -> tuple[FloatArray, NDArray[np.object_], pd.DataFrame]:
    """rb windows with E0 fixed (REddyProc ``sRegrRref``), then interpolation to every row."""
    keep = sample[block.rows]
    day = block.day[keep]
    pos = block.pos[keep]
    x = lt.respiration(1.0, e0, t_k[block.rows][keep], cfg.tref_k, cfg.t0_k)
    y = nee[block.rows][keep]
    h, step = cfg.rb_window_half_days, cfg.rb_step_days
    records: list[dict[str, Any]] = []
    anchors: dict[int, float] = {}  # position -> rb (later windows overwrite, as in REddyProc)
    for w, mid in enumerate(range(h + 1, block.max_day + 1, step)):
        lo = int(np.searchsorted(day, mid - h, side="left"))
        hi = int(np.searchsorted(day, mid + h, side="right"))
        rec = _window_record("rb", block, w, mid - h, mid + h, hi - lo)
        if hi - lo < cfg.rb_min_points:
            rec["status"] = "too_few_points"
            records.append(rec)
            continue
        xs, ys = x[lo:hi], y[lo:hi]
        rb_w, se_w, _ = lt.rb_through_origin(
            float(xs @ xs), float(xs @ ys), float(ys @ ys), hi - lo
        )
        # REddyProc: MeanH = round(mean(which(subset))) on 1-based row numbers
        anchor = int(np.round(np.mean(pos[lo:hi] + 1.0))) - 1
        ok = rb_w >= 0.0
        rec.update(
            rb_umol_m2_s=rb_w,
            rb_se_umol_m2_s=se_w,
            anchor_time=block.origin + pd.Timedelta(minutes=anchor * block.step_min),
            status=RB_OK if ok else "negative_rb",
        )
        anchors[anchor] = rb_w if ok else math.nan
        records.append(rec)
    table = pd.DataFrame.from_records(records) if records else _empty_windows()
    valid = sorted((p, v) for p, v in anchors.items() if math.isfinite(v))
    n_rows = len(block.rows)
    flags = np.full(n_rows, RB_NONE, dtype=object)
    if not valid:
        return np.full(n_rows, np.nan), flags, table
    xp = np.array([p for p, _ in valid], dtype=np.float64)
    fp = np.array([v for _, v in valid], dtype=np.float64)
    rb_rows = np.interp(block.pos.astype(np.float64), xp, fp)
    flags[:] = RB_INTERPOLATED
    flags[(block.pos < xp[0]) | (block.pos > xp[-1])] = RB_EXTRAPOLATED
    flags[np.isin(block.pos, xp.astype(np.int64))] = RB_WINDOW
    return rb_rows, flags, table


# --------------------------------------------------------------------------------------------
# helpers


def _make_block(
    name: str,
    rows: IntArray,
    local: pd.Series,
    minutes: FloatArray,
    step_min: float,
    spd: int,
) -> _Block:
    if rows.size == 0:
        return _Block(name, rows, rows, rows, 0, pd.Timestamp(0), step_min)
    origin = local.iloc[int(rows[0])].floor("D")
    origin_min = float(_minutes(pd.Series([origin]))[0])
    pos = np.round((minutes[rows] - origin_min) / step_min).astype(np.int64)
    day = (pos + 1) // spd
    return _Block(name, rows, pos, day, int((pos[-1] + 1) // spd), origin, step_min)


def _year_groups(years: IntArray, spd: int, min_days: int) -> list[tuple[str, IntArray]]:
    """Rows per calendar year; a first or last year with fewer rows than ``min_days`` days (a
    stub, e.g. the one interval that an end-stamped file spills into the next year) is
    partitioned with its neighbour, as it cannot hold one E0 window."""
    names = [str(y) for y in np.unique(years)]
    rows: list[IntArray] = [np.flatnonzero(years == int(y)) for y in names]
    while len(rows) > 1 and rows[-1].size < min_days * spd:
        stub = rows.pop()
        names.pop()
        rows[-1] = np.concatenate([rows[-1], stub])
    while len(rows) > 1 and rows[0].size < min_days * spd:
        stub = rows.pop(0)
        names.pop(0)
        rows[0] = np.concatenate([stub, rows[0]])
    return list(zip(names, rows, strict=True))


def _minutes(local: pd.Series) -> FloatArray:
    """Naive timestamps -> minutes since the epoch (float)."""
    ns = local.astype("datetime64[ns]").to_numpy().astype(np.int64)
    return np.asarray(ns / 6e10, dtype=np.float64)


def _window_record(
    kind: str, block: _Block, w: int, day_start: int, day_end: int, n: int
) -> dict[str, Any]:
    # REddyProc day d spans the half hours (pos + 1) // spd == d: from the last step of the
    # previous calendar day to the last-but-one step of day d; the label is the calendar day.
    return {
        "kind": kind,
        "block": block.name,
        "window": w,
        "day_start": day_start,
        "day_end": day_end,
        "date_start": (block.origin + pd.Timedelta(days=day_start)).date().isoformat(),
        "date_end": (block.origin + pd.Timedelta(days=day_end)).date().isoformat(),
        "n_points": n,
    }


def _count(table: pd.DataFrame, rejections: tuple[str, ...], ok: str) -> dict[str, Any]:
    status = Counter(table["status"]) if "status" in table.columns else Counter()
    out: dict[str, Any] = {"total": len(table), ok: status.get(ok, 0)}
    if "used" in table.columns:
        out["used"] = int(table["used"].sum())
    out["rejected"] = {r: status.get(r, 0) for r in rejections}
    return out


def _nanstat(fn: Any, values: FloatArray) -> float:
    return float(fn(values)) if np.isfinite(values).any() else math.nan


def _empty_windows() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "kind": pd.Series(dtype="string"),
            "block": pd.Series(dtype="string"),
            "window": pd.Series(dtype="int64"),
            "status": pd.Series(dtype="string"),
        }
    )


def check_input(
    df: pd.DataFrame,
    source: str | Path,
    required: tuple[str, ...] = REQUIRED_COLUMNS,
    what: str = "partitioning",
) -> None:
    """A partitioning's input: the ``required`` columns (timestamps first, then numeric ones),
    rows present, tz-aware strictly increasing interval starts; a DataError naming what is
    wrong otherwise (also used by the daytime partitioning)."""
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise DataError(
            source,
            f"missing required column(s) {missing} for {what}",
            expected=f"columns {list(required)} (see pernn.schema)",
        )
    if len(df) == 0:
        raise DataError(source, "empty table: nothing to partition")
    ts = df[schema.TIMESTAMP_START]
    if not isinstance(ts.dtype, pd.DatetimeTZDtype):
        raise DataError(
            source,
            f"timestamps are not tz-aware (dtype {ts.dtype})",
            column=schema.TIMESTAMP_START,
            expected="tz-aware timestamps in local standard time",
        )
    if ts.isna().any():
        raise DataError(
            source,
            "missing timestamps",
            column=schema.TIMESTAMP_START,
            n_rows=int(ts.isna().sum()),
        )
    diffs = ts.diff().iloc[1:]
    bad = diffs <= pd.Timedelta(0)
    if bad.any():
        raise DataError(
            source,
            "timestamps not strictly increasing",
            column=schema.TIMESTAMP_START,
            n_rows=int(bad.sum()),
            examples=[str(t) for t in ts.iloc[1:][bad.to_numpy()].head(3)],
            expected="unique, increasing interval starts (run clean_flux first)",
        )
    for col in required[1:]:
        if not pd.api.types.is_numeric_dtype(df[col]):
            raise DataError(source, f"not numeric (dtype {df[col].dtype})", column=col)


def _step_minutes(df: pd.DataFrame, source: str | Path) -> float:
    if schema.TIMESTAMP_END in df.columns:
        step = (df[schema.TIMESTAMP_END] - df[schema.TIMESTAMP_START]).median()
        minutes = float(step / pd.Timedelta(minutes=1))
    elif len(df) > 1:
        minutes = float(df[schema.TIMESTAMP_START].diff().median() / pd.Timedelta(minutes=1))
    else:
        minutes = float(schema.STEP_MINUTES)
    if not (minutes > 0 and (24 * 60) % minutes == 0):
        raise DataError(
            source,
            f"time step of {minutes} minutes does not divide a day",
            column=schema.TIMESTAMP_END,
            expected="30 or 60 minute intervals",
        )
    return minutes
