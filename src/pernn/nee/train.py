"""Train one NEE model for one seed: networks through the phased trainer, trees directly.

Outputs in ``out_dir``: the model (``model.pt`` loadable with ``weights_only=True``, or
``model.joblib`` for trees), ``history.csv`` (per-epoch losses, for ``dvc plots``) and
a summary (validation metrics, parameter counts, timings, the MLflow run id) that the stage
writes to its metrics file.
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
from pernn.baselines.trees import TreeRegressor
from pernn.config import to_dict
from pernn.nee.config import ModelEntry, NeuralEntry, TrainNeeConfig, TreeEntry
from pernn.nee.data import OUTPUT, NeeSplit, problem_spec, target_std
from pernn.nn.checkpoint import save_model
from pernn.nn.registry import build_model, parameter_table
from pernn.tracking import Run, Tracker, config_digest
from pernn.train.loop import EpochCallback, FitResult, fit

log = logging.getLogger(__name__)


@dataclass
class TrainContext:
    """Everything besides the model entry that identifies a training run."""

    data_version: str
    git_commit: str
    dvc_stage: str = ""
    tuned: bool = False
    extra_tags: dict[str, str] = field(default_factory=dict)


def model_tags(name: str, entry: ModelEntry) -> dict[str, str]:
    """Run tags a user filters by in the MLflow UI (ablation flags)."""
    if isinstance(entry, NeuralEntry):
        net = entry.net
        return {
            "model": name,
            "family": "neural",
            "physics": net.physics or "none",
            "physics_mode": net.physics_mode if net.physics else "none",
            "residual": "yes" if net.residual is not None else "no",
            "layer": net.encoder.layer,
        }
    return {
        "model": name,
        "family": entry.kind,
        "physics": "none",
        "physics_mode": "none",
        "residual": "no",
        "uses_nee_t": str(entry.use_nee_t).lower(),
    }


def parent_group(
    name: str, entry: ModelEntry, train_cfg: TrainNeeConfig, ctx: TrainContext
) -> str:
    """Seeds of one model, configuration and data share one parent run."""
    cfg = {"entry": to_dict(entry), "data": ctx.data_version, "tuned": ctx.tuned}
    if isinstance(entry, NeuralEntry):
        cfg["train"] = to_dict(train_cfg.train_config(entry.schedule))
    return config_digest({"name": f"nee:{name}", **cfg})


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
    torch.manual_seed(seed)  # the initial weights come from the seed too
    model = build_model(entry.net, problem, physics_params)
    counts = parameter_table(model)
    log.info("%s seed %d: %d parameters %s", name, seed, counts["total"], counts)
    cfg = train_cfg.train_config(entry.schedule)
    result = fit(
        model,
        splits["train"].tensors,
        splits["val"].tensors,
        cfg,
        target_std(problem),
        seed=seed,
        output=OUTPUT,
        callbacks=callbacks,
    )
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
    final = result.history[-1] if result.history else {}
    summary: dict[str, Any] = {
        "model": name,
        "seed": seed,
        "parameters": counts,
        "phases": [vars(p) for p in result.phases],
        "samples_per_second": result.samples_per_second,
        "val": {k[4:]: v for k, v in _best_val(result).items()},
        "final_lr": final.get("lr"),
    }
    if tracker is not None and train_cfg.log_model:
        from pernn.nee.export import flat_model, input_example

        tracker.log_model(run, flat_model(model), input_example(splits["val"]))
    return summary


def _best_val(result: FitResult) -> dict[str, float]:
    """Validation metrics at the epoch the last phase restored (its best by its monitor)."""
    if not result.history or not result.phases:
        return {}
    last = result.phases[-1]
    rows = [r for r in result.history if r["phase"] == last.name]
    best = next((r for r in rows if r["epoch"] == last.best_epoch), rows[-1])
    return {k: float(v) for k, v in best.items() if k.startswith("val/")}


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


def train_one(
    name: str,
    entry: ModelEntry,
    splits: Mapping[str, NeeSplit],
    train_cfg: TrainNeeConfig,
    physics_params: Mapping[str, Mapping[str, Any]],
    seed: int,
    out_dir: Path,
    tracker: Tracker,
    ctx: TrainContext,
    params_for_log: Mapping[str, Any],
) -> dict[str, Any]:
    """Train ``name`` for ``seed`` into ``out_dir`` (written atomically as a whole)."""
    tags = {
        "case_study": "nee",
        **model_tags(name, entry),
        "tuned": str(ctx.tuned).lower(),
        "git_commit": ctx.git_commit,
        "data_version": ctx.data_version,
        **ctx.extra_tags,
    }
    group = parent_group(name, entry, train_cfg, ctx)
    parent = tracker.parent(name, group, tags)
    t0 = time.perf_counter()
    with (
        tracker.run(
            f"{name}-seed{seed}", {**tags, "seed": seed, "dvc_stage": ctx.dvc_stage}, parent
        ) as run,
        io.atomic_dir(out_dir) as tmp,
    ):
        run.log_params(params_for_log)
        if isinstance(entry, NeuralEntry):
            summary = train_neural(
                name, entry, splits, train_cfg, physics_params, seed, tmp, run, tracker
            )
        else:
            summary = train_tree(name, entry, splits, seed, tmp)
        summary["seconds"] = time.perf_counter() - t0
        summary["n_rows"] = {k: len(v) for k, v in splits.items()}
        summary["run_id"] = run.run_id
        summary["parent_run_id"] = parent.run_id
        run.log_metrics({f"val/{k}": v for k, v in summary["val"].items()})
        run.log_metrics({"parameters": float(summary["parameters"]["total"])})
        run.set_tags({"parameters": summary["parameters"]["total"]})
        run.log_artifact(tmp / "history.csv")
    return summary
