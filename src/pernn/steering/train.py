"""Train one steering model for one seed through the shared phased trainer.

Outputs in the seed's folder: ``model.pt`` (weights, config, problem spec and the resolved
pure-pursuit constants; loadable with ``weights_only=True``), ``policy.npz`` (the numpy twin the
live evaluation drives with), ``history.csv`` (per-epoch losses) and the summary the stage
writes to its metrics file (parameter counts, phases, validation metrics, MLflow run ids).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from pernn import io
from pernn.config import to_dict
from pernn.nn.checkpoint import save_model
from pernn.nn.registry import build_model, parameter_table
from pernn.steering.config import SteeringEntry, TrainSteeringConfig
from pernn.steering.data import OUTPUT, SteeringSplit, problem_spec, target_std
from pernn.steering.policy import export
from pernn.tracking import Run, Tracker, config_digest
from pernn.train.loop import EpochCallback, FitResult, fit

log = logging.getLogger(__name__)

CASE_STUDY = "steering"


@dataclass
class TrainContext:
    data_version: str
    git_commit: str
    dvc_stage: str = ""
    car: dict[str, Any] = field(default_factory=dict)  # wheelbase and where it came from
    tuned: bool = False  # trained at the tune stage's best configuration
    extra_tags: dict[str, str] = field(default_factory=dict)


def model_tags(name: str, entry: SteeringEntry, n_tracks: int) -> dict[str, str]:
    net = entry.net
    return {
        "model": name,
        "family": "neural",
        "physics": net.physics or "none",
        "physics_mode": net.physics_mode if net.physics else "none",
        "residual": "no" if net.residual is None else f"yes ({net.residual.source})",
        "layer": net.encoder.layer,
        "train_set": entry.train_set,
        "train_tracks": str(n_tracks),
        "schedule": entry.schedule,
    }


def parent_group(
    name: str, entry: SteeringEntry, train_cfg: TrainSteeringConfig, ctx: TrainContext
) -> str:
    cfg = {
        "name": f"steering:{name}",
        "entry": to_dict(entry),
        "train": to_dict(train_cfg.train_config(entry.schedule)),
        "phase2_data": train_cfg.phase2_data,
        "stride": train_cfg.stride,
        "data": ctx.data_version,
        "tuned": ctx.tuned,
    }
    return config_digest(cfg)


def _best_val(result: FitResult) -> dict[str, float]:
    if not result.history or not result.phases:
        return {}
    last = result.phases[-1]
    rows = [r for r in result.history if r["phase"] == last.name]
    best = next((r for r in rows if r["epoch"] == last.best_epoch), rows[-1])
    return {k[4:]: float(v) for k, v in best.items() if k.startswith("val/")}


def zero_output_layer(block: torch.nn.Module) -> None:
    """Zero the last linear layer of ``block``: a residual that starts as no correction."""
    last = [m for m in block.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()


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
    torch.manual_seed(seed)  # initial weights from the seed too
    model = build_model(entry.net, problem, physics_params)
    if train_cfg.zero_init_residual and model.residual is not None:
        zero_output_layer(model.residual)
    counts = parameter_table(model)
    log.info("%s seed %d: %d parameters %s", name, seed, counts["total"], counts)
    cfg = train_cfg.train_config(entry.schedule)
    result = fit(
        model,
        train.tensors,
        val.tensors,
        cfg,
        target_std(problem),
        seed=seed,
        output=OUTPUT,
        callbacks=callbacks,
    )
    run.log_history(result.history)
    meta = {"name": name, "seed": seed, "train_set": entry.train_set}
    save_model(model, out_dir / "model.pt", entry.net, problem, physics_params, meta=meta)
    if train_cfg.export_numpy:
        export(model).save(out_dir / "policy.npz")
    io.write_csv(pd.DataFrame(result.history), out_dir / "history.csv", index=False)
    return {
        "model": name,
        "seed": seed,
        "parameters": counts,
        "phases": [vars(p) for p in result.phases],
        "samples_per_second": result.samples_per_second,
        "val": _best_val(result),
    }


def train_one(
    name: str,
    entry: SteeringEntry,
    train: SteeringSplit,
    val: SteeringSplit,
    train_cfg: TrainSteeringConfig,
    physics_params: Mapping[str, Mapping[str, Any]],
    seed: int,
    out_dir: Path,
    tracker: Tracker,
    ctx: TrainContext,
    params_for_log: Mapping[str, Any],
    n_tracks: int,
) -> dict[str, Any]:
    """One seed with its MLflow run nested under the model's parent run."""
    tags = {
        "case_study": CASE_STUDY,
        **model_tags(name, entry, n_tracks),
        "tuned": str(ctx.tuned).lower(),
        "git_commit": ctx.git_commit,
        "data_version": ctx.data_version,
        "car": ctx.car.get("car", ""),
        "wheelbase_m": ctx.car.get("wheelbase_m", ""),
        **ctx.extra_tags,
    }
    parent = tracker.parent(name, parent_group(name, entry, train_cfg, ctx), tags)
    t0 = time.perf_counter()
    with (
        tracker.run(
            f"{name}-seed{seed}", {**tags, "seed": seed, "dvc_stage": ctx.dvc_stage}, parent
        ) as run,
        io.atomic_dir(out_dir) as tmp,
    ):
        run.log_params(params_for_log)
        summary = train_seed(name, entry, train, val, train_cfg, physics_params, seed, tmp, run)
        summary["seconds"] = time.perf_counter() - t0
        summary["n_rows"] = {"train": len(train), "val": len(val)}
        summary["run_id"] = run.run_id
        summary["parent_run_id"] = parent.run_id
        run.log_metrics({f"val/{k}": v for k, v in summary["val"].items()})
        run.log_metrics({"parameters": float(summary["parameters"]["total"])})
        run.set_tags({"parameters": summary["parameters"]["total"]})
        run.log_artifact(tmp / "history.csv")
    parent.set_tags({"parameters": summary["parameters"]["total"]})
    return summary
