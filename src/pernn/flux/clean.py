"""clean_flux: missing codes, a regular time grid, QC, radiation, range, spike and u* filters.

Each rule is a small function that returns the table it changed and how many values it set
missing (or rows it inserted); :func:`clean_table` applies them in this order and collects the
counts into the ``clean.json`` report:

1. ``missing_codes``: any remaining -9999 -> NaN (the readers already do it: a guard).
2. ``grid``: a regular grid from the first to the last interval: missing intervals are inserted
   as all-missing rows; duplicated, unsorted or off-grid timestamps are a
   :class:`~pernn.errors.DataError` (validate_flux reports them first).
3. ``qc``: values whose SSITC flag is in ``qc_drop`` (default 2) set missing. At US-Tw3 49 % of the
   non-missing FC values carry flag 2 (57 % at night), with a lower night median (3.7 against
   5.3 umol m-2 s-1): low-turbulence underestimation; keeping them biases E0 and rb.
4. ``negative_rg``: SW_IN < 0 (sensor offset at night) set to 0.
5. ``range``: values outside :data:`pernn.schema.PHYSICAL_RANGES` set missing.
6. ``despike`` (optional): Papale et al. (2006) MAD test on double differences.
7. ``ustar`` (optional): night NEE with u* below a fixed or moving-point threshold set missing.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pernn import schema
from pernn.errors import DataError
from pernn.flux.config import CleanConfig, DespikeConfig, UstarFilterConfig

log = logging.getLogger(__name__)

MAD_TO_SIGMA = 0.6745  # Papale et al. (2006): MAD / 0.6745 estimates the standard deviation


def value_columns(df: pd.DataFrame) -> list[str]:
    return [c for c in schema.FLUX_COLUMNS if c in df.columns]


def replace_missing_codes(
    df: pd.DataFrame, codes: tuple[float, ...]
) -> tuple[pd.DataFrame, dict[str, int]]:
    out = df.copy()
    counts: dict[str, int] = {}
    for col in value_columns(df):
        hit = out[col].isin(codes)
        counts[col] = int(hit.sum())
        out.loc[hit, col] = np.nan
    return out, counts


def _ts_examples(ts: pd.Series, n: int = 5) -> list[str]:
    return [t.strftime("%Y-%m-%d %H:%M") for t in ts.iloc[:n]]


def regular_grid(
    df: pd.DataFrame, step_minutes: int, source: str | Path = "<table>"
) -> tuple[pd.DataFrame, int]:
    """``df`` on a regular grid of ``step_minutes`` from its first to its last interval.

    Missing intervals become rows with every value missing (flags <NA>). Duplicated,
    unsorted or off-grid start times are refused: which of two rows for one interval is right
    cannot be decided here."""
    if df.empty:
        raise DataError(source, "table has no rows")
    start = df[schema.TIMESTAMP_START]
    dup = start.duplicated(keep=False)
    if dup.any():
        raise DataError(
            source,
            "duplicated timestamps",
            column=schema.TIMESTAMP_START,
            n_rows=int(dup.sum()),
            examples=_ts_examples(start[dup]),
            expected="one row per interval",
        )
    back = start.diff() < pd.Timedelta(0)
    if back.any():
        raise DataError(
            source,
            "timestamps not in increasing order",
            column=schema.TIMESTAMP_START,
            n_rows=int(back.sum()),
            examples=_ts_examples(start[back]),
            expected="sorted rows",
        )
    step = pd.Timedelta(minutes=step_minutes)
    off = (start - start.iloc[0]) % step != pd.Timedelta(0)
    if off.any():
        raise DataError(
            source,
            f"timestamps off the {step_minutes}-minute grid",
            column=schema.TIMESTAMP_START,
            n_rows=int(off.sum()),
            examples=_ts_examples(start[off]),
            expected=f"starts every {step_minutes} min",
        )
    grid = pd.date_range(start.iloc[0], start.iloc[-1], freq=step).as_unit(schema.TIMESTAMP_UNIT)
    n_insert = len(grid) - len(df)
    if n_insert == 0:
        return df.reset_index(drop=True), 0
    out = df.set_index(schema.TIMESTAMP_START).reindex(grid)
    out.index.name = schema.TIMESTAMP_START
    out = out.reset_index()
    out[schema.TIMESTAMP_END] = out[schema.TIMESTAMP_START] + step
    out[schema.SITE_ID] = out[schema.SITE_ID].fillna(df[schema.SITE_ID].iloc[0])
    out = out[list(df.columns)]
    out.attrs = dict(df.attrs)
    return out, n_insert


def qc_filter(
    df: pd.DataFrame, qc_drop: dict[str, tuple[int, ...]]
) -> tuple[pd.DataFrame, dict[str, int]]:
    """Set each flux value missing where its SSITC flag is one of ``qc_drop[flag column]``."""
    out = df.copy()
    counts: dict[str, int] = {}
    for value_col, qc_col in schema.QC_OF.items():
        flags = qc_drop.get(qc_col, ())
        if not flags or qc_col not in out.columns or value_col not in out.columns:
            continue
        hit = (
            out[qc_col].isin(flags).fillna(False).to_numpy(dtype=bool)
            & out[value_col].notna().to_numpy()
        )
        counts[value_col] = int(hit.sum())
        out.loc[hit, value_col] = np.nan
    return out, counts


def negative_rg_to_zero(df: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    out = df.copy()
    neg = out[schema.SW_IN] < 0
    out.loc[neg, schema.SW_IN] = 0.0
    return out, int(neg.sum())


def range_filter(df: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, int]]:
    out = df.copy()
    counts: dict[str, int] = {}
    for col, (lo, hi) in schema.PHYSICAL_RANGES.items():
        if col not in out.columns:
            continue
        bad = (out[col] < lo) | (out[col] > hi)
        counts[col] = int(bad.sum())
        out.loc[bad, col] = np.nan
    return out, counts


def double_differences(x: np.ndarray) -> np.ndarray:
    """Papale et al. (2006) ``d_i = (x_i - x_{i-1}) - (x_{i+1} - x_i)`` on a regular grid
    (NaN at both ends and next to any missing value)."""
    d = np.full(len(x), np.nan)
    if len(x) >= 3:
        d[1:-1] = 2.0 * x[1:-1] - x[:-2] - x[2:]
    return d


def spike_mask(df: pd.DataFrame, column: str, cfg: DespikeConfig, step_minutes: int) -> np.ndarray:
    """Papale et al. (2006): in blocks of ``window_days``, separately for day (Rg >
    ``day_rg_min``) and night, a value is a spike when its double difference ``d`` is outside
    ``median(d) +- z * MAD(d) / 0.6745``. Rows without Rg are not tested."""
    x = df[column].to_numpy(dtype=float)
    d = double_differences(x)
    rg = df[schema.SW_IN].to_numpy(dtype=float)
    per_block = int(cfg.window_days * 24 * 60 / step_minutes)
    block = np.arange(len(df)) // max(per_block, 1)
    period = np.where(np.isnan(rg), -1, (rg > cfg.day_rg_min).astype(int))
    frame = pd.DataFrame({"d": d, "block": block, "period": period})
    groups = frame.groupby(["block", "period"])["d"]
    med = groups.transform("median").to_numpy()
    frame["dev"] = np.abs(d - med)
    mad = frame.groupby(["block", "period"])["dev"].transform("median").to_numpy()
    limit = cfg.z * mad / MAD_TO_SIGMA
    with np.errstate(invalid="ignore"):
        spikes = (np.abs(d - med) > limit) & (period >= 0)
    return np.asarray(spikes & np.isfinite(d), dtype=bool)


def despike(
    df: pd.DataFrame, cfg: DespikeConfig, step_minutes: int
) -> tuple[pd.DataFrame, dict[str, int]]:
    out = df.copy()
    counts: dict[str, int] = {}
    for col in cfg.columns:
        mask = spike_mask(out, col, cfg, step_minutes)
        counts[col] = int(mask.sum())
        out.loc[mask, col] = np.nan
    return out, counts


def _night_mask(df: pd.DataFrame, rg_max: float) -> np.ndarray:
    return np.asarray((df[schema.SW_IN] < rg_max).to_numpy(dtype=bool, na_value=False))


def ustar_class_threshold(
    ustar: np.ndarray, nee: np.ndarray, n_classes: int, plateau: float
) -> float | None:
    """One temperature class: sort by u*, split into ``n_classes`` equal-count classes; the
    threshold is the mean u* of the first class whose mean NEE reaches ``plateau`` of the mean
    of all higher classes (Papale et al. 2006)."""
    order = np.argsort(ustar)
    u_cls = np.array_split(ustar[order], n_classes)
    f_cls = np.array_split(nee[order], n_classes)
    u_mean = np.array([c.mean() for c in u_cls])
    f_mean = np.array([c.mean() for c in f_cls])
    for i in range(n_classes - 1):
        if f_mean[i] >= plateau * f_mean[i + 1 :].mean():
            return float(u_mean[i])
    return None


def moving_point_thresholds(df: pd.DataFrame, cfg: UstarFilterConfig) -> dict[int, float | None]:
    """Per calendar year: seasons (Jan-Mar, Apr-Jun, Jul-Sep, Oct-Dec) x ``n_temp_classes``
    equal-count air-temperature classes of night data; a class counts when |r(T, u*)| <
    ``max_temp_ustar_corr``; season threshold = median of its classes, year = max of seasons
    (Papale et al. 2006). ``None`` where no class gave a threshold."""
    night = (
        _night_mask(df, cfg.night_rg_max)
        & df[schema.NEE].notna().to_numpy()
        & df[schema.USTAR].notna().to_numpy()
        & df[schema.TA].notna().to_numpy()
    )
    sub = df.loc[night, [schema.TIMESTAMP_START, schema.NEE, schema.USTAR, schema.TA]]
    years = df[schema.TIMESTAMP_START].dt.year
    out: dict[int, float | None] = {int(y): None for y in years.unique()}
    ts = sub[schema.TIMESTAMP_START]
    for (year, _season), grp in sub.groupby([ts.dt.year, (ts.dt.month - 1) // 3]):
        if len(grp) < cfg.n_temp_classes * cfg.min_points_per_class:
            continue
        t_class = pd.qcut(grp[schema.TA], cfg.n_temp_classes, labels=False, duplicates="drop")
        found = []
        for _, cls in grp.groupby(t_class):
            if len(cls) < cfg.min_points_per_class:
                continue
            u, f, t = (cls[c].to_numpy(dtype=float) for c in (schema.USTAR, schema.NEE, schema.TA))
            if np.std(u) == 0 or np.std(t) == 0:
                continue
            if abs(np.corrcoef(t, u)[0, 1]) >= cfg.max_temp_ustar_corr:
                continue
            thr = ustar_class_threshold(u, f, cfg.n_ustar_classes, cfg.plateau_fraction)
            if thr is not None:
                found.append(thr)
        if found:
            season_thr = float(np.median(found))
            prev = out.get(int(year))
            out[int(year)] = season_thr if prev is None else max(prev, season_thr)
    return out


def ustar_filter(df: pd.DataFrame, cfg: UstarFilterConfig) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Set NEE missing where u* is below the threshold (at night unless ``night_only: false``);
    rows with u* missing are kept."""
    if cfg.method == "none":
        return df, {"method": "none", "n": 0}
    years = df[schema.TIMESTAMP_START].dt.year.to_numpy()
    thresholds: dict[int, float | None]
    if cfg.method == "fixed":
        thresholds = {int(y): cfg.threshold for y in np.unique(years)}
        used = thresholds
    else:
        thresholds = moving_point_thresholds(df, cfg)
        used = {
            y: cfg.threshold if t is None else max(t, cfg.threshold_min)
            for y, t in thresholds.items()
        }
    thr_row = np.array([used[int(y)] for y in years], dtype=float)
    ustar = df[schema.USTAR].to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):
        low = ustar < thr_row
    if cfg.night_only:
        low &= _night_mask(df, cfg.night_rg_max)
    low &= df[schema.NEE].notna().to_numpy()
    out = df.copy()
    out.loc[low, schema.NEE] = np.nan
    return out, {
        "method": cfg.method,
        "n": int(low.sum()),
        "thresholds_m_s": {str(y): used[y] for y in sorted(used)},
        "estimated_m_s": {str(y): thresholds[y] for y in sorted(thresholds)},
    }


def clean_table(
    df: pd.DataFrame, cfg: CleanConfig, step_minutes: int, source: str | Path = "<table>"
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Apply every rule in order; returns the clean table and the per-rule counts."""
    attrs = dict(df.attrs)
    report: dict[str, Any] = {"rows_in": len(df)}
    out, report["missing_codes"] = replace_missing_codes(df, cfg.missing_codes)
    out, n_inserted = regular_grid(out, step_minutes, source)
    report["grid"] = {"rows_inserted": n_inserted, "rows_out": len(out)}
    out, report["qc"] = qc_filter(out, cfg.qc_drop)
    n_neg = 0
    if cfg.negative_rg_to_zero:
        out, n_neg = negative_rg_to_zero(out)
    report["negative_rg_to_zero"] = n_neg
    report["range"] = {}
    if cfg.range_filter:
        out, report["range"] = range_filter(out)
    report["despike"] = {}
    if cfg.despike.enabled:
        out, report["despike"] = despike(out, cfg.despike, step_minutes)
    out, report["ustar"] = ustar_filter(out, cfg.ustar_filter)
    report["coverage"] = {c: float(out[c].notna().mean()) for c in value_columns(out)}
    out.attrs = attrs
    log.info(
        "%s: %d rows (+%d inserted), QC removed %s NEE values, coverage NEE %.3f",
        source,
        len(out),
        n_inserted,
        report["qc"].get(schema.NEE, 0),
        report["coverage"].get(schema.NEE, float("nan")),
    )
    return out, report
