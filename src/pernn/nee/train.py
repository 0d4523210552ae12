"""Train one NEE model for one seed: networks through the phased trainer, trees directly.

Outputs in ``out_dir``: the model (``model.pt`` loadable with ``weights_only=True``, or
``model.joblib`` for trees), ``history.csv`` (per-epoch losses, for ``dvc plots``) and
a summary (validation metrics, parameter counts, timings, the MLflow run id) that the stage
writes to its metrics file.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from pernn import io
from pernn.baselines.trees import TreeRegressor
from pernn.config import to_dict
from pernn.nee.config import ModelEntry, NeuralEntry, TrainNeeConfig, TreeEntry
from pernn.nee.data import OUTPUT, NeeSplit, problem_spec, target_std
from pernn.nee.export import flat_model, input_example
from pernn.nn.checkpoint import save_model
from pernn.tracking import Run, Tracker
from pernn.train import runs
from pernn.train.loop import EpochCallback

log = logging.getLogger(__name__)


def model_tags(name: str, entry: ModelEntry) -> dict[str, str]:
    """Run tags a user filters by in the MLflow UI (ablation flags)."""
    if isinstance(entry, NeuralEntry):
        return runs.network_tags(name, entry.net)
    return {
        "model": name,
        "family": entry.kind,
        "physics": "none",
        "physics_mode": "none",
        "residual": "no",
        "uses_nee_t": str(entry.use_nee_t).lower(),
    }


def group_config(entry: ModelEntry, train_cfg: TrainNeeConfig) -> dict[str, Any]:
    """What identifies a model's configuration (its parent run, with the data version)."""
    cfg: dict[str, Any] = {"entry": to_dict(entry)}
    if isinstance(entry, NeuralEntry):
        cfg["train"] = to_dict(train_cfg.train_config(entry.schedule))
    return cfg


def train_neural(
    name: str,
    entry: NeuralEntry,
    splits: Mapping[str, NeeSplit],
    train_cfg: TrainNeeConfig,
    physics_params: Mapping[str, Mapping[str, Any]],
    seed: int,
    out_dir: Path,
    run: Run,
    tracker: Tracker | None = None,
    callbacks: Sequence[EpochCallback] = (),
) -> dict[str, Any]:
    """Build, train (phases from the entry's schedule) and save one network."""
    problem = problem_spec(splits["train"])
    trained = runs.fit_network(
        name,
        entry.net,
        problem,
        physics_params,
        train_cfg,
        entry.schedule,
        splits["train"].tensors,
        splits["val"].tensors,
        target_std(problem),
        seed,
        OUTPUT,
        callbacks,
    )
    model, result = trained.model, trained.result
    run.log_history(result.history)
    save_model(
        model,
        out_dir / "model.pt",
        entry.net,
        problem,
        physics_params,
        meta={"name": name, "seed": seed},
    )
    io.write_csv(pd.DataFrame(result.history), out_dir / "history.csv", index=False)
    summary = trained.summary(name, seed)
    summary["final_lr"] = result.history[-1].get("lr") if result.history else None
    if tracker is not None and train_cfg.log_model:
        tracker.log_model(run, flat_model(model), input_example(splits["val"]))
    return summary


def train_tree(
    name: str, entry: TreeEntry, splits: Mapping[str, NeeSplit], seed: int, out_dir: Path
) -> dict[str, Any]:
    tr, va = splits["train"].tensors, splits["val"].tensors
    model = TreeRegressor(entry.kind, entry.use_nee_t, dict(entry.params), seed)
    val = model.fit(
        tr["x"].numpy(),
        tr["nee_t"].numpy(),
        tr["nee_next"].numpy(),
        va["x"].numpy(),
        va["nee_t"].numpy(),
        va["nee_next"].numpy(),
    )
    model.save(out_dir / "model.joblib")
    rows = [{"phase": "fit", "epoch": 0, "global_epoch": 0, **val}]
    io.write_csv(pd.DataFrame(rows), out_dir / "history.csv", index=False)
    return {
        "model": name,
        "seed": seed,
        "parameters": {"total": 0},
        "best_iteration": model.best_iteration,
        "val": {k[4:]: v for k, v in val.items()},
    }


def train_seed(
    name: str,
    entry: ModelEntry,
    splits: Mapping[str, NeeSplit],
    train_cfg: TrainNeeConfig,
    physics_params: Mapping[str, Mapping[str, Any]],
    seed: int,
    out_dir: Path,
    run: Run,
    tracker: Tracker | None = None,
    callbacks: Sequence[EpochCallback] = (),
) -> dict[str, Any]:
    """One seed of a network or a tree into ``out_dir`` (the tune stage's trials too)."""
    if isinstance(entry, NeuralEntry):
        return train_neural(
            name, entry, splits, train_cfg, physics_params, seed, out_dir, run, tracker, callbacks
        )
    return train_tree(name, entry, splits, seed, out_dir)
