"""A real NEE study on generated data (tiny epochs), one worker in this process: the tuned
file, the MLflow layout, the default trial, validation only, resume, budget 0, and the tuned
configuration flowing into train_nee and the report."""

import math

import mlflow
import optuna
import pytest

from pernn import io
from pernn.nee import stages
from pernn.nn.checkpoint import load_model
from pernn.overrides import read_tuned
from pernn.tune.casestudy import load_case_study
from pernn.tune.study import tune
from tests.unit.tune.conftest import make_tune_params, tracking_on


def _runs(uri, experiment):
    client = mlflow.MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name(experiment)
    return client.search_runs([exp.experiment_id]) if exp else []


def test_study_writes_the_best_configuration_and_one_nested_run_per_trial(
    val_only_root, stores, tmp_path
):
    params = tracking_on(make_tune_params(val_only_root, n_trials=4))
    case = load_case_study("nee", params)
    out, metrics = tmp_path / "tuned" / "pernn.yaml", tmp_path / "m.json"
    tuned = tune(case, "pernn", out, metrics, storage=stores["optuna"])

    study = optuna.load_study(study_name=case.study_name("pernn"), storage=stores["optuna"])
    finished = [t for t in study.trials if t.state.name in ("COMPLETE", "PRUNED")]
    assert len(finished) == 4 and len(study.trials) == 4
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    best = min(complete, key=lambda t: t.value)
    assert read_tuned(out) == tuned and tuned.tuned
    assert tuned.best_trial == best.number and tuned.best_value == pytest.approx(best.value)
    assert (
        tuned.overrides["model.net.encoder.hidden"]
        == [best.params["encoder.width"]] * (best.params["encoder.depth"])
    )
    # trial 0 is the params.yaml configuration (lr 0.001, encoder [32, 32], residual [16, 8])
    t0 = study.trials[0]
    assert t0.user_attrs["pernn.default"] and t0.params["lr"] == 0.001
    assert (t0.params["encoder.width"], t0.params["encoder.depth"]) == (32, 2)
    assert tuned.default_value == pytest.approx(t0.value)
    assert tuned.best_value <= tuned.default_value
    assert io.read_json(metrics)["new_trials"] == 4

    runs = _runs(stores["mlflow"], "nee-tune")
    parents = [r for r in runs if r.data.tags.get("pernn.role") == "parent"]
    trials = [r for r in runs if r.data.tags.get("pernn.role") == "trial"]
    assert len(parents) == 1 and len(trials) == 4
    assert parents[0].data.tags["optuna.study"] == study.study_name
    assert parents[0].data.metrics["best/val/nee_next_mae"] == pytest.approx(best.value)
    assert sorted(int(r.data.tags["optuna.trial"]) for r in trials) == [0, 1, 2, 3]
    for r in trials:
        tags = r.data.tags
        assert tags["mlflow.parentRunId"] == parents[0].info.run_id
        assert tags["optuna.study"] == study.study_name and tags["case_study"] == "nee"
        assert tags["model"] == "pernn" and tags["residual"] == "yes" and tags["git_commit"]
        assert r.info.status == "FINISHED"
        trial = study.trials[int(tags["optuna.trial"])]
        assert tags["optuna.state"] == trial.state.name
        assert r.data.params["lr"] == str(trial.params["lr"])
        if trial.state.name == "COMPLETE":
            assert r.data.metrics["objective/val/nee_next_mae"] == pytest.approx(trial.value)
            assert "train/loss" in r.data.metrics  # the trial's per-epoch history


def test_rerun_resumes_without_repeating_trials_and_a_larger_budget_adds_only_the_rest(
    val_only_root, stores, tmp_path
):
    params = make_tune_params(val_only_root, n_trials=3)
    case = load_case_study("nee", params)
    out = tmp_path / "rf.yaml"
    first = tune(case, "rf", out, storage=stores["optuna"])
    again = tune(case, "rf", out, storage=stores["optuna"])
    assert again == first  # nothing ran: same study, same file
    study = optuna.load_study(study_name=case.study_name("rf"), storage=stores["optuna"])
    assert len(study.trials) == 3
    tune(case, "rf", out, storage=stores["optuna"], n_trials=5)
    study = optuna.load_study(study_name=case.study_name("rf"), storage=stores["optuna"])
    assert len(study.trials) == 5 and all(t.state.name == "COMPLETE" for t in study.trials)
    configs = [tuple(sorted(t.params.items())) for t in study.trials]
    assert len(set(configs)) == 5  # the resumed sampler drew new points, not the first ones again


def test_budget_zero_is_a_no_op_that_writes_an_untuned_file(
    val_only_root, stores, tmp_path, monkeypatch
):
    monkeypatch.setenv("PERNN_OPTUNA_STORAGE", stores["optuna"])
    params = make_tune_params(val_only_root, n_trials=0)
    tuned = tune(load_case_study("nee", params), "pernn", tmp_path / "p.yaml", tmp_path / "m.json")
    assert not tuned.tuned and "n_trials is 0" in tuned.reason
    assert read_tuned(tmp_path / "p.yaml") == tuned
    assert not (tmp_path / "optuna.db").exists() and not (tmp_path / "mlflow.db").exists()


def test_train_applies_the_tuned_configuration_and_says_so(val_only_root, stores, tmp_path):
    params = tracking_on(make_tune_params(val_only_root, n_trials=2))
    tuned_path = tmp_path / "pernn.yaml"
    tuned = tune(load_case_study("nee", params), "pernn", tuned_path, storage=stores["optuna"])
    hidden = tuple(tuned.overrides["model.net.encoder.hidden"])
    res = stages.run_train(
        params, "pernn", [0, 1], tmp_path / "m", tmp_path / "t.json", tuned_path
    )
    assert res["config"]["tuned"] and res["config"]["best_trial"] == tuned.best_trial
    _, info = load_model(tmp_path / "m" / "seed_1" / "model.pt")
    assert info["config"].encoder.hidden == hidden
    assert io.read_json(tmp_path / "t.json")["config"]["overrides"] == tuned.overrides
    seed_runs = [r for r in _runs(stores["mlflow"], "nee") if r.data.tags.get("seed")]
    assert {r.data.tags["tuned"] for r in seed_runs} == {"true"}
    assert {r.data.tags["tune_study"] for r in seed_runs} == {tuned.study}
    assert seed_runs[0].data.params["train.lr"] == str(tuned.overrides["train.lr"])

    params["train_nee"]["use_tuned"] = False  # keep the file, train the params.yaml config
    res = stages.run_train(params, "pernn", [0], tmp_path / "d", tmp_path / "d.json", tuned_path)
    assert not res["config"]["tuned"] and "use_tuned" in res["config"]["reason"]
    _, info = load_model(tmp_path / "d" / "seed_0" / "model.pt")
    assert info["config"].encoder.hidden == (32, 32)


def test_pruner_stops_bad_trials_from_per_epoch_reports(stores, tmp_path):
    params = {
        "tracking": {"enabled": True, "uri": "sqlite:///ignored.db"},
        "tune": {"heartbeat_s": 1, "grace_s": 3},
        "toy": {"epochs": 6, "epoch_s": 0.0, "model": {"x": 0.0, "y": 0.0, "kind": "good"}},
        "tune_toy": {
            "n_trials": 12,
            "metric": "val/loss",
            "sampler": {"kind": "random"},
            "pruner": {"kind": "median", "n_startup_trials": 2, "n_warmup_steps": 1},
            "spaces": {
                "toy": {
                    "x": {"type": "float", "low": -5, "high": 5, "targets": ["model.x"]},
                    "kind": {
                        "type": "categorical",
                        "choices": ["good", "bad"],
                        "targets": ["model.kind"],
                    },
                }
            },
        },
    }
    case = load_case_study("toy", params)
    tuned = tune(case, "quadratic", tmp_path / "toy.yaml", storage=stores["optuna"])
    study = optuna.load_study(study_name=case.study_name("quadratic"), storage=stores["optuna"])
    states = [t.state.name for t in study.trials]
    assert states.count("COMPLETE") + states.count("PRUNED") == 12 and "PRUNED" in states
    for t in study.trials:
        if t.state.name == "PRUNED":
            assert len(t.intermediate_values) < 6
    assert tuned.tuned and tuned.params["kind"] == "good"
    assert math.isclose(
        tuned.best_value, min(t.value for t in study.trials if t.value is not None)
    )
    pruned_runs = [
        r
        for r in _runs(stores["mlflow"], "toy-tune")
        if r.data.tags.get("optuna.state") == "PRUNED"
    ]
    assert len(pruned_runs) == states.count("PRUNED")
    assert all(r.info.status == "FINISHED" for r in pruned_runs)
