"""Gap-conditioned full-day networks: a learning block that starts from what the daytime physics
knows outside the gap.

The static full-day networks (:mod:`pernn.nee.fullday_model`, ``inputs: drivers``) see the
drivers only and learn one light response for all years; the physics alone (``lasslop``:
the daytime partitioning refitted with the gap's NEE hidden) uses the windows around the gap
and wins by day. A gap-conditioned network (``inputs: gap``) gets, besides the drivers, what a
gap-filler knows at fill time:

- the parameters of the nearest good window of that refit (``alpha``, ``beta0``, ``k``,
  ``rb``, ``e0``, all fitted outside the gap), the distance to that window's centre in days
  (how stale they are), and the physics alone's NEE at the half hour.

Trained on **simulated gaps in the training years** (the test years are never seen): seeded
placements of the night study's gap lengths and counts (``nee_gaps``) inside the train split
(fitting) and the validation split (early stopping), each placement's gaps hidden together and
the years refitted as for the test gaps, so the inputs have the distribution they have in a real
gap. Targets: the measured NEE inside the simulated gaps; Phase I labels: the parameters of the
nearest window of the partitioning **with** the data (what the light response was), so the
learning block learns to correct parameters estimated outside a gap towards those inside it.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
import torch
from numpy.typing import NDArray

from pernn import schema
from pernn.baselines.trees import TreeRegressor
from pernn.flux import daytime
from pernn.nee import fullday_model as fm
from pernn.nee.config import GapsConfig
from pernn.nee.fullday import (
    Gap,
    GapTrainingConfig,
    LasslopContext,
    index_gaps,
    lasslop_context,
)
from pernn.nee.fullday_trees import TrainedTree, predict_x
from pernn.train.loop import predict

log = logging.getLogger(__name__)

PRIORS = tuple(f"{name}_local" for name in fm.LABELS)  # batch keys: priors of relative heads
CONTEXT_INPUTS = (*PRIORS, "nee_lasslop", "window_distance_days")
GAP_INPUTS = (*fm.INPUTS, *CONTEXT_INPUTS)
CONTEXT = (*fm.CONTEXT, *PRIORS)  # what a gap-conditioned model may read besides x
SPLITS = ("train", "val")  # simulated gaps: fitting, early stopping


def gap_rows(gaps: Sequence[Gap]) -> NDArray[np.int64]:
    return np.concatenate([np.arange(g.a, g.b, dtype=np.int64) for g in gaps])


def gap_features(
    x_drivers: NDArray[np.float64], ctx: LasslopContext, rows: NDArray[np.int64]
) -> NDArray[np.float64]:
    """The inputs of :data:`GAP_INPUTS` at ``rows`` (NaN where the refit has no window)."""
    cols = [
        x_drivers[rows],
        *(ctx.params[name][rows, None] for name in fm.LABELS),
        ctx.nee[rows, None],
        ctx.distance_days[rows, None],
    ]
    return np.hstack(cols)


def simulated_placements(
    clean: pd.DataFrame,
    split: NDArray[np.object_],
    day: NDArray[np.bool_],
    gaps_cfg: GapsConfig,
    which: str,
    cfg: GapTrainingConfig,
) -> list[list[Gap]]:
    """Seeded placements of ``gaps_cfg``'s lengths and counts inside split ``which``, one list
    of gaps per (length, placement): the gaps hidden together."""
    from pernn.nee.gaps import place_gaps

    table = pd.DataFrame(
        {
            schema.TIMESTAMP_START: clean[schema.TIMESTAMP_START].to_numpy(),
            schema.SPLIT: split,
            schema.IS_NIGHT: ~np.asarray(day, dtype=bool),
            schema.NEE: clean[schema.NEE].to_numpy(),
        }
    )
    sim = dataclasses.replace(gaps_cfg, replicates=cfg.replicates, seed=cfg.seed, splits=(which,))
    placed = place_gaps(table, sim, which)
    groups: dict[tuple[str, int], list[Gap]] = {}
    for g in index_gaps(clean, placed, [which]):
        groups.setdefault((g.label, g.replicate), []).append(g)
    return [groups[k] for k in sorted(groups)]


def _tensors(
    base: fm.FullDayData, rows: NDArray[np.int64], x: NDArray[np.float64], targets: bool
) -> dict[str, torch.Tensor]:
    idx = torch.as_tensor(rows)
    keys = (*fm.CONTEXT, fm.OUTPUT, *fm.LABELS) if targets else fm.CONTEXT
    local = len(fm.INPUTS)  # the priors are the first context inputs, in PRIORS order
    return {
        "x": torch.as_tensor(x.astype(np.float32)),
        **{k: base.tensors[k][idx] for k in keys},
        **{
            k: torch.as_tensor(x[:, local + j : local + j + 1].astype(np.float32))
            for j, k in enumerate(PRIORS)
        },
    }


def build_gap_data(
    clean: pd.DataFrame,
    drivers: pd.DataFrame,
    base: fm.FullDayData,
    day_cfg: daytime.DaytimeConfig,
    placements: Mapping[str, Sequence[Sequence[Gap]]],
) -> fm.FullDayData:
    """The training rows of the gap-conditioned networks: every half hour inside the simulated
    gaps (per split), its inputs from the refit of its placement, its targets from ``base``."""
    x_drivers = base.tensors["x"].numpy().astype(np.float64)
    rows_all, feats_all, split_all = [], [], []
    for which, groups in placements.items():
        for members in groups:
            ctx = lasslop_context(clean, drivers, members, day_cfg)
            rows = gap_rows(members)
            feats = gap_features(x_drivers, ctx, rows)
            ok = np.isfinite(feats).all(axis=1)
            rows_all.append(rows[ok])
            feats_all.append(feats[ok])
            split_all.append(np.full(int(ok.sum()), which, dtype=object))
            log.info(
                "simulated %s gaps (%s, placement %d): %d half hours, %d with measured NEE",
                which,
                members[0].label,
                members[0].replicate,
                int(ok.sum()),
                int(np.isfinite(clean[schema.NEE].to_numpy()[rows[ok]]).sum()),
            )
    rows = np.concatenate(rows_all)
    return fm.FullDayData(
        _tensors(base, rows, np.concatenate(feats_all), targets=True),
        np.concatenate(split_all),
        CONTEXT,
    )


def predict_rows(
    net: fm.TrainedDayNet | TrainedTree | TreeRegressor | torch.nn.Module,
    base: fm.FullDayData,
    ctx: LasslopContext,
    rows: NDArray[np.int64],
) -> dict[str, NDArray[np.float64]]:
    """A gap-conditioned network's outputs (NEE, the heads' parameters, the physics' NEE; a
    tree: NEE) at ``rows`` of ``base``, from the refit ``ctx``: arrays of ``len(rows)``, NaN
    where the refit has no window."""
    x_drivers = base.tensors["x"].numpy().astype(np.float64)
    feats = gap_features(x_drivers, ctx, rows)
    if isinstance(net, (TrainedTree, TreeRegressor)):
        return {fm.OUTPUT: predict_x(net, feats)}
    model = net.model if isinstance(net, fm.TrainedDayNet) else net
    ok = np.isfinite(feats).all(axis=1)
    out: dict[str, NDArray[np.float64]] = {}
    if ok.any():
        pred = predict(model, _tensors(base, rows[ok], feats[ok], targets=False))
        for key, v in pred.items():
            if v.ndim == 2 and v.shape[1] == 1:
                out[key] = np.full(len(rows), np.nan)
                out[key][ok] = v.numpy().ravel().astype(np.float64)
    return out


def predict_gaps(
    net: fm.TrainedDayNet | TrainedTree,
    base: fm.FullDayData,
    ctx: LasslopContext,
    gaps: Sequence[Gap],
) -> NDArray[np.float64]:
    """A gap-conditioned network's NEE at every row of ``gaps`` (NaN elsewhere and where the
    refit ``ctx`` of these gaps has no window)."""
    rows = gap_rows(gaps)
    out = np.full(base.tensors["x"].shape[0], np.nan)
    pred = predict_rows(net, base, ctx, rows)
    if fm.OUTPUT in pred:
        out[rows] = pred[fm.OUTPUT]
    return out


def physics_alone_mae(data: fm.FullDayData, which: str = "val") -> float:
    """The physics alone's NEE MAE on the simulated gaps of split ``which`` (the rows and the
    metric of the gap-conditioned networks' validation MAE)."""
    rows = data.rows(which)
    j = GAP_INPUTS.index("nee_lasslop")
    pred = rows["x"][:, j].numpy().astype(np.float64)
    y = rows[fm.OUTPUT].numpy().ravel().astype(np.float64)
    return float(np.abs(pred - y).mean())
