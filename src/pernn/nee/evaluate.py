"""Evaluate trained NEE models on the test split: one-step metrics (the paper's Table 3) and
the fills of every artificial gap. Metric names: ``test/<metric>`` (NEE one step later) and
``test/<var>_mae`` for the intermediates. Gap fills are scored, all fillers on the same points,
by :mod:`pernn.nee.scoring` (stage ``score_nee``)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pernn import metrics
from pernn.baselines.mds import MDSConfig
from pernn.baselines.trees import TreeRegressor
from pernn.nee import gaps as gapfill
from pernn.nee.config import EvaluateNeeConfig, ModelEntry, NeuralEntry
from pernn.nee.data import NeeSplit
from pernn.nee.predictors import NeuralPredictor, Predictor, TreePredictor
from pernn.nn.checkpoint import load_model
from pernn.numerics import PINNED

log = logging.getLogger(__name__)

INTERMEDIATES = {  # model output -> label batch key
    "e0": "e0",
    "rb": "rb",
    "dta_dt": "dta_dt",
    "dnee_dt_total": "dnee_dt",
}


def inference_threads() -> int:
    """Set torch's intra-op threads to the pinned count (``OMP_NUM_THREADS``, see
    :mod:`pernn.numerics`) and return it.

    A network's predictions follow torch's thread count in their last bits (a matrix product
    split over other threads sums in another order). A stage that evaluates in a fresh process
    runs at this count; one that trains and evaluates in the same process (``nee_sites``)
    otherwise evaluated at whatever the training left: ``train_nee.threads`` after one-by-one
    training, the default after training in worker processes, and FR-Hes's 1-month FCNN-met
    MAE differed between the two in the 9th digit (measured)."""
    import torch

    n = int(PINNED["OMP_NUM_THREADS"])
    torch.set_num_threads(n)
    return n


def load_predictor(name: str, entry: ModelEntry, model_dir: Path) -> Predictor:
    """A trained seed, ready to predict. A network predicts with torch at the pinned thread
    count (:func:`inference_threads`), whatever ran before in this process."""
    if isinstance(entry, NeuralEntry):
        inference_threads()
        model, _ = load_model(model_dir / "model.pt")
        return NeuralPredictor(name, model)
    return TreePredictor(name, TreeRegressor.load(model_dir / "model.joblib"))


def _arrays(split: NeeSplit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = split.tensors
    return (
        t["x"].numpy().astype(np.float64),
        t["nee_t"].numpy().reshape(-1).astype(np.float64),
        t["ta_k"].numpy().reshape(-1).astype(np.float64),
    )


def one_step(
    predictor: Predictor, test: NeeSplit, cfg: EvaluateNeeConfig
) -> tuple[dict[str, float], pd.DataFrame]:
    """Test-split metrics of NEE_{t+1} and of the intermediate variables, and the predictions."""
    x, nee_t, ta_k = _arrays(test)
    out = predictor.outputs(x, nee_t, ta_k)
    y = test.tensors["nee_next"].numpy().reshape(-1)
    result = metrics.prefixed(
        metrics.regression_metrics(
            y,
            out["nee_next"],
            mmd_variant=cfg.mmd_variant,
            kl_variant=cfg.kl_variant,
        ),
        "test",
    )
    result["test/mmd_authors"] = metrics.mmd(y, out["nee_next"], variant="authors")
    result["test/kl_authors"] = metrics.kl_divergence(y, out["nee_next"], variant="authors")
    frame = pd.DataFrame(
        {
            "timestamp": test.frame["timestamp_start"].to_numpy(),
            "observed": y,
            "predicted": out["nee_next"],
        }
    )
    for key, label in INTERMEDIATES.items():
        if key in out:
            target = test.tensors[label].numpy().reshape(-1)
            result[f"test/{label}_mae"] = metrics.mae(target, out[key])
            result[f"test/{label}_r2"] = metrics.r2(target, out[key])
            frame[f"{label}_pred"] = out[key]
            frame[f"{label}_label"] = target
    return result, frame


FILL_MODES = ("rollout", "reco", "reco_cal")


def gap_fill(
    predictor: Predictor,
    table: pd.DataFrame,
    gaps: list[gapfill.GapIndex],
    features: tuple[str, ...],
    nee_mean: float,
    cfg: EvaluateNeeConfig,
) -> dict[str, pd.DataFrame]:
    """Roll-out (and, for models with a respiration estimate, driver-only and calibrated Reco)
    fills of every gap; scored later, with every other filler, by :mod:`pernn.nee.scoring`."""
    modes = FILL_MODES if predictor.has_reco else FILL_MODES[:1]
    return {
        mode: gapfill.fill_gaps(
            predictor,
            table,
            gaps,
            features,
            nee_mean,
            mode,
            cfg.anchor_iterations,
            cfg.calibration_days,
            cfg.hidden_in_gaps,
        )
        for mode in modes
    }


def reference_fill(
    name: str,
    table: pd.DataFrame,
    gaps: list[gapfill.GapIndex],
    cfg: EvaluateNeeConfig,
    rb_base: float | None = None,
) -> pd.DataFrame:
    """A reference filler's fills: ``persistence``, ``mds``, ``lloyd_taylor`` (the physics
    alone), ``lloyd_taylor_cal`` (the calibration step alone, on Lloyd-Taylor with
    ``rb_base``) or ``partition_reco``."""
    if name == "persistence":
        return gapfill.fill_persistence(table, gaps)
    if name == "mds":
        return gapfill.fill_mds(table, gaps, MDSConfig(**cfg.mds))  # type: ignore[arg-type]
    if name == "lloyd_taylor":
        return gapfill.fill_lloyd_taylor(table, gaps, cfg.calibration_days, "fit")
    if name == "lloyd_taylor_cal":
        return gapfill.fill_lloyd_taylor(table, gaps, cfg.calibration_days, "cal", rb_base)
    if name == "partition_reco":
        return gapfill.fill_partition_reco(table, gaps)
    raise ValueError(
        f"unknown reference gap-filler {name!r}: persistence, mds, lloyd_taylor, "
        "lloyd_taylor_cal or partition_reco"
    )


def reference_one_step(name: str, test: NeeSplit, cfg: EvaluateNeeConfig) -> dict[str, float]:
    """One-step metrics of the references that have one: persistence (NEE_{t+1} = NEE_t) and
    the partitioning's Reco at t+1 is not defined row-wise, so only persistence."""
    if name != "persistence":
        return {}
    y = test.tensors["nee_next"].numpy().reshape(-1)
    p = test.tensors["nee_t"].numpy().reshape(-1)
    out = metrics.prefixed(
        metrics.regression_metrics(y, p, mmd_variant=cfg.mmd_variant, kl_variant=cfg.kl_variant),
        "test",
    )
    out["test/mmd_authors"] = metrics.mmd(y, p, variant="authors")
    out["test/kl_authors"] = metrics.kl_divergence(y, p, variant="authors")
    return out


def aggregate_seeds(per_seed: Mapping[int, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """``{metric: {"mean": .., "sd": .., "n": ..}}`` over seeds."""
    keys = sorted({k for m in per_seed.values() for k in m})
    out: dict[str, dict[str, float]] = {}
    for k in keys:
        vals = [float(m[k]) for m in per_seed.values() if k in m]
        mean, sd = metrics.mean_sd(vals)
        out[k] = {"mean": mean, "sd": sd, "n": float(len(vals))}
    return out


def flat_summary(agg: Mapping[str, Mapping[str, float]]) -> dict[str, Any]:
    return {f"{k}_mean": v["mean"] for k, v in agg.items()} | {
        f"{k}_sd": v["sd"] for k, v in agg.items()
    }
