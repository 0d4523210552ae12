"""The steering stages as library functions (called by ``pipelines/*torcs_config.py``,
``pipelines/*_steering.py`` and ``pernn steering ...``)."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from pernn import io
from pernn.checks import write_outcome
from pernn.config import flatten, from_dict, load_params, to_dict
from pernn.errors import ConfigError
from pernn.overrides import choice_tags, tuned_choice
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering.car import car_geometry
from pernn.torcs.config import TorcsConfig
from pernn.tracking import Run, Tracker, TrackingConfig, file_digest, git_commit
from pernn.train import runs

if TYPE_CHECKING:
    from pernn.steering.data import SteeringSplit

log = logging.getLogger(__name__)

EXPERIMENT = "steering"
CURVE_COLUMNS = ("phase", "epoch", "global_epoch", "train/loss", "val/loss", "val/steer_mae", "lr")
EXPERT = "expert"


def params_or_load(params: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return params if params is not None else load_params()


def torcs_config(params: Mapping[str, Any]) -> TorcsConfig:
    from pernn.config import params_path

    cfg = from_dict(TorcsConfig, params.get("torcs", {}), where="torcs")
    return cfg.resolve(params_path().resolve().parent)


def tracker_for(params: Mapping[str, Any]) -> Tracker:
    cfg = from_dict(TrackingConfig, params.get("tracking", {}), where="tracking")
    return Tracker(cfg, EXPERIMENT)


def resolve_physics(
    params: Mapping[str, Any],
) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """``steering_physics`` with ``auto`` constants read from the car definition of
    ``torcs.car``; returns (physics params for the models, where the numbers came from)."""
    tcfg = torcs_config(params)
    section = scfg.physics_section(params)
    geo = car_geometry(tcfg.car, tcfg.system.data_dir)
    out: dict[str, dict[str, Any]] = {}
    info: dict[str, Any] = {**geo.as_dict(), "wheelbase_from": "car definition"}
    for name, pp in section.items():
        entry = to_dict(pp)
        if pp.wheelbase_m == "auto":
            entry["wheelbase_m"] = round(geo.wheelbase_m, 9)
        else:
            info["wheelbase_from"] = "params"
            info["wheelbase_m"] = pp.wheelbase_m
        if pp.steer_lock_rad == "auto":
            entry["steer_lock_rad"] = geo.steer_lock_rad
        else:
            info["steer_lock_rad"] = pp.steer_lock_rad
        out[name] = entry
    return out, info


# --- data stages -----------------------------------------------------------------------------
def run_ingest(params: Mapping[str, Any] | None, out: Path, report: Path) -> dict[str, Any]:
    from pernn.steering import ingest

    params = params_or_load(params)
    cfg: scfg.IngestConfig = scfg.load("ingest_torcs", scfg.IngestConfig, params)
    tcfg = torcs_config(params)
    t0 = time.perf_counter()
    result = ingest.run(cfg, out, tcfg.system.data_dir)
    result["seconds"] = round(time.perf_counter() - t0, 2)
    io.write_json(result, report)
    return result


def run_validate(
    params: Mapping[str, Any] | None, inp: Path, report_json: Path, report_md: Path
) -> dict[str, Any]:
    from pernn.steering import validate

    params = params_or_load(params)
    cfg: scfg.ValidateConfig = scfg.load("validate_torcs", scfg.ValidateConfig, params)
    df = io.read_parquet(inp)
    rep = validate.validate_table(df, cfg, source=str(inp))
    return write_outcome(rep, validate.report_markdown(rep), report_json, report_md)


def run_clean(
    params: Mapping[str, Any] | None, inp: Path, out: Path, report: Path
) -> dict[str, Any]:
    from pernn.steering import clean

    params = params_or_load(params)
    cfg: scfg.CleanConfig = scfg.load("clean_torcs", scfg.CleanConfig, params)
    kept, rep = clean.clean(io.read_parquet(inp), cfg)
    io.write_parquet(kept, out)
    io.write_json(rep, report)
    return rep


def run_split(
    params: Mapping[str, Any] | None, inp: Path, out_dir: Path, report: Path
) -> dict[str, Any]:
    """Split tables, labels and masks; the report also holds the entropy constant alpha (from
    the expert's clean demonstrations on the training tracks)."""
    from pernn.steering import features
    from pernn.steering import metrics as dm

    params = params_or_load(params)
    cfg: scfg.SplitConfig = scfg.load("split_steering", scfg.SplitConfig, params)
    mcfg: scfg.MetricsConfig = scfg.load("steering_metrics", scfg.MetricsConfig, params)
    angles = torcs_config(params).sensors.track_angles_deg
    tables, rep = features.split_tables(io.read_parquet(inp), cfg, angles)
    train = tables["train"]
    clean_expert = train[(train[sc.SCENARIO] == "D1") & (train[sc.NOISE] == 0.0)]
    episodes = [
        g[sc.STEER].to_numpy(np.float64)
        for _, g in clean_expert.groupby(sc.EPISODE_ID, observed=True)
    ]
    rep["entropy_alpha_cmd"] = dm.entropy_alpha(
        episodes, mcfg.entropy_step_ticks, mcfg.entropy_alpha_quantile
    )
    rep["entropy_alpha_episodes"] = len(episodes)
    rep["train_mean_speed_kmh"] = float(train[sc.SPEED_X].mean()) if len(train) else None
    for name, table in tables.items():  # each file atomically (each is its own DVC output)
        io.write_parquet(table, Path(out_dir) / f"{name}.parquet")
    io.write_json(rep, report)
    log.info("split: %s rows; alpha %.4g", rep["rows"], rep["entropy_alpha_cmd"])
    return rep


# --- training --------------------------------------------------------------------------------
def _entry(params: Mapping[str, Any], model: str) -> scfg.SteeringEntry:
    entries = scfg.load_models(params)
    if model not in entries:
        raise ConfigError(f"params.yaml: steering_models has no {model!r}; have {sorted(entries)}")
    return entries[model]


def data_version(processed_dir: Path) -> str:
    return file_digest(*(Path(processed_dir) / f"{s}.parquet" for s in ("train", "val")))


def tuned_configuration(
    params: Mapping[str, Any], model: str, tuned_path: Path | None
) -> tuple[scfg.SteeringEntry, scfg.TrainSteeringConfig, dict[str, Any]]:
    """The entry and training configuration ``train_steering@<model>`` uses: params.yaml, with
    the tune stage's best configuration applied when ``train_steering.use_tuned`` is true and
    the tuned file says a study found one. The third value describes the choice (for the
    metrics, the report and the MLflow tags)."""
    train_cfg: scfg.TrainSteeringConfig = scfg.load(
        "train_steering", scfg.TrainSteeringConfig, params
    )
    entry = _entry(params, model)
    tuned, info = tuned_choice(tuned_path, "steering", model, train_cfg.use_tuned)
    if tuned is not None:
        entry, train_cfg = scfg.configured(params, model, tuned.overrides)
        log.info("%s: tuned configuration of %s (trial %s)", model, tuned.study, tuned.best_trial)
    return entry, train_cfg, info


@dataclass
class TrainingData:
    """What one model trains on: its training set's tracks and the validation tracks, every
    ``train_steering.stride``-th tick, as tensors (the test split is never read here)."""

    train: SteeringSplit
    val: SteeringSplit
    tracks: list[str]
    features: list[str]
    physics: dict[str, dict[str, Any]]
    car: dict[str, Any]


def training_data(
    params: Mapping[str, Any],
    model: str,
    entry: scfg.SteeringEntry,
    train_cfg: scfg.TrainSteeringConfig,
    processed_dir: Path,
    split_report: Path,
) -> TrainingData:
    """The train and validation splits of ``model`` (used by the train stage and the tune
    stage's trials alike)."""
    from pernn.steering.data import read_split, stride_rows, to_split

    split_cfg: scfg.SplitConfig = scfg.load("split_steering", scfg.SplitConfig, params)
    features = sc.expand_features(split_cfg.features)
    sets = io.read_json(split_report)["train_sets"]
    if entry.train_set not in sets:
        raise ConfigError(
            f"params.yaml: steering_models.{model}.train_set {entry.train_set!r} is not in "
            f"split_steering.train_sets ({sorted(sets)})"
        )
    tracks = list(sets[entry.train_set]["tracks"])
    physics, car = resolve_physics(params)
    stride = train_cfg.stride
    train_df = stride_rows(read_split(processed_dir, "train", features, tracks), stride)
    val_df = stride_rows(read_split(processed_dir, "val", features), stride)
    train = to_split(train_df, features, physics, train_cfg.phase2_data)
    val = to_split(val_df, features, physics, train_cfg.phase2_data)
    log.info(
        "%s: %d training rows on %d tracks (%s), %d validation rows, stride %d",
        model,
        len(train),
        len(tracks),
        entry.train_set,
        len(val),
        stride,
    )
    return TrainingData(train, val, tracks, list(features), physics, car)


def run_train(
    params: Mapping[str, Any] | None,
    model: str,
    seeds: Sequence[int] | None,
    processed_dir: Path,
    split_report: Path,
    out_dir: Path,
    metrics_path: Path,
    curves: Path | None = None,
    tuned_path: Path | None = None,
    resolved_path: Path | None = None,
) -> dict[str, Any]:
    """Train one model for each seed (stage ``train_steering@<model>``) into
    ``out_dir/seed_<k>/``; the per-seed summaries go to ``metrics_path`` and, with
    ``curves``, each seed's learning curve to ``curves/seed_<k>.csv`` (``dvc plots``). With
    ``tuned_path`` (the tune stage's output) the tuned configuration may apply (see
    :func:`tuned_configuration`). ``resolved_path`` (the stage's DVC dependency, written by
    ``configure_steering``) must agree with params.yaml."""
    from pernn.steering.train import group_config, model_tags, train_seed

    params = params_or_load(params)
    if resolved_path is not None:
        runs.check_resolved(resolved_path, scfg.resolved(params, model))
    split_cfg: scfg.SplitConfig = scfg.load("split_steering", scfg.SplitConfig, params)
    entry, train_cfg, config_info = tuned_configuration(params, model, tuned_path)
    seeds = list(train_cfg.seeds if seeds is None else seeds)
    data = training_data(params, model, entry, train_cfg, processed_dir, split_report)
    train, val, tracks, features = data.train, data.val, data.tracks, data.features
    physics, car = data.physics, data.car
    import torch

    torch.set_num_threads(train_cfg.threads)
    version = data_version(processed_dir)
    ctx = runs.RunContext(
        case_study=EXPERIMENT,
        data_version=version,
        git_commit=git_commit(),
        dvc_stage=os.environ.get("PERNN_DVC_STAGE", f"train_steering@{model}"),
        tuned=bool(config_info["tuned"]),
        extra_tags={
            **choice_tags(config_info),
            "training": "bc",
            "car": car.get("car", ""),
            "wheelbase_m": str(car.get("wheelbase_m", "")),
        },
        dataset={"name": "steering train+val", "source": processed_dir, "digest": version},
    )
    tracker = tracker_for(params)

    def params_for_seed(seed: int) -> dict[str, Any]:
        return flatten(
            {
                "model": to_dict(entry),
                "train": train_cfg.loggable(),
                "schedule": to_dict(train_cfg.schedules.get(entry.schedule, ())),
                "physics": physics,
                "features": {"n": len(features), "set": list(split_cfg.features)},
                "train_tracks": tracks,
                "seed": seed,
            }
        )

    def train_one(seed: int, out: Path, run: Run) -> dict[str, Any]:
        return train_seed(model, entry, train, val, train_cfg, physics, seed, out, run)

    summaries = runs.train_seeds(
        model,
        seeds,
        out_dir,
        train_one,
        tracker,
        ctx,
        model_tags(model, entry, len(tracks)),
        group_config(entry, train_cfg),
        params_for_seed,
        {"train": len(train), "val": len(val)},
    )
    if curves is not None:
        with io.atomic_dir(curves) as tmp:
            for seed in seeds:
                hist = pd.read_csv(out_dir / f"seed_{seed}" / "history.csv")
                keep = [c for c in hist.columns if c in CURVE_COLUMNS]
                io.write_csv(hist[keep], tmp / f"seed_{seed}.csv", index=False)
    result = {
        "model": model,
        "train_set": entry.train_set,
        "n_tracks": len(tracks),
        "tracks": tracks,
        "car": car,
        "physics": physics,
        "config": config_info,
        "seeds": summaries,
    }
    io.write_json(result, metrics_path)
    return result


# --- evaluation ------------------------------------------------------------------------------
def eval_context(
    params: Mapping[str, Any], split_report: Path
) -> tuple[scfg.EvaluateConfig, scfg.MetricsConfig, dict[str, Any], float, list[str]]:
    cfg: scfg.EvaluateConfig = scfg.load("evaluate_steering", scfg.EvaluateConfig, params)
    mcfg: scfg.MetricsConfig = scfg.load("steering_metrics", scfg.MetricsConfig, params)
    split = io.read_json(split_report)
    physics, _car = resolve_physics(params)
    (pp,) = physics.values()
    return cfg, mcfg, split, float(pp["steer_lock_rad"]), list(split["tracks"]["test"])


def harness(
    params: Mapping[str, Any],
    cfg: scfg.EvaluateConfig,
    mcfg: scfg.MetricsConfig,
    split: Mapping[str, Any],
    steer_lock: float,
    protocol: str = "binary",
) -> Any:
    from pernn.steering.live import Harness

    tcfg = torcs_config(params)
    alpha = float(split["entropy_alpha_cmd"])
    angles = tcfg.sensors.track_angles_deg
    return Harness(cfg, tcfg, mcfg, alpha, steer_lock, angles, protocol)


def live_jobs(
    driver: str, seeds: Sequence[int], tracks: Sequence[str], scenarios: Sequence[str]
) -> list[Any]:
    from pernn.steering.live import LiveJob

    # longest first would need lengths; interleave seeds so both workers stay busy
    return [LiveJob(driver, s, t, sc_) for t in tracks for sc_ in scenarios for s in seeds]


def run_evaluate(
    params: Mapping[str, Any] | None,
    model: str,
    model_dir: Path,
    processed_dir: Path,
    split_report: Path,
    train_metrics: Path,
    out_dir: Path,
    metrics_path: Path,
    progress: bool = True,
) -> dict[str, Any]:
    """Test MAE on held-out rows and live driving of every seed on every test track, empty
    road and traffic (stage ``evaluate_steering@<model>``)."""
    from pernn.steering import evaluate as ev
    from pernn.steering.data import read_split, stride_rows
    from pernn.steering.live import LiveJob, run_jobs
    from pernn.steering.policy import NetSteer, NumpyNet, TorchSteer

    params = params_or_load(params)
    cfg, mcfg, split, steer_lock, tracks = eval_context(params, split_report)
    features = list(split["features"])
    trained = io.read_json(train_metrics)["seeds"]
    seeds = sorted(int(s) for s in trained)
    nets = {s: NumpyNet.load(model_dir / f"seed_{s}" / "policy.npz") for s in seeds}
    test = stride_rows(read_split(processed_dir, "test", features), cfg.test_stride)
    per_seed: dict[int, dict[str, float]] = {}
    per_track_mae: dict[str, dict[str, float]] = {}
    preds = []
    for s, net in nets.items():
        pred = ev.predict_rows(net, test, features)
        per_seed[s], per_track_mae[str(s)] = ev.test_metrics(pred)
        if "theta_pred" in pred:
            preds.append(pred.assign(seed=s))
    torch_models: dict[int, Any] = {}
    if cfg.backend == "torch":
        from pernn.nn.checkpoint import load_model

        torch_models = {s: load_model(model_dir / f"seed_{s}" / "model.pt")[0] for s in seeds}

    def make_steer(job: LiveJob) -> Any:
        if cfg.backend == "torch":
            return TorchSteer(torch_models[job.seed], features)
        return NetSteer(nets[job.seed], features)

    jobs = live_jobs(model, seeds, tracks, list(cfg.scenarios))
    episodes, traces, speed = run_jobs(
        jobs, make_steer, harness(params, cfg, mcfg, split, steer_lock), progress
    )
    for s in seeds:
        per_seed[s].update(ev.seed_live_summary(episodes[episodes["seed"] == s]))
    summary = ev.aggregate(per_seed)
    per_track = ev.per_track_table(episodes)
    with io.atomic_dir(out_dir) as tmp:
        io.write_csv(episodes, tmp / "episodes.csv", index=False)
        io.write_csv(per_track, tmp / "per_track.csv", index=False)
        if cfg.keep_traces:
            io.write_parquet(traces, tmp / "traces.parquet")
        if preds:
            io.write_parquet(pd.concat(preds, ignore_index=True), tmp / "intermediates.parquet")
    result = {
        "model": model,
        "backend": cfg.backend,
        "seeds": {str(k): v for k, v in per_seed.items()},
        "summary": summary,
        "test_mae_per_track": per_track_mae,
        "live_speed": speed,
    }
    io.write_json(result, metrics_path)
    _log_evaluation(params, model, trained, per_seed, summary, out_dir)
    return result


def _log_evaluation(
    params: Mapping[str, Any],
    model: str,
    trained: Mapping[str, Any],
    per_seed: Mapping[int, Mapping[str, float]],
    summary: Mapping[str, Mapping[str, float]],
    out_dir: Path,
) -> None:
    """Live and test metrics into the seed runs; mean/sd and the per-track table into the
    model's parent run."""
    tracker = tracker_for(params)
    if not tracker.enabled:
        return
    parent_id = None
    for seed, metrics in per_seed.items():
        info = trained.get(str(seed), {})
        if info.get("run_id"):
            Run(info["run_id"]).log_metrics(metrics)
        parent_id = parent_id or info.get("parent_run_id")
    if parent_id:
        parent = Run(parent_id)
        parent.log_metrics({k: v["mean"] for k, v in summary.items()})
        parent.log_metrics({f"{k}_sd": v["sd"] for k, v in summary.items()})
        parent.set_tags({"n_seeds": len(per_seed)})
        parent.log_artifact(out_dir / "per_track.csv", artifact_path="live")
        parent.log_artifact(out_dir / "episodes.csv", artifact_path="live")


def run_evaluate_expert(
    params: Mapping[str, Any] | None,
    split_report: Path,
    out_dir: Path,
    metrics_path: Path,
    progress: bool = True,
) -> dict[str, Any]:
    """The expert's steering through the same harness (stage ``evaluate_steering_expert``)."""
    from pernn.steering import evaluate as ev
    from pernn.steering.control import expert_steer
    from pernn.steering.live import run_jobs

    params = params_or_load(params)
    cfg, mcfg, split, steer_lock, tracks = eval_context(params, split_report)
    tcfg = torcs_config(params)
    jobs = live_jobs(EXPERT, [-1], tracks, list(cfg.scenarios))
    episodes, traces, speed = run_jobs(
        jobs, lambda _job: expert_steer, harness(params, cfg, mcfg, split, steer_lock), progress
    )
    per_seed = {-1: ev.seed_live_summary(episodes)}
    summary = ev.aggregate(per_seed)
    per_track = ev.per_track_table(episodes)
    with io.atomic_dir(out_dir) as tmp:
        io.write_csv(episodes, tmp / "episodes.csv", index=False)
        io.write_csv(per_track, tmp / "per_track.csv", index=False)
        if cfg.keep_traces:
            io.write_parquet(traces, tmp / "traces.parquet")
    result = {
        "model": EXPERT,
        "expert": f"{tcfg.expert.module} {tcfg.expert.index}",
        "seeds": {"-1": per_seed[-1]},
        "summary": summary,
        "live_speed": speed,
    }
    io.write_json(result, metrics_path)
    tracker = tracker_for(params)
    if tracker.enabled:
        tags = {
            "case_study": EXPERIMENT,
            "model": EXPERT,
            "family": "reference",
            "git_commit": git_commit(),
            "expert": result["expert"],
        }
        with tracker.run(EXPERT, tags) as run:
            run.log_metrics(per_seed[-1])
            run.log_artifact(out_dir / "per_track.csv", artifact_path="live")
    return result


# --- report ----------------------------------------------------------------------------------
def run_report(
    params: Mapping[str, Any] | None,
    metrics_root: Path,
    results_root: Path,
    models_root: Path,
    split_report: Path,
    out_md: Path,
    out_dir: Path,
    summary_path: Path,
) -> str:
    from pernn.steering import report

    params = params_or_load(params)
    train_cfg: scfg.TrainSteeringConfig = scfg.load(
        "train_steering", scfg.TrainSteeringConfig, params
    )
    cfg: scfg.ReportSteeringConfig = scfg.load(
        "report_steering", scfg.ReportSteeringConfig, params
    )
    ev_cfg: scfg.EvaluateConfig = scfg.load("evaluate_steering", scfg.EvaluateConfig, params)
    inp = report.load_inputs(train_cfg.models, metrics_root, results_root, split_report)
    context: dict[str, Any] = {
        "git_commit": git_commit(),
        "max_distance_m": ev_cfg.max_distance_m,
        "max_time_s": ev_cfg.max_time_s,
        "stride": train_cfg.stride,
        "phase2_data": train_cfg.phase2_data,
        "controller": to_dict(ev_cfg.controller),
        "entries": {m: to_dict(e) for m, e in scfg.load_models(params).items()},
        "offtrack_trackpos": scfg.load(
            "steering_metrics", scfg.MetricsConfig, params
        ).offtrack_trackpos,
    }
    dagger_in = None
    dagger_section = params.get("dagger_steering") or {}
    if dagger_section.get("models"):  # the DAgger policies (stages dagger_steering, ...)
        dmodels = list(dagger_section["models"])
        dg_results = results_root.parent / f"{results_root.name}_dagger"
        dg = report.load_inputs(
            dmodels, metrics_root, results_root, split_report, "dagger", "eval_dagger", dg_results
        )
        rounds = {m: io.read_json(metrics_root / "dagger" / f"{m}.json") for m in dmodels}
        dagger_in = (dg, rounds, report.load_traces(dg_results, dmodels))
        context["dagger"] = dagger_section
    figs = report.figures(inp, cfg, results_root, models_root, out_dir)
    traces = report.load_traces(results_root, [*train_cfg.models, report.EXPERT])
    text = report.write_report(inp, cfg, figs, out_md, out_dir, context, traces, dagger_in)
    io.write_json(report.summary_metrics(inp), summary_path)
    return text


def drive_one(
    params: Mapping[str, Any] | None,
    model: str,
    seed: int,
    track: str,
    scenario: str,
    models_root: Path = Path("models/steering"),
    split_report: Path = Path("metrics/steering/data/split.json"),
    protocol: str = "binary",
) -> dict[str, Any]:
    """One live episode of a trained model (or the expert) with the shared controller, through
    the binary bridge or as an SCR client (``protocol="scr"``: the same episode)."""
    from pernn.steering.control import expert_steer
    from pernn.steering.live import LiveJob, run_jobs
    from pernn.steering.policy import NetSteer, NumpyNet

    params = params_or_load(params)
    cfg, mcfg, split, steer_lock, _tracks = eval_context(params, split_report)
    if scenario not in cfg.scenarios:
        raise ConfigError(f"unknown scenario {scenario!r}; have {sorted(cfg.scenarios)}")
    if model == EXPERT:
        steer: Any = expert_steer
    else:
        net = NumpyNet.load(models_root / model / f"seed_{seed}" / "policy.npz")
        steer = NetSteer(net, split["features"])
    job = LiveJob(model, seed, track, scenario)
    episodes, _traces, _speed = run_jobs(
        [job], lambda _job: steer, harness(params, cfg, mcfg, split, steer_lock, protocol), False
    )
    return dict(episodes.iloc[0])


# --- DAgger ----------------------------------------------------------------------------------
