"""The NEE stages up to evaluation as library functions (called by ``pipelines/*_nee.py`` and
``pernn nee``): gaps, training, evaluation, the reference fillers. Scoring and the report are in
:mod:`pernn.nee.scoring_stages`, so that editing them does not change what training depends
on."""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from pernn import io, schema
from pernn.config import flatten, from_dict, load_params, to_dict
from pernn.errors import ConfigError, DataError
from pernn.nee import config as nc
from pernn.nee import evaluate as ev
from pernn.nee import gaps as gapfill
from pernn.nee.data import load_splits, read_model_table, site_dir
from pernn.nee.train import group_config, model_tags, train_seed
from pernn.overrides import choice_tags, tuned_choice
from pernn.tracking import Run, Tracker, TrackingConfig, file_digest, git_commit
from pernn.train import runs

log = logging.getLogger(__name__)

EXPERIMENT = "nee"


def tracker_for(params: Mapping[str, Any]) -> Tracker:
    """The NEE experiment's MLflow tracker as params.yaml's ``tracking`` section sets it."""
    cfg = from_dict(TrackingConfig, params.get("tracking", {}), where="tracking")
    return Tracker(cfg, EXPERIMENT)


def data_version(data_cfg: nc.NeeDataConfig) -> str:
    """Digest of the data a model learns from (train and validation tables)."""
    d = site_dir(data_cfg)
    return file_digest(*(d / f"{s}.parquet" for s in ("train", "val")))


def run_context(
    data_cfg: nc.NeeDataConfig, config_info: Mapping[str, Any], stage: str
) -> runs.RunContext:
    """The provenance of a NEE training run: data version (and MLflow dataset), commit, stage
    and the tuned-configuration choice."""
    version = data_version(data_cfg)
    return runs.RunContext(
        case_study=EXPERIMENT,
        data_version=version,
        git_commit=git_commit(),
        dvc_stage=os.environ.get("PERNN_DVC_STAGE", stage),
        tuned=bool(config_info.get("tuned", False)),
        extra_tags=choice_tags(config_info),
        dataset={
            "name": f"{data_cfg.site} train+val",
            "source": site_dir(data_cfg),
            "digest": version,
        },
    )


def _entry(params: Mapping[str, Any], model: str) -> nc.ModelEntry:
    entries = nc.load_models(params)
    if model not in entries:
        raise ConfigError(f"params.yaml: nee_models has no {model!r}; have {sorted(entries)}")
    return entries[model]


def run_gaps(params: Mapping[str, Any] | None, out: Path) -> pd.DataFrame:
    """Place the artificial gaps in the validation and test periods (stage ``gaps_nee``)."""
    params = params or load_params()
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    cfg: nc.GapsConfig = nc.load("nee_gaps", nc.GapsConfig, params)
    gaps = gapfill.place_all(read_model_table(data_cfg), cfg)
    io.write_parquet(gaps, out)
    counts = gaps.groupby(["split", "label"]).size().to_dict()
    log.info("placed %d gaps in %d placements: %s", len(gaps), cfg.replicates, counts)
    return gaps


def tuned_configuration(
    params: Mapping[str, Any], model: str, tuned_path: Path | None
) -> tuple[nc.ModelEntry, nc.TrainNeeConfig, dict[str, Any]]:
    """The entry and training configuration ``train_nee@<model>`` uses: params.yaml, with the
    tune stage's best configuration applied when ``train_nee.use_tuned`` is true and the
    tuned file says a study found one. The third value describes the choice (for the metrics,
    the report and the MLflow tags)."""
    train_cfg: nc.TrainNeeConfig = nc.load("train_nee", nc.TrainNeeConfig, params)
    entry = _entry(params, model)
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    tuned, info = tuned_choice(
        tuned_path, "nee", model, train_cfg.use_tuned, data_cfg.site, data_version(data_cfg)
    )
    if tuned is not None:
        entry, train_cfg = nc.configured(params, model, tuned.overrides)
        log.info("%s: tuned configuration of %s (trial %s)", model, tuned.study, tuned.best_trial)
    return entry, train_cfg, info


def seed_params(
    entry: nc.ModelEntry,
    data_cfg: nc.NeeDataConfig,
    features: Sequence[str],
    train_cfg: Any,
    physics: Mapping[str, Any],
    **extra: Any,
) -> Callable[[int], dict[str, Any]]:
    """The flat MLflow params of one seed's run: the model entry, data, training settings,
    the model's phase schedule, physics and the seed (``extra``: e.g. a whole-record fold)."""
    base = {
        "model": to_dict(entry),
        "nee_data": {**to_dict(data_cfg), "features": list(features)},
        "train": train_cfg.loggable(),
        "schedule": to_dict(train_cfg.schedules.get(getattr(entry, "schedule", ""), ())),
        "physics": physics,
        **extra,
    }
    return lambda seed: flatten({**base, "seed": seed})


def seed_workers(entry: nc.ModelEntry, train_cfg: nc.TrainNeeConfig) -> int:
    """Processes a model's seeds train in: ``train_nee.workers`` for a network; a tree trains
    in seconds on its own threads."""
    return train_cfg.workers if isinstance(entry, nc.NeuralEntry) else 1


def run_train(
    params: Mapping[str, Any] | None,
    model: str,
    seeds: Sequence[int] | None,
    out_dir: Path,
    metrics_path: Path,
    tuned_path: Path | None = None,
    resolved_path: Path | None = None,
) -> dict[str, Any]:
    """Train one model for each seed (stage ``train_nee@<model>``) into
    ``out_dir/seed_<k>/``; the per-seed summaries go to ``metrics_path``. With ``tuned_path``
    (the tune stage's output) the tuned configuration may apply (see
    :func:`tuned_configuration`). ``resolved_path`` (the stage's DVC dependency, written by
    ``configure_nee``) must agree with params.yaml."""
    params = params or load_params()
    if resolved_path is not None:
        runs.check_resolved(resolved_path, nc.resolved(params, model))
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    entry, train_cfg, config_info = tuned_configuration(params, model, tuned_path)
    seeds = list(train_cfg.seeds if seeds is None else seeds)
    features = data_cfg.resolve(entry.features)
    splits = load_splits(data_cfg, ("train", "val"), features)
    physics = nc.model_physics(params, entry)
    ctx = run_context(data_cfg, config_info, f"train_nee@{model}")
    tracker = tracker_for(params)

    params_for_seed = seed_params(entry, data_cfg, features, train_cfg, physics)

    # a partial of a module-level function: it pickles into worker processes
    train = functools.partial(
        train_seed, model, entry, splits, train_cfg, physics, tracker=tracker
    )
    summaries = runs.train_seeds(
        model,
        seeds,
        out_dir,
        train,
        tracker,
        ctx,
        model_tags(model, entry),
        group_config(entry, train_cfg),
        params_for_seed,
        {k: len(v) for k, v in splits.items()},
        seed_workers(entry, train_cfg),
    )
    result = {
        "model": model,
        "config": config_info,
        "features": entry.features or "paper",
        "seeds": summaries,
    }
    io.write_json(result, metrics_path)
    return result


def run_evaluate(
    params: Mapping[str, Any] | None,
    model: str,
    model_dir: Path,
    train_metrics: Path,
    gaps_path: Path,
    out_dir: Path,
    metrics_path: Path,
) -> dict[str, Any]:
    """One-step and gap-filling evaluation of every seed of ``model`` (stage ``evaluate_nee``)."""
    params = params or load_params()
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    train_cfg: nc.TrainNeeConfig = nc.load("train_nee", nc.TrainNeeConfig, params)
    cfg: nc.EvaluateNeeConfig = nc.load("evaluate_nee", nc.EvaluateNeeConfig, params)
    entry = _entry(params, model)
    features = data_cfg.resolve(entry.features)
    splits = load_splits(data_cfg, features=features)
    table = read_model_table(data_cfg)
    gaps = gapfill.index_gaps(table, io.read_parquet(gaps_path))
    nee_mean = float(splits["train"].tensors["nee_next"].mean())
    tracker = tracker_for(params)
    per_seed: dict[int, dict[str, float]] = {}
    run_ids: dict[int, str | None] = {}
    train_summary = io.read_json(train_metrics)
    trained = train_summary["seeds"]
    tuned = bool(train_summary.get("config", {}).get("tuned", False))
    seeds, missing = trained_seeds(train_cfg.seeds, trained, model_dir)
    if missing:
        log.warning(
            "%s: seeds %s are configured (train_nee.seeds) but not trained in %s: evaluating "
            "seeds %s only (rerun train_nee@%s for the rest)",
            model,
            missing,
            model_dir,
            seeds,
            model,
        )
    with io.atomic_dir(out_dir) as tmp:
        for seed in seeds:
            seed_dir = model_dir / f"seed_{seed}"
            predictor = ev.load_predictor(model, entry, seed_dir)
            one, preds = ev.one_step(predictor, splits["test"], cfg)
            fills = ev.gap_fill(predictor, table, gaps, features, nee_mean, cfg)
            per_seed[seed] = one
            io.write_parquet(preds, tmp / f"test_predictions_seed_{seed}.parquet")
            for mode, frame in fills.items():
                io.write_parquet(frame, tmp / f"gapfill_{mode}_seed_{seed}.parquet")
                own = float(frame["predicted"].notna().mean()) if len(frame) else float("nan")
                per_seed[seed][f"gap_{mode}/coverage"] = own
            run_ids[seed] = trained.get(str(seed), {}).get("run_id")
            log.info(
                "%s seed %d: test MAE %.3f R2 %.3f", model, seed, one["test/mae"], one["test/r2"]
            )
    agg = ev.aggregate_seeds(per_seed)
    result = {
        "model": model,
        "seeds": {str(k): v for k, v in per_seed.items()},
        "missing_seeds": missing,
        "features": entry.features or "paper",
        "summary": agg,
    }
    io.write_json(result, metrics_path)
    if tracker.enabled:
        for seed, run_id in run_ids.items():
            if run_id:
                run = Run(run_id)
                run.log_metrics(per_seed[seed])
                for f in sorted(out_dir.glob(f"*_seed_{seed}.parquet")):
                    run.log_artifact(f, "evaluation")  # test predictions and gap fills
        parent_ids = {s.get("parent_run_id") for s in trained.values()} - {None}
        if len(parent_ids) == 1:  # the training stage's parent run (tuned or not)
            parent = Run(parent_ids.pop())
        else:
            ctx = run_context(data_cfg, {"tuned": tuned}, "")
            tags = {**ctx.tags(), **model_tags(model, entry)}
            parent = tracker.parent(model, ctx.group(model, group_config(entry, train_cfg)), tags)
        parent.log_metrics({k: v["mean"] for k, v in agg.items()})
        parent.log_metrics({f"{k}_sd": v["sd"] for k, v in agg.items()})
        parent.set_tags({"n_seeds": len(per_seed)})
    return result


def trained_seeds(
    configured: Sequence[int], trained: Mapping[str, Any], model_dir: Path
) -> tuple[list[int], list[int]]:
    """The configured seeds that were trained (in the training metrics and on disk), and the
    ones that were not. No trained seed at all is an error naming what is missing."""
    have = [s for s in configured if str(s) in trained and (model_dir / f"seed_{s}").is_dir()]
    missing = [s for s in configured if s not in have]
    if not have:
        raise DataError(
            str(model_dir),
            f"none of the configured seeds {list(configured)} was trained "
            f"(training metrics list seeds {sorted(trained)})",
            expected="the output of train_nee for the same train_nee.seeds",
        )
    return have, missing


def run_reference(
    params: Mapping[str, Any] | None, gaps_path: Path, out_dir: Path, metrics_path: Path
) -> dict[str, Any]:
    """Persistence, MDS, the physics alone (Lloyd-Taylor, with and without the calibration
    step) and the partitioning's Reco on the same gaps (stage ``evaluate_nee_reference``)."""
    params = params or load_params()
    data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
    cfg: nc.EvaluateNeeConfig = nc.load("evaluate_nee", nc.EvaluateNeeConfig, params)
    splits = load_splits(data_cfg)
    table = read_model_table(data_cfg)
    gaps = gapfill.index_gaps(table, io.read_parquet(gaps_path))
    rb_base = float(splits["train"].frame[schema.RB].mean())  # the training split's mean rb
    results: dict[str, Any] = {}
    with io.atomic_dir(out_dir) as tmp:
        for name in cfg.reference_models:
            filled = ev.reference_fill(name, table, gaps, cfg, rb_base)
            io.write_parquet(filled, tmp / f"gapfill_{name}.parquet")
            flat = ev.reference_one_step(name, splits["test"], cfg)
            flat["gap/coverage"] = float(filled["predicted"].notna().mean())
            results[name] = flat
            log.info("%s: filled %.1f %% of the gap points", name, 100 * flat["gap/coverage"])
    io.write_json(results, metrics_path)
    return results
