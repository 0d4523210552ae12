"""Train one steering model for one seed through the shared phased trainer.

Outputs in the seed's folder: ``model.pt`` (weights, config, problem spec and the resolved
pure-pursuit constants; loadable with ``weights_only=True``), ``policy.npz`` (the numpy twin the
live evaluation drives with), ``history.csv`` (per-epoch losses) and the summary the stage
writes to its metrics file (parameter counts, phases, validation metrics, MLflow run ids).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from pernn import io
from pernn.config import to_dict
from pernn.nn.checkpoint import save_model
from pernn.steering.config import SteeringEntry, TrainSteeringConfig
from pernn.steering.data import OUTPUT, SteeringSplit, problem_spec, target_std
from pernn.steering.policy import export
from pernn.tracking import Run
from pernn.train import runs
from pernn.train.loop import EpochCallback

log = logging.getLogger(__name__)


def model_tags(name: str, entry: SteeringEntry, n_tracks: int) -> dict[str, str]:
    return {
        **runs.network_tags(name, entry.net),
        "train_set": entry.train_set,
        "train_tracks": str(n_tracks),
        "schedule": entry.schedule,
    }


def group_config(entry: SteeringEntry, train_cfg: TrainSteeringConfig) -> dict[str, Any]:
    """What identifies a model's configuration (its parent run, with the data version)."""
    return {
        "entry": to_dict(entry),
        "train": to_dict(train_cfg.train_config(entry.schedule)),
        "phase2_data": train_cfg.phase2_data,
        "stride": train_cfg.stride,
    }


def train_seed(
    name: str,
    entry: SteeringEntry,
    train: SteeringSplit,
    val: SteeringSplit,
    train_cfg: TrainSteeringConfig,
    physics_params: Mapping[str, Mapping[str, Any]],
    seed: int,
    out_dir: Path,
    run: Run,
    callbacks: Sequence[EpochCallback] = (),
) -> dict[str, Any]:
    """Build, train (phases from the entry's schedule) and save one network into ``out_dir``;
    ``callbacks`` get every epoch's metrics (the tuning pruner)."""
    problem = problem_spec(train)
    trained = runs.fit_network(
        name,
        entry.net,
        problem,
        physics_params,
        train_cfg,
        entry.schedule,
        train.tensors,
        val.tensors,
        target_std(problem),
        seed,
        OUTPUT,
        callbacks,
    )
    model, result = trained.model, trained.result
    run.log_history(result.history)
    meta = {"name": name, "seed": seed, "train_set": entry.train_set}
    save_model(model, out_dir / "model.pt", entry.net, problem, physics_params, meta=meta)
    if train_cfg.export_numpy:
        export(model).save(out_dir / "policy.npz")
    io.write_csv(pd.DataFrame(result.history), out_dir / "history.csv", index=False)
    return trained.summary(name, seed)
