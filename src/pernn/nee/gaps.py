"""Real gap-filling: artificial gaps in the test period, filled without any NEE inside them.

**Placement** (:func:`place_gaps`): for each gap length (one day, week, month, quarter by
default) a seeded number of non-overlapping windows on the half-hour grid of the test period,
each with at least ``min_observed_fraction`` of its night half-hours observed (those are the
points scored). The placement is written to a file so every model is scored on the same gaps.

**Filling** (:func:`fill_gaps`): inside a gap the observed NEE is hidden; drivers stay observed.
Scored points are the night half-hours in the gap with an observed NEE.

- One-step models that take NEE_t (networks, trees with NEE_t) roll forward:
  ``NEE_{k+1} = model(x_k, NEE_k)``, starting from the last observed night NEE just before the
  gap and feeding their own prediction back. For the physics-encoded networks this is the ODE
  ``NEE_{k+1} = NEE_k + dt * (f(x_k, NEE_k) + r)`` integrated with explicit Euler.
- Where there is nothing to step from (the first night half-hour after a day, a missing driver),
  the model is **anchored**: networks with E0 and rb heads use their own respiration estimate
  ``Reco(T) = rb exp(E0 (1/(Tref-T0) - 1/(T-T0)))``, found as the fixed point of
  ``NEE = Reco(x, NEE)`` (the heads see NEE_t) in ``anchor_iterations`` steps from the training
  mean; models without them carry their last value (their persistence).
- Networks with a respiration estimate are also scored **driver-only** (``<model>:reco``): the
  anchor at every half-hour, no rolling at all; and **calibrated** (``<model>:reco_cal``): that
  estimate rescaled by the ratio of observed to modelled night NEE over the week before and the
  week after the gap, interpolated across it (the ecosystem's current respiration level, which
  drivers alone do not show; MDS uses the same nearby information).
- Drivers-only trees predict every point from the drivers at the step before (at the point when
  that is missing).
- Baselines: ``persistence`` (the last observed night NEE before the gap), ``mds`` (marginal
  distribution sampling, :mod:`pernn.baselines.mds`) and ``partition_reco`` (Reco of the nighttime
  partitioning; a reference that has seen the gap's NEE through the partitioning fit).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import metrics, schema
from pernn.baselines.mds import MDSConfig, mds_fill_points
from pernn.errors import DataError
from pernn.nee.config import GapsConfig
from pernn.nee.predictors import Predictor

log = logging.getLogger(__name__)

STEP = pd.Timedelta(minutes=schema.STEP_MINUTES)
GAP_COLUMNS = ["gap_id", "label", "length_days", "start", "end", "n_scored"]


def scored_mask(table: pd.DataFrame) -> NDArray[np.bool_]:
    """Points that count: night half-hours with an observed (QC-passed) NEE."""
    return (table[schema.IS_NIGHT].fillna(False).to_numpy(bool)) & table[
        schema.NEE
    ].notna().to_numpy()


def _check_grid(table: pd.DataFrame) -> None:
    ts = table[schema.TIMESTAMP_START]
    if not ts.is_monotonic_increasing or (ts.diff().iloc[1:] != STEP).any():
        raise DataError(
            "model_table.parquet",
            "not a regular 30-minute grid",
            column=schema.TIMESTAMP_START,
            expected="the split_flux output (regular grid, sorted)",
        )


def place_gaps(table: pd.DataFrame, cfg: GapsConfig, split: str = "test") -> pd.DataFrame:
    """Seeded, non-overlapping (per length) gaps inside the rows of ``split``."""
    _check_grid(table)
    in_split = (table[schema.SPLIT] == split).to_numpy()
    if not in_split.any():
        raise DataError("model_table.parquet", f"no rows in split {split!r}", column=schema.SPLIT)
    first, last = np.flatnonzero(in_split)[[0, -1]]
    scored = scored_mask(table) & in_split
    night = table[schema.IS_NIGHT].fillna(False).to_numpy(bool)
    cum_scored = np.concatenate([[0], np.cumsum(scored)])
    cum_night = np.concatenate([[0], np.cumsum(night & in_split)])
    rng = np.random.default_rng(cfg.seed)
    ts = table[schema.TIMESTAMP_START]
    rows = []
    steps_per_day = int(pd.Timedelta(days=1) / STEP)
    for label, days in sorted(cfg.lengths_days.items(), key=lambda kv: -kv[1]):
        want = cfg.counts.get(label, 0)
        width = round(days * steps_per_day)
        if width > last - first + 1:
            log.warning("gap length %s is longer than the %s period: none placed", label, split)
            continue
        taken: list[tuple[int, int]] = []
        for _ in range(cfg.max_tries):
            if len(taken) >= want:
                break
            a = int(rng.integers(first, last - width + 2))
            b = a + width
            if any(a < tb and ta < b for ta, tb in taken):
                continue
            n_night = cum_night[b] - cum_night[a]
            n_scored = cum_scored[b] - cum_scored[a]
            if n_night == 0 or n_scored / n_night < cfg.min_observed_fraction:
                continue
            taken.append((a, b))
        if len(taken) < want:
            log.warning("placed only %d of %d gaps of length %s", len(taken), want, label)
        for k, (a, b) in enumerate(sorted(taken)):
            rows.append(
                {
                    "gap_id": f"{label}-{k:02d}",
                    "label": label,
                    "length_days": float(days),
                    "start": ts.iloc[a],
                    "end": ts.iloc[a] + width * STEP,
                    "n_scored": int(cum_scored[b] - cum_scored[a]),
                }
            )
    if not rows:
        raise DataError("model_table.parquet", f"no gap could be placed in split {split!r}")
    return pd.DataFrame(rows, columns=GAP_COLUMNS)


@dataclass
class GapIndex:
    """Grid positions of each gap: all rows ``[a, b)`` and the scored ones."""

    gap_id: str
    label: str
    a: int
    b: int
    scored: NDArray[np.int64]


def index_gaps(table: pd.DataFrame, gaps: pd.DataFrame) -> list[GapIndex]:
    _check_grid(table)
    ts = table[schema.TIMESTAMP_START]
    scored = scored_mask(table)
    out = []
    for g in gaps.itertuples(index=False):
        a = int(ts.searchsorted(g.start))
        b = int(ts.searchsorted(g.end))
        idx = np.arange(a, b)
        out.append(GapIndex(str(g.gap_id), str(g.label), a, b, idx[scored[a:b]]))
    return out


def _frame(
    gaps: list[GapIndex], table: pd.DataFrame, preds: Mapping[str, NDArray[np.float64]]
) -> pd.DataFrame:
    """Long table of scored points: gap, time, observed, predicted and how it was predicted."""
    parts = []
    ts = table[schema.TIMESTAMP_START].to_numpy()
    obs = table[schema.NEE].to_numpy(np.float64)
    for g in gaps:
        parts.append(
            pd.DataFrame(
                {
                    "gap_id": g.gap_id,
                    "label": g.label,
                    "timestamp": ts[g.scored],
                    "observed": obs[g.scored],
                    "predicted": preds[g.gap_id][g.scored - g.a],
                    "how": preds[f"{g.gap_id}:how"][g.scored - g.a],
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


def _last_observed_night(table: pd.DataFrame, a: int) -> float:
    night_obs = scored_mask(table)[:a]
    idx = np.flatnonzero(night_obs)
    return float(table[schema.NEE].iloc[idx[-1]]) if idx.size else float("nan")


def fill_persistence(table: pd.DataFrame, gaps: list[GapIndex]) -> pd.DataFrame:
    preds: dict[str, NDArray[np.float64]] = {}
    for g in gaps:
        preds[g.gap_id] = np.full(g.b - g.a, _last_observed_night(table, g.a))
        preds[f"{g.gap_id}:how"] = np.full(g.b - g.a, "carry", dtype=object)
    return _frame(gaps, table, preds)


def fill_partition_reco(table: pd.DataFrame, gaps: list[GapIndex]) -> pd.DataFrame:
    reco = table[schema.RECO].to_numpy(np.float64)
    preds: dict[str, NDArray[np.float64]] = {}
    for g in gaps:
        preds[g.gap_id] = reco[g.a : g.b]
        preds[f"{g.gap_id}:how"] = np.full(g.b - g.a, "partition", dtype=object)
    return _frame(gaps, table, preds)


def fill_mds(
    table: pd.DataFrame, gaps: list[GapIndex], cfg: MDSConfig | None = None
) -> pd.DataFrame:
    cfg = cfg or MDSConfig()
    preds: dict[str, NDArray[np.float64]] = {}
    for g in gaps:
        values = np.full(g.b - g.a, np.nan)
        how = np.full(g.b - g.a, "", dtype=object)
        v, src = mds_fill_points(table, g.scored, (g.a, g.b), cfg)
        values[g.scored - g.a] = v
        how[g.scored - g.a] = src
        preds[g.gap_id] = values
        preds[f"{g.gap_id}:how"] = how
    return _frame(gaps, table, preds)


def fill_gaps(
    predictor: Predictor,
    table: pd.DataFrame,
    gaps: list[GapIndex],
    features: tuple[str, ...],
    nee_mean: float,
    mode: str = "rollout",
    anchor_iterations: int = 5,
    calibration_days: float = 7.0,
) -> pd.DataFrame:
    """Fill every gap with ``predictor`` (``mode``: ``rollout``, ``reco`` or ``reco_cal``), all
    gaps advanced in lock-step so each step is one batched call.

    Each gap is its own experiment: observed NEE inside it is never read (roll-outs read the
    value just before the gap and the last observed night value for the carry anchor;
    ``reco_cal`` reads the week on either side), so gaps of different lengths may overlap.
    ``tests/unit/nee/test_gapfill.py`` poisons a gap's NEE and checks its fill does not change."""
    x_all = table[list(features)].to_numpy(np.float64)
    ta_all = table[schema.TA].to_numpy(np.float64) + schema.ZERO_CELSIUS_K
    nee_obs = table[schema.NEE].to_numpy(np.float64)
    night = table[schema.IS_NIGHT].fillna(False).to_numpy(bool)
    x_ok = np.isfinite(x_all).all(axis=1) & np.isfinite(ta_all)

    preds = {g.gap_id: np.full(g.b - g.a, np.nan) for g in gaps}
    how = {g.gap_id: np.full(g.b - g.a, "", dtype=object) for g in gaps}

    # anchors for every night row of every gap, in one batch (they do not depend on the state)
    rows = np.concatenate([np.arange(g.a, g.b) for g in gaps])
    anchor = np.full(len(table), np.nan)
    if predictor.has_reco:
        r = rows[x_ok[rows] & night[rows]]
        guess = np.full(r.size, nee_mean)
        for _ in range(anchor_iterations):
            guess = predictor.reco(x_all[r], guess, ta_all[r])
        anchor[r] = guess

    if mode in ("reco", "reco_cal"):
        if not predictor.has_reco:
            raise TypeError(f"{predictor.name} has no respiration estimate for mode {mode!r}")
        for g in gaps:
            factor = np.ones(g.b - g.a)
            if mode == "reco_cal":
                factor = _calibration(
                    predictor,
                    x_all,
                    ta_all,
                    nee_obs,
                    night & x_ok,
                    g.a,
                    g.b,
                    calibration_days,
                    nee_mean,
                    anchor_iterations,
                )
            preds[g.gap_id] = factor * anchor[g.a : g.b]
            how[g.gap_id][:] = mode
        return _frame(gaps, table, {**preds, **{f"{k}:how": v for k, v in how.items()}})

    if not predictor.uses_state:  # drivers-only model: no state to carry
        prev = rows - 1
        use_prev = (prev >= 0) & x_ok[np.clip(prev, 0, None)]
        src = np.where(use_prev, prev, rows)
        ok = x_ok[src]
        values = np.full(rows.size, np.nan)
        values[ok] = predictor.step(x_all[src[ok]], np.zeros(ok.sum()), ta_all[src[ok]])
        pos = 0
        for g in gaps:
            n = g.b - g.a
            preds[g.gap_id] = values[pos : pos + n]
            how[g.gap_id][:] = np.where(use_prev[pos : pos + n], "step", "drivers_at_t")
            pos += n
        return _frame(gaps, table, {**preds, **{f"{k}:how": v for k, v in how.items()}})

    # roll forward, all gaps in lock-step over their positions
    state: dict[str, float] = {g.gap_id: np.nan for g in gaps}
    for g in gaps:  # the last observed night value just before the gap
        i = g.a - 1
        if i >= 0 and night[i] and np.isfinite(nee_obs[i]):
            state[g.gap_id] = float(nee_obs[i])
    carry = {g.gap_id: _last_observed_night(table, g.a) for g in gaps}
    longest = max(g.b - g.a for g in gaps)
    for p in range(longest):
        step_rows, step_gaps, step_state = [], [], []
        for g in gaps:
            i = g.a + p
            if i >= g.b:
                continue
            prev_state = state[g.gap_id]
            state[g.gap_id] = np.nan
            if not night[i]:
                continue  # day half-hour: the night model does not run; the next night re-anchors
            if np.isfinite(prev_state) and i > 0 and night[i - 1] and x_ok[i - 1]:
                step_rows.append(i - 1)
                step_gaps.append(g)
                step_state.append(prev_state)
            elif np.isfinite(anchor[i]):
                preds[g.gap_id][p] = anchor[i]
                how[g.gap_id][p] = "anchor_reco"
                state[g.gap_id] = anchor[i]
            else:
                preds[g.gap_id][p] = carry[g.gap_id]
                how[g.gap_id][p] = "anchor_carry"
                state[g.gap_id] = carry[g.gap_id]
        if step_rows:
            idx = np.asarray(step_rows)
            values = predictor.step(x_all[idx], np.asarray(step_state), ta_all[idx])
            for g, v in zip(step_gaps, values, strict=True):
                preds[g.gap_id][p] = v
                how[g.gap_id][p] = "step"
                if np.isfinite(v):
                    state[g.gap_id] = float(v)
                    carry[g.gap_id] = float(v)
        for g in gaps:
            last = float(preds[g.gap_id][p]) if g.a + p < g.b else np.nan
            if np.isfinite(last):
                carry[g.gap_id] = last
    return _frame(gaps, table, {**preds, **{f"{k}:how": v for k, v in how.items()}})


def _ratio(
    predictor: Predictor,
    x: NDArray[np.float64],
    ta_k: NDArray[np.float64],
    nee_obs: NDArray[np.float64],
    usable: NDArray[np.bool_],
    lo: int,
    hi: int,
    nee_mean: float,
    iterations: int,
) -> float | None:
    """Observed / modelled night NEE over rows ``[lo, hi)`` (None without 3 observed nights)."""
    lo, hi = max(0, lo), min(len(usable), hi)
    idx = lo + np.flatnonzero(usable[lo:hi] & np.isfinite(nee_obs[lo:hi]))
    if idx.size < 3:
        return None
    guess = np.full(idx.size, nee_mean)
    for _ in range(iterations):
        guess = predictor.reco(x[idx], guess, ta_k[idx])
    model_sum = float(np.sum(guess))
    if model_sum <= 0:
        return None
    return float(np.clip(np.sum(nee_obs[idx]) / model_sum, 0.2, 5.0))


def _calibration(
    predictor: Predictor,
    x: NDArray[np.float64],
    ta_k: NDArray[np.float64],
    nee_obs: NDArray[np.float64],
    usable: NDArray[np.bool_],
    a: int,
    b: int,
    days: float,
    nee_mean: float,
    iterations: int,
) -> NDArray[np.float64]:
    """Per-row factor for rows ``[a, b)``: the ratio of observed to modelled night respiration
    over ``days`` before the gap and over ``days`` after it, interpolated linearly in time
    across the gap (one side alone when the other has no observed night; 1 when neither has).
    It rescales the model's Reco to the ecosystem's current level, as MDS uses nearby data."""
    w = round(days * 24 * 60 / schema.STEP_MINUTES)
    before = _ratio(predictor, x, ta_k, nee_obs, usable, a - w, a, nee_mean, iterations)
    after = _ratio(predictor, x, ta_k, nee_obs, usable, b, b + w, nee_mean, iterations)
    if before is None and after is None:
        return np.ones(b - a)
    if before is None or after is None:
        return np.full(b - a, before if before is not None else after)
    frac = (np.arange(b - a) + 0.5) / (b - a)
    return np.asarray(before + (after - before) * frac, dtype=np.float64)


def gap_metrics(
    filled: pd.DataFrame,
    mmd_variant: str = "standardised",
    kl_variant: str = "smoothed",
) -> dict[str, dict[str, float]]:
    """Per gap length: metrics pooled over all its scored points, plus the mean and sd of the
    per-gap MAE and the share of points filled."""
    out: dict[str, dict[str, float]] = {}
    for label, part in filled.groupby("label", sort=False):
        m = metrics.regression_metrics(
            part["observed"],
            part["predicted"],
            mmd_variant=mmd_variant,  # type: ignore[arg-type]
            kl_variant=kl_variant,  # type: ignore[arg-type]
        )
        per_gap = part.groupby("gap_id").apply(
            lambda d: metrics.mae(d["observed"], d["predicted"]), include_groups=False
        )
        m["gap_mae_mean"], m["gap_mae_sd"] = metrics.mean_sd(per_gap.to_numpy())
        m["n_gaps"] = float(part["gap_id"].nunique())
        m["coverage"] = float(part["predicted"].notna().mean())
        out[str(label)] = m
    return out
