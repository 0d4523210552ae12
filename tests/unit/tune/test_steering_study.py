"""A real steering study on the TORCS fixture slices (train on dirt-1, validate on g-track-1,
2 epochs per phase), one worker in this process: the tuned file, one nested MLflow run per
trial, no test split, and the tuned widths flowing into train_steering and its metrics."""

from __future__ import annotations

import copy

import mlflow
import optuna
import pytest

from pernn import io
from pernn.config import load_params
from pernn.nn.checkpoint import load_model
from pernn.overrides import read_tuned
from pernn.steering import config as scfg
from pernn.steering import stages
from pernn.tune.casestudy import load_case_study
from pernn.tune.space import layer_widths
from pernn.tune.study import tune
from tests.unit.steering.conftest import ingest_fixtures
from tests.unit.tune.conftest import tracking_on

SPACE = {
    "lr": {"type": "float", "low": 1e-3, "high": 1e-2, "log": True, "targets": ["train.lr"]},
    "encoder": {
        "type": "layers",
        "width": [8, 32],
        "depth": [1, 3],
        "shrink": 0.5,
        "targets": ["model.net.encoder.hidden"],
    },
    "patience": {
        "type": "int",
        "low": 1,
        "high": 3,
        "targets": ["phase.fit.early_stopping.patience"],
    },
}


@pytest.fixture(scope="module")
def steering_root(tmp_path_factory):
    """split_steering's outputs for the fixtures, without test.parquet (a trial that opened
    it would fail)."""
    root = tmp_path_factory.mktemp("steering_tune")
    table, _ = ingest_fixtures()
    io.write_parquet(table, root / "ingested.parquet")
    params = small_params(root)
    stages.run_split(params, root / "ingested.parquet", root / "processed", root / "split.json")
    (root / "processed" / "test.parquet").unlink()
    return root


def small_params(root, n_trials=3):
    p = copy.deepcopy(load_params())
    p["steering_data"] = {
        "processed_dir": str(root / "processed"),
        "split_report": str(root / "split.json"),
    }
    p["split_steering"].update(
        test_categories=[],
        test_tracks=[],
        val_tracks=["g-track-1"],
        train_sets={"small": ["dirt-1"]},
    )
    p["train_steering"].update(
        models=["fcnn_small", "pernn"], seeds=[0], stride=1, max_epochs=2, threads=1
    )
    p["tune"] = {**p["tune"], "heartbeat_s": 1, "grace_s": 3, "poll_s": 0.2}
    p["tune_steering"].update(
        n_trials=n_trials,
        spaces={"fcnn": copy.deepcopy(SPACE)},
        sampler={"kind": "tpe", "n_startup_trials": 2, "multivariate": True},
        pruner={"kind": "median", "n_startup_trials": 1, "n_warmup_steps": 0},
    )
    return p


def _runs(uri, experiment):
    client = mlflow.MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name(experiment)
    return client.search_runs([exp.experiment_id]) if exp else []


def test_steering_study_tunes_on_validation_and_train_applies_the_best(
    steering_root, stores, tmp_path
):
    params = tracking_on(small_params(steering_root, n_trials=3))
    case = load_case_study("steering", params)
    out, metrics = tmp_path / "tuned" / "fcnn_small.yaml", tmp_path / "m.json"
    tuned = tune(case, "fcnn_small", out, metrics, storage=stores["optuna"])

    study = optuna.load_study(study_name=case.study_name("fcnn_small"), storage=stores["optuna"])
    assert study.study_name.startswith("steering-fcnn_small-")
    assert len(study.trials) == 3
    assert all(t.state.name in ("COMPLETE", "PRUNED") for t in study.trials)
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    best = min(complete, key=lambda t: t.value)
    assert read_tuned(out) == tuned and tuned.tuned and tuned.case_study == "steering"
    assert tuned.metric == "val/steer_mae" and tuned.best_trial == best.number
    assert tuned.best_value == pytest.approx(best.value) and 0 < tuned.best_value < 1
    # trial 0 is params.yaml's FCNN-small: [64, 32, 16, 8] is outside this small space, so
    # only lr and patience are the defaults there
    t0 = study.trials[0]
    assert t0.user_attrs["pernn.default"] and t0.params["lr"] == 0.001
    assert 1 <= t0.params["patience"] <= 3
    assert io.read_json(metrics)["new_trials"] == 3

    widths = layer_widths(best.params["encoder.width"], best.params["encoder.depth"], 0.5)
    assert tuned.overrides["model.net.encoder.hidden"] == widths
    entry, train_cfg = scfg.configured(params, "fcnn_small", tuned.overrides)
    assert entry.net.encoder.hidden == tuple(widths)
    assert train_cfg.lr == pytest.approx(best.params["lr"])
    (fit,) = train_cfg.train_config("fcnn").phases
    assert fit.early_stopping.patience == best.params["patience"]

    client = mlflow.MlflowClient(tracking_uri=stores["mlflow"])
    runs = _runs(stores["mlflow"], "steering-tune")
    parents = [r for r in runs if r.data.tags.get("pernn.role") == "parent"]
    trials = [r for r in runs if r.data.tags.get("pernn.role") == "trial"]
    assert len(parents) == 1 and len(trials) == 3
    assert parents[0].data.metrics["best/val/steer_mae"] == pytest.approx(best.value)
    for r in trials:
        tags = r.data.tags
        assert tags["mlflow.parentRunId"] == parents[0].info.run_id
        assert tags["case_study"] == "steering" and tags["model"] == "fcnn_small"
        assert tags["train_set"] == "small" and tags["train_tracks"] == "1"
        assert tags["optuna.study"] == study.study_name and r.info.status == "FINISHED"
        trial = study.trials[int(tags["optuna.trial"])]
        assert "train/loss" in r.data.metrics  # the trial's per-epoch history
        assert "trial/val/steer_mae" in r.data.metrics  # the pruner's reports
        if trial.state.name == "COMPLETE":  # the objective: the restored epoch's value
            history = client.get_metric_history(r.info.run_id, "val/steer_mae")
            assert trial.value in [pytest.approx(m.value) for m in history]
            assert r.data.metrics["objective/val/steer_mae"] == pytest.approx(trial.value)

    res = stages.run_train(
        params,
        "fcnn_small",
        None,
        steering_root / "processed",
        steering_root / "split.json",
        tmp_path / "models",
        tmp_path / "train.json",
        tuned_path=out,
    )
    assert res["config"]["tuned"] and res["config"]["best_trial"] == tuned.best_trial
    assert io.read_json(tmp_path / "train.json")["config"]["overrides"] == tuned.overrides
    _, info = load_model(tmp_path / "models" / "seed_0" / "model.pt")
    assert info["config"].encoder.hidden == tuple(widths)
    seed_runs = [r for r in _runs(stores["mlflow"], "steering") if r.data.tags.get("seed")]
    assert {r.data.tags["tuned"] for r in seed_runs} == {"true"}
    assert {r.data.tags["tune_study"] for r in seed_runs} == {tuned.study}

    params["train_steering"]["use_tuned"] = False  # keep the file, train params.yaml's
    res = stages.run_train(
        params,
        "fcnn_small",
        None,
        steering_root / "processed",
        steering_root / "split.json",
        tmp_path / "default",
        tmp_path / "default.json",
        tuned_path=out,
    )
    assert not res["config"]["tuned"] and "use_tuned" in res["config"]["reason"]
    _, info = load_model(tmp_path / "default" / "seed_0" / "model.pt")
    assert info["config"].encoder.hidden == (64, 32, 16, 8)


def test_budget_zero_writes_an_untuned_file_and_train_uses_params(steering_root, tmp_path):
    params = small_params(steering_root, n_trials=0)
    params["tune_steering"]["spaces"] = load_params()["tune_steering"]["spaces"]  # checked
    params["tracking"] = {"enabled": False, "uri": "sqlite:///ignored.db"}
    tuned = tune(load_case_study("steering", params), "pernn", tmp_path / "pernn.yaml")
    assert not tuned.tuned and "n_trials is 0" in tuned.reason
    entry, _, info = stages.tuned_configuration(params, "pernn", tmp_path / "pernn.yaml")
    assert not info["tuned"] and entry == scfg.load_models(params)["pernn"]


def test_pernn_trials_report_each_epoch_of_the_end_to_end_phase(steering_root, stores, tmp_path):
    params = small_params(steering_root, n_trials=2)
    params["tune_steering"]["spaces"] = {
        "physics_encoded": {
            "lr": SPACE["lr"],
            "residual": {
                "type": "layers",
                "width": [4, 16],
                "depth": [1, 2],
                "targets": ["model.net.residual.block.hidden"],
                "optional": True,
            },
        }
    }
    params["tune_steering"]["pruner"] = {"kind": "none"}  # every trial reports every epoch
    case = load_case_study("steering", params)
    tuned = tune(case, "pernn", tmp_path / "pernn.yaml", storage=stores["optuna"])
    study = optuna.load_study(study_name=case.study_name("pernn"), storage=stores["optuna"])
    for t in study.trials:  # step = epoch within end_to_end (after 2 perception epochs)
        assert sorted(t.intermediate_values) == [0, 1], t.number
    assert tuned.tuned and set(tuned.overrides) == {"train.lr", "model.net.residual.block.hidden"}
    entry, _ = scfg.configured(params, "pernn", tuned.overrides)
    assert entry.net.residual is not None
    assert (
        list(entry.net.residual.block.hidden) == tuned.overrides["model.net.residual.block.hidden"]
    )
