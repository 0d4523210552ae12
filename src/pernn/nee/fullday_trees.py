"""Trees as full-day rivals (``nee_fullday.trees``): RandomForest and XGBoost on the same rows
and inputs as the full-day networks, so the learning block is judged against learners that
get the same information without the physics.

- ``inputs: drivers``: the static networks' inputs (MDS-filled Rg, Tair, VPD, potential
  radiation, time encodings), every half hour of the training years; a gap's fill is the
  prediction from its drivers.
- ``inputs: gap``: the gap-conditioned networks' inputs (those drivers plus the daytime physics
  refitted outside the gap: the neighbouring windows' parameters, the distance to them, the
  physics' NEE), trained on the same simulated gaps (:mod:`pernn.nee.fullday_gap`).

XGBoost stops early on the validation rows (never on test); both are seeded by the networks'
seeds (``nee_fullday.train.seeds``). Models under ``models/nee_fullday/<name>/seed_<k>/``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from pernn.baselines.trees import TreeRegressor
from pernn.errors import DataError
from pernn.nee import fullday_model as fm

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FullDayTree:
    """One entry of ``nee_fullday.trees``."""

    kind: Literal["random_forest", "xgboost"]
    inputs: Literal["drivers", "gap"] = "drivers"
    params: dict[str, Any] = field(default_factory=dict)  # passed to the estimator
    description: str = ""


@dataclass
class TrainedTree:
    name: str
    seed: int
    inputs: str
    model: TreeRegressor
    val_mae: float


def _xy(rows: dict[str, Any]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    return rows["x"].numpy(), rows[fm.OUTPUT].numpy().ravel()


def fit_tree(name: str, entry: FullDayTree, data: fm.FullDayData, seed: int) -> TrainedTree:
    """Fit on the train rows with measured NEE (XGBoost: early stopping on the validation
    rows) and score the validation rows."""
    x, y = _xy(data.rows("train"))
    xv, yv = _xy(data.rows("val"))
    if len(y) == 0 or len(yv) == 0:
        raise DataError(
            "<full-day table>",
            f"{name}: no measured NEE in the train ({len(y)}) or validation ({len(yv)}) rows",
        )
    model = TreeRegressor(entry.kind, False, dict(entry.params), seed)
    none, none_v = np.zeros(len(x), np.float32), np.zeros(len(xv), np.float32)
    val = model.fit(x, none, y, xv, none_v, yv)
    mae = float(val["val/nee_next_mae"])  # the tree contract's name; here the NEE itself
    log.info(
        "full-day %s seed %d: validation NEE MAE %.3f (%d train, %d validation rows)",
        name,
        seed,
        mae,
        len(y),
        len(yv),
    )
    return TrainedTree(name, seed, entry.inputs, model, mae)


def predict_x(tree: TrainedTree | TreeRegressor, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The tree's NEE per row of ``x`` (NaN where an input is missing)."""
    model = tree.model if isinstance(tree, TrainedTree) else tree
    ok = np.isfinite(x).all(axis=1)
    out = np.full(len(x), np.nan)
    if ok.any():
        none = np.zeros(int(ok.sum()), np.float32)
        out[ok] = model.predict(x[ok].astype(np.float32), none)
    return out


def save_tree(tree: TrainedTree, out: Path) -> Path:
    return tree.model.save(Path(out) / "model.joblib")
