"""Real gap-filling: artificial gaps in the validation and test periods, filled without any
NEE inside them.

**Placement** (:func:`place_gaps`): for each gap length (one day, week, month, quarter by
default) and each of ``replicates`` seeded placements, a number of non-overlapping windows on the
half-hour grid, each wholly inside one split (validation gaps choose a model's fill variant, test
gaps score it) and with at least ``min_observed_fraction`` of its night half-hours observed (those
are the points scored). The placement is written to a file so every filler is scored on the same
gaps; :mod:`pernn.nee.scoring` scores every filler on the same points.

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
  mean; models without them carry their last value (their persistence). A half-hour whose own
  drivers are missing gets no prediction (NaN): scoring puts a declared fallback there.
- Networks with a respiration estimate are also scored **driver-only** (``<model>:reco``): the
  anchor at every half-hour, no rolling at all; and **calibrated** (``<model>:reco_cal``): that
  estimate rescaled by the ratio of observed to modelled night NEE over the week before and the
  week after the gap, interpolated across it (the ecosystem's current respiration level, which
  drivers alone do not show; MDS uses the same nearby information).
- Drivers-only trees predict every point from the drivers at the step before (at the point when
  that is missing).
- Baselines: ``persistence`` (the last observed night NEE before the gap), ``mds`` (marginal
  distribution sampling, :mod:`pernn.baselines.mds`), the physics alone (:func:`fill_lloyd_taylor`:
  ``lloyd_taylor``, Lloyd-Taylor with the yearly E0 and rb fitted on the nights either side of the
  gap; ``lloyd_taylor_cal``, the networks' calibration step applied to Lloyd-Taylor) and
  ``partition_reco`` (Reco of the nighttime partitioning; a reference that has seen the gap's NEE
  through the partitioning fit).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import schema
from pernn.baselines.mds import MDSConfig, mds_fill_points
from pernn.errors import DataError
from pernn.nee.config import GapsConfig
from pernn.nee.predictors import Predictor

log = logging.getLogger(__name__)

STEP = pd.Timedelta(minutes=schema.STEP_MINUTES)
GAP_COLUMNS = ["gap_id", "split", "replicate", "label", "length_days", "start", "end", "n_scored"]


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


def _feasible_starts(
    in_split: NDArray[np.bool_],
    night: NDArray[np.bool_],
    scored: NDArray[np.bool_],
    width: int,
    min_observed_fraction: float,
) -> NDArray[np.int64]:
    """Every start ``a`` whose window ``[a, a + width)`` lies wholly in the split and has at
    least ``min_observed_fraction`` of its night half-hours observed."""
    n = in_split.size
    if width > n:
        return np.zeros(0, dtype=np.int64)

    def window_sum(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
        c = np.concatenate([[0], np.cumsum(mask, dtype=np.int64)])
        return np.asarray(c[width:] - c[:-width], dtype=np.int64)

    inside = window_sum(in_split) == width
    n_night = window_sum(night)
    n_scored = window_sum(scored)
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = inside & (n_night > 0) & (n_scored >= min_observed_fraction * n_night)
    return np.flatnonzero(ok).astype(np.int64)


def place_gaps(table: pd.DataFrame, cfg: GapsConfig, split: str = "test") -> pd.DataFrame:
    """Seeded, non-overlapping (within one placement and length) gaps wholly inside the rows
    of ``split``, for each of ``cfg.replicates`` placements.

    A gap never straddles another split: with a split by months (FR-Hes) a month gap lies in one
    test month and a quarter gap, which no test month holds, is not placed (a warning says so).
    Placement ``r`` draws from its own generator (``cfg.seed``, ``r``), so adding a placement
    leaves the others unchanged. ``gap_id`` is ``<split>-r<r>-<label>-<k>``."""
    _check_grid(table)
    in_split = (table[schema.SPLIT] == split).to_numpy()
    if not in_split.any():
        raise DataError("model_table.parquet", f"no rows in split {split!r}", column=schema.SPLIT)
    scored = scored_mask(table) & in_split
    night = table[schema.IS_NIGHT].fillna(False).to_numpy(bool) & in_split
    ts = table[schema.TIMESTAMP_START]
    steps_per_day = int(pd.Timedelta(days=1) / STEP)
    rows = []
    for label, days in sorted(cfg.lengths_days.items(), key=lambda kv: -kv[1]):
        want = cfg.counts.get(label, 0)
        width = round(days * steps_per_day)
        starts = _feasible_starts(in_split, night, scored, width, cfg.min_observed_fraction)
        if starts.size == 0:
            log.warning(
                "%s gaps (%s days) fit nowhere inside the %s split (every window must lie "
                "in the split, with %.0f %% of its night observed): none placed",
                label,
                days,
                split,
                100 * cfg.min_observed_fraction,
            )
            continue
        for rep in range(cfg.replicates):
            rng = np.random.default_rng([cfg.seed, rep])
            taken: list[tuple[int, int]] = []
            for a in rng.permutation(starts)[: cfg.max_tries]:
                if len(taken) >= want:
                    break
                b = int(a) + width
                if any(a < tb and ta < b for ta, tb in taken):
                    continue
                taken.append((int(a), b))
            if len(taken) < want:
                log.warning(
                    "%s placement %d: placed only %d of %d %s gaps",
                    split,
                    rep,
                    len(taken),
                    want,
                    label,
                )
            for k, (a, b) in enumerate(sorted(taken)):
                rows.append(
                    {
                        "gap_id": f"{split}-r{rep}-{label}-{k:02d}",
                        "split": split,
                        "replicate": rep,
                        "label": label,
                        "length_days": float(days),
                        "start": ts.iloc[a],
                        "end": ts.iloc[a] + width * STEP,
                        "n_scored": int(scored[a:b].sum()),
                    }
                )
    if not rows:
        raise DataError("model_table.parquet", f"no gap could be placed in split {split!r}")
    return pd.DataFrame(rows, columns=GAP_COLUMNS)


def place_all(table: pd.DataFrame, cfg: GapsConfig) -> pd.DataFrame:
    """The gaps of every split in ``cfg.splits`` (validation gaps choose a model's fill
    variant; test gaps score it)."""
    return pd.concat([place_gaps(table, cfg, s) for s in cfg.splits], ignore_index=True)


@dataclass
class GapIndex:
    """Grid positions of each gap: all rows ``[a, b)`` and the scored ones."""

    gap_id: str
    label: str
    a: int
    b: int
    scored: NDArray[np.int64]
    split: str = "test"
    replicate: int = 0


def index_gaps(table: pd.DataFrame, gaps: pd.DataFrame) -> list[GapIndex]:
    _check_grid(table)
    missing = [c for c in GAP_COLUMNS if c not in gaps.columns]
    if missing:
        raise DataError(
            "gaps.parquet",
            f"missing columns {missing}: a gap table from an older version? rerun gaps_nee",
            expected=f"columns {GAP_COLUMNS}",
        )
    ts = table[schema.TIMESTAMP_START]
    scored = scored_mask(table)
    out = []
    for g in gaps.itertuples(index=False):
        a = int(ts.searchsorted(g.start))
        b = int(ts.searchsorted(g.end))
        idx = np.arange(a, b)
        out.append(
            GapIndex(
                str(g.gap_id), str(g.label), a, b, idx[scored[a:b]], str(g.split), int(g.replicate)
            )
        )
    return out


FRAME_COLUMNS = [
    "gap_id",
    "split",
    "replicate",
    "label",
    "timestamp",
    "observed",
    "predicted",
    "how",
]


def _frame(
    gaps: list[GapIndex], table: pd.DataFrame, preds: Mapping[str, NDArray[Any]]
) -> pd.DataFrame:
    """Long table of scored points: gap, time, observed, predicted (NaN where the filler could
    not predict) and how it was predicted. Every filler lists the same points in the same
    order, so fillers are compared point by point (:mod:`pernn.nee.scoring`)."""
    if not gaps:
        return pd.DataFrame({c: [] for c in FRAME_COLUMNS})
    ts = table[schema.TIMESTAMP_START].to_numpy()
    obs = table[schema.NEE].to_numpy(np.float64)
    sizes = [g.scored.size for g in gaps]
    idx = np.concatenate([g.scored for g in gaps])

    def per_gap(values: list[Any]) -> NDArray[Any]:
        return np.repeat(np.asarray(values, dtype=object), sizes)

    return pd.DataFrame(
        {
            "gap_id": per_gap([g.gap_id for g in gaps]).astype(str),
            "split": per_gap([g.split for g in gaps]).astype(str),
            "replicate": np.repeat([g.replicate for g in gaps], sizes).astype(np.int64),
            "label": per_gap([g.label for g in gaps]).astype(str),
            "timestamp": ts[idx],
            "observed": obs[idx],
            "predicted": np.concatenate(
                [np.asarray(preds[g.gap_id], dtype=np.float64)[g.scored - g.a] for g in gaps]
            ),
            "how": np.concatenate([preds[f"{g.gap_id}:how"][g.scored - g.a] for g in gaps]),
        }
    )


def _last_observed_nights(table: pd.DataFrame, starts: NDArray[np.int64]) -> NDArray[np.float64]:
    """For each row in ``starts``: the last observed night NEE before it (NaN if none)."""
    scored = scored_mask(table)
    nee = table[schema.NEE].to_numpy(np.float64)
    last = np.where(scored, np.arange(scored.size), -1)
    last = np.maximum.accumulate(last)  # last[i]: the last scored row at or before i
    prev = np.where(starts > 0, last[np.clip(starts - 1, 0, None)], -1)
    return np.where(prev >= 0, nee[np.clip(prev, 0, None)], np.nan)


def fill_persistence(table: pd.DataFrame, gaps: list[GapIndex]) -> pd.DataFrame:
    carry = _last_observed_nights(table, np.asarray([g.a for g in gaps], dtype=np.int64))
    preds: dict[str, NDArray[Any]] = {}
    for g, value in zip(gaps, carry, strict=True):
        preds[g.gap_id] = np.full(g.b - g.a, value)
        preds[f"{g.gap_id}:how"] = np.full(g.b - g.a, "carry", dtype=object)
    return _frame(gaps, table, preds)


def fill_partition_reco(table: pd.DataFrame, gaps: list[GapIndex]) -> pd.DataFrame:
    reco = table[schema.RECO].to_numpy(np.float64)
    preds: dict[str, NDArray[Any]] = {}
    for g in gaps:
        preds[g.gap_id] = reco[g.a : g.b]
        preds[f"{g.gap_id}:how"] = np.full(g.b - g.a, "partition", dtype=object)
    return _frame(gaps, table, preds)


def fill_mds(
    table: pd.DataFrame, gaps: list[GapIndex], cfg: MDSConfig | None = None
) -> pd.DataFrame:
    cfg = cfg or MDSConfig()
    preds: dict[str, NDArray[Any]] = {}
    for g in gaps:
        values = np.full(g.b - g.a, np.nan)
        how = np.full(g.b - g.a, "", dtype=object)
        v, src = mds_fill_points(table, g.scored, (g.a, g.b), cfg)
        values[g.scored - g.a] = v
        how[g.scored - g.a] = src
        preds[g.gap_id] = values
        preds[f"{g.gap_id}:how"] = how
    return _frame(gaps, table, preds)


def _network_reco(
    predictor: Predictor,
    x_all: NDArray[np.float64],
    ta_all: NDArray[np.float64],
    rows: NDArray[np.int64],
    nee_mean: float,
    iterations: int,
) -> NDArray[np.float64]:
    """The network's own respiration at ``rows``: the fixed point of ``NEE = Reco(x, NEE)``
    (the heads see NEE_t) in ``iterations`` steps from the training mean, one batched call
    per step. It reads drivers only, never NEE."""
    guess = np.full(rows.size, nee_mean)
    for _ in range(iterations):
        guess = predictor.reco(x_all[rows], guess, ta_all[rows])
    return np.asarray(guess, dtype=np.float64)


def fill_gaps(
    predictor: Predictor,
    table: pd.DataFrame,
    gaps: list[GapIndex],
    features: tuple[str, ...],
    nee_mean: float,
    mode: str = "rollout",
    anchor_iterations: int = 5,
    calibration_days: float = 7.0,
    hidden: tuple[str, ...] = (),
) -> pd.DataFrame:
    """Fill every gap with ``predictor`` (``mode``: ``rollout``, ``reco`` or ``reco_cal``), all
    gaps advanced in lock-step so each step is one batched call.

    ``hidden``: drivers measured by the same system as NEE (eddy-covariance H, LE, tau, u*)
    that fail with it in a real gap: inside its gap they are treated as missing, so a model
    that needs one of them predicts inside the gap only from the row before the gap (the
    roll-out's first step) and is otherwise NaN (scoring falls back; its coverage shows it).

    Each gap is its own experiment: observed NEE inside it is never read (roll-outs read the
    value just before the gap and the last observed night value for the carry anchor;
    ``reco_cal`` reads the week on either side), so gaps of different lengths may overlap.
    ``tests/unit/nee/test_gapfill.py`` poisons a gap's NEE and checks its fill does not change.
    Where the model cannot predict (a driver missing) the prediction is NaN: scoring
    (:mod:`pernn.nee.scoring`) puts every filler on the same points."""
    x_all = table[list(features)].to_numpy(np.float64)
    ta_all = table[schema.TA].to_numpy(np.float64) + schema.ZERO_CELSIUS_K
    nee_obs = table[schema.NEE].to_numpy(np.float64)
    night = table[schema.IS_NIGHT].fillna(False).to_numpy(bool)
    x_ok = np.isfinite(x_all).all(axis=1) & np.isfinite(ta_all)
    # inside its own gap a row's drivers are usable only if the model needs no hidden driver
    x_ok_inside = x_ok & (not any(f in hidden for f in features))
    starts = np.asarray([g.a for g in gaps], dtype=np.int64)
    lengths = np.asarray([g.b - g.a for g in gaps], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    rows = np.concatenate([np.arange(g.a, g.b) for g in gaps])  # flat: gap k at offsets[k]
    flat = np.full(rows.size, np.nan)
    how = np.full(rows.size, "", dtype=object)

    # the network's own Reco for every usable night row of the gaps (no state involved)
    anchor = np.full(len(table), np.nan)
    if predictor.has_reco:
        r = np.unique(rows[x_ok_inside[rows] & night[rows]])
        if r.size:
            anchor[r] = _network_reco(predictor, x_all, ta_all, r, nee_mean, anchor_iterations)

    if mode in ("reco", "reco_cal"):
        if not predictor.has_reco:
            raise TypeError(f"{predictor.name} has no respiration estimate for mode {mode!r}")
        flat = anchor[rows].copy()
        if mode == "reco_cal":
            usable = night & x_ok & np.isfinite(nee_obs)
            window = _calibration_rows(gaps, usable, calibration_days)
            modelled = np.full(len(table), np.nan)
            need = np.setdiff1d(window, rows)
            modelled[rows] = anchor[rows]
            need = np.union1d(need, window[~np.isfinite(modelled[window])])
            if need.size:
                modelled[need] = _network_reco(
                    predictor, x_all, ta_all, need, nee_mean, anchor_iterations
                )
            for k, g in enumerate(gaps):
                seg = slice(offsets[k], offsets[k + 1])
                flat[seg] *= _calibration(modelled, nee_obs, usable, g.a, g.b, calibration_days)
        how[:] = mode
        return _frame_flat(gaps, table, flat, how, offsets)

    gap_start = np.repeat(starts, lengths)  # per flat position: the start of its gap
    if not predictor.uses_state:  # drivers-only model: no state to carry
        prev = rows - 1
        prev_c = np.clip(prev, 0, None)
        prev_ok = np.where(prev >= gap_start, x_ok_inside[prev_c], x_ok[prev_c])
        use_prev = (prev >= 0) & prev_ok
        src = np.where(use_prev, prev, rows)
        ok = np.where(use_prev, True, x_ok_inside[rows])
        flat[ok] = predictor.step(x_all[src[ok]], np.zeros(ok.sum()), ta_all[src[ok]])
        how[:] = np.where(use_prev, "step", "drivers_at_t")
        return _frame_flat(gaps, table, flat, how, offsets)

    # roll forward, all gaps in lock-step over their positions (vectorised over gaps)
    before = starts - 1
    has_before = before >= 0
    b_idx = np.clip(before, 0, None)
    state = np.where(
        has_before & night[b_idx] & np.isfinite(nee_obs[b_idx]), nee_obs[b_idx], np.nan
    )
    carry = _last_observed_nights(table, starts)
    for p in range(int(lengths.max())):
        active = np.flatnonzero(p < lengths)
        i = starts[active] + p
        pos = offsets[active] + p
        prev_state = state[active]
        state[active] = np.nan
        is_night = night[i]
        im1 = np.clip(i - 1, 0, None)
        src_ok = x_ok[im1] if p == 0 else x_ok_inside[im1]  # row i-1 is inside the gap for p > 0
        can_step = is_night & np.isfinite(prev_state) & (i > 0) & night[im1] & src_ok
        anch = is_night & ~can_step & np.isfinite(anchor[i])
        # carry the last value only where the model could step on from it: with the row's own
        # drivers missing (or hidden) the model has nothing to run on and leaves the point NaN
        carr = is_night & ~can_step & ~anch & x_ok_inside[i]
        flat[pos[anch]] = anchor[i[anch]]
        how[pos[anch]] = "anchor_reco"
        state[active[anch]] = anchor[i[anch]]
        flat[pos[carr]] = carry[active[carr]]
        how[pos[carr]] = "anchor_carry"
        state[active[carr]] = carry[active[carr]]
        if can_step.any():
            src = im1[can_step]
            v = predictor.step(x_all[src], prev_state[can_step], ta_all[src])
            flat[pos[can_step]] = v
            how[pos[can_step]] = "step"
            fin = np.isfinite(v)
            state[active[can_step][fin]] = v[fin]
        done = np.isfinite(flat[pos])
        carry[active[done]] = flat[pos[done]]
    return _frame_flat(gaps, table, flat, how, offsets)


def _frame_flat(
    gaps: list[GapIndex],
    table: pd.DataFrame,
    flat: NDArray[np.float64],
    how: NDArray[np.object_],
    offsets: NDArray[np.int64],
) -> pd.DataFrame:
    preds: dict[str, NDArray[Any]] = {}
    for k, g in enumerate(gaps):
        preds[g.gap_id] = flat[offsets[k] : offsets[k + 1]]
        preds[f"{g.gap_id}:how"] = how[offsets[k] : offsets[k + 1]]
    return _frame(gaps, table, preds)


def _side_rows(a: int, b: int, n: int, days: float) -> tuple[slice, slice]:
    """The ``days`` before row ``a`` and the ``days`` from row ``b`` (clipped to the table)."""
    w = round(days * 24 * 60 / schema.STEP_MINUTES)
    return slice(max(0, a - w), a), slice(b, min(n, b + w))


def _calibration_rows(
    gaps: list[GapIndex], usable: NDArray[np.bool_], days: float
) -> NDArray[np.int64]:
    """Every usable row in the calibration windows of ``gaps``."""
    parts = []
    for g in gaps:
        for sl in _side_rows(g.a, g.b, usable.size, days):
            parts.append(sl.start + np.flatnonzero(usable[sl]))
    return np.unique(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)


def _ratio(
    modelled: NDArray[np.float64],
    nee_obs: NDArray[np.float64],
    usable: NDArray[np.bool_],
    sl: slice,
) -> float | None:
    """Observed / modelled night NEE over rows ``sl`` (None without 3 observed nights)."""
    idx = sl.start + np.flatnonzero(usable[sl] & np.isfinite(modelled[sl]))
    if idx.size < 3:
        return None
    model_sum = float(np.sum(modelled[idx]))
    if model_sum <= 0:
        return None
    return float(np.clip(np.sum(nee_obs[idx]) / model_sum, 0.2, 5.0))


def _interpolate_sides(before: float | None, after: float | None, n: int) -> NDArray[np.float64]:
    """A per-row value across a gap of ``n`` rows: linear in time from the value before to the
    value after, one side alone when the other is missing, NaN when both are."""
    if before is None and after is None:
        return np.full(n, np.nan)
    if before is None or after is None:
        return np.full(n, before if before is not None else after, dtype=np.float64)
    frac = (np.arange(n) + 0.5) / n
    return np.asarray(before + (after - before) * frac, dtype=np.float64)


def _calibration(
    modelled: NDArray[np.float64],
    nee_obs: NDArray[np.float64],
    usable: NDArray[np.bool_],
    a: int,
    b: int,
    days: float,
) -> NDArray[np.float64]:
    """Per-row factor for rows ``[a, b)``: the ratio of observed to ``modelled`` night NEE over
    ``days`` before the gap and over ``days`` after it, interpolated linearly in time across
    the gap (one side alone when the other has no observed night; 1 when neither has). It
    rescales a model's Reco to the ecosystem's current level, as MDS uses nearby data."""
    lo, hi = _side_rows(a, b, usable.size, days)
    factor = _interpolate_sides(
        _ratio(modelled, nee_obs, usable, lo), _ratio(modelled, nee_obs, usable, hi), b - a
    )
    return np.where(np.isfinite(factor), factor, 1.0)


def _fit_rb(t_k: NDArray[np.float64], nee: NDArray[np.float64], e0: float) -> float | None:
    """rb of ``nee = rb * LT(1, E0, T)`` by regression through the origin (REddyProc's
    ``sRegrRref``); None with fewer than 3 points or a non-positive estimate."""
    from pernn.flux.lloyd_taylor import fit_rb_fixed_e0

    if t_k.size < 3 or not np.isfinite(e0):
        return None
    rb = fit_rb_fixed_e0(t_k, nee, e0).rb
    return rb if np.isfinite(rb) and rb > 0 else None


def fill_lloyd_taylor(
    table: pd.DataFrame,
    gaps: list[GapIndex],
    days: float = 7.0,
    mode: str = "fit",
    rb_base: float | None = None,
) -> pd.DataFrame:
    """The physics alone: Lloyd-Taylor Reco with the site-year's E0 and a reference
    respiration from observed nights **outside** the gap, no network.

    ``mode="fit"`` (``lloyd_taylor``): rb fitted with E0 fixed (regression through the origin,
    as the partitioning's rb) on the observed nights of the ``days`` before and the ``days``
    after the gap, interpolated linearly in time across it. ``mode="cal"``
    (``lloyd_taylor_cal``): the networks' calibration step applied to Lloyd-Taylor with a
    constant ``rb_base`` (the training split's mean rb): the ratio of observed to modelled
    night NEE before and after the gap, interpolated, exactly as ``reco_cal`` rescales a
    network's Reco. E0 is the partitioning's yearly value at each row (one number per year,
    fitted on that year's nights, gap included: the only information from inside the gap)."""
    from pernn.flux.lloyd_taylor import respiration

    t_k = table[schema.TA].to_numpy(np.float64) + schema.ZERO_CELSIUS_K
    e0 = table[schema.E0].to_numpy(np.float64)
    nee_obs = table[schema.NEE].to_numpy(np.float64)
    usable = scored_mask(table) & np.isfinite(t_k) & np.isfinite(e0)
    n = len(table)
    preds: dict[str, NDArray[Any]] = {}
    for g in gaps:
        seg_t, seg_e0 = t_k[g.a : g.b], e0[g.a : g.b]
        lo, hi = _side_rows(g.a, g.b, n, days)
        if mode == "fit":
            sides = []
            for sl in (lo, hi):
                idx = sl.start + np.flatnonzero(usable[sl])
                e0_side = float(np.median(e0[idx])) if idx.size else float("nan")
                sides.append(_fit_rb(t_k[idx], nee_obs[idx], e0_side))
            rb = _interpolate_sides(sides[0], sides[1], g.b - g.a)
            values = respiration(rb, seg_e0, seg_t)
        elif mode == "cal":
            if rb_base is None:
                raise ValueError("fill_lloyd_taylor(mode='cal') needs rb_base")
            modelled = np.full(n, np.nan)
            for sl in (lo, hi, slice(g.a, g.b)):
                modelled[sl] = respiration(rb_base, e0[sl], t_k[sl])
            factor = _calibration(modelled, nee_obs, usable, g.a, g.b, days)
            values = factor * modelled[g.a : g.b]
        else:
            raise ValueError(f"fill_lloyd_taylor: mode must be 'fit' or 'cal', got {mode!r}")
        preds[g.gap_id] = np.asarray(values, dtype=np.float64)
        preds[f"{g.gap_id}:how"] = np.full(g.b - g.a, f"lloyd_taylor_{mode}", dtype=object)
    return _frame(gaps, table, preds)
