"""Tiny tuning set-ups: the real params.yaml made small (synthetic site, few epochs, small
spaces), each test with its own Optuna and MLflow sqlite stores."""

import copy
import subprocess

import mlflow
import pytest

from pernn.config import load_params
from pernn.nee import synthetic
from pernn.tracking import Tracker, TrackingConfig
from pernn.tune.runs import TrialRuns
from pernn.tune.toy import toy_params  # noqa: F401 - used by the tests that import it from here
from pernn.tune.worker import pid_alive
from tests.unit.nee.conftest import make_small_params

SMALL_SPACES = {
    "physics_encoded": {
        "lr": {"type": "float", "low": 1e-3, "high": 1e-2, "log": True, "targets": ["train.lr"]},
        "encoder": {
            "type": "layers",
            "width": [8, 32],
            "depth": [1, 2],
            "targets": ["model.net.encoder.hidden"],
        },
        "residual": {
            "type": "layers",
            "width": [4, 16],
            "depth": [1, 2],
            "shrink": 0.5,
            "targets": ["model.net.residual.block.hidden"],
            "optional": True,
        },
        "aux_weight": {
            "type": "float",
            "low": 0.01,
            "high": 1.0,
            "log": True,
            "targets": ["phase.end_to_end.losses.e0", "phase.end_to_end.losses.rb"],
        },
        "warm_start_epochs": {
            "type": "int",
            "low": 1,
            "high": 3,
            "targets": ["phase.warm_start.epochs"],
        },
    },
    "random_forest": {
        "n_estimators": {
            "type": "int",
            "low": 10,
            "high": 30,
            "step": 10,
            "targets": ["model.params.n_estimators"],
        },
        "min_samples_leaf": {
            "type": "int",
            "low": 1,
            "high": 10,
            "log": True,
            "targets": ["model.params.min_samples_leaf"],
        },
    },
}


@pytest.fixture(scope="session")
def processed_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("processed_tune")
    synthetic.write_processed(root, site="SYN", days=200, seed=3)
    return root


def make_tune_params(processed_root, n_trials=3):
    params = make_small_params(processed_root)
    real = load_params()
    params["tune"] = {**real["tune"], "heartbeat_s": 1, "grace_s": 3, "poll_s": 0.2}
    params["tune_nee"] = {
        **copy.deepcopy(real["tune_nee"]),
        "n_trials": n_trials,
        "spaces": copy.deepcopy(SMALL_SPACES),
        "sampler": {"kind": "tpe", "n_startup_trials": 2, "multivariate": True},
        "pruner": {"kind": "median", "n_startup_trials": 1, "n_warmup_steps": 0},
    }
    return params


@pytest.fixture
def stores(tmp_path, monkeypatch):
    """Per-test sqlite stores; MLflow through $MLFLOW_TRACKING_URI (workers inherit it)."""
    mlflow_uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_uri)
    monkeypatch.setenv("MLFLOW_DISABLE_TELEMETRY", "true")
    monkeypatch.delenv("PERNN_OPTUNA_STORAGE", raising=False)
    monkeypatch.chdir(tmp_path)  # MLflow artifacts land under the temporary directory
    return {"optuna": f"sqlite:///{tmp_path / 'optuna.db'}", "mlflow": mlflow_uri}


@pytest.fixture
def val_only_root(processed_root, tmp_path):
    """The synthetic site with train and val only: a trial that opened test would fail."""
    root = tmp_path / "processed_no_test"
    (root / "SYN").mkdir(parents=True)
    for split in ("train", "val"):
        (root / "SYN" / f"{split}.parquet").symlink_to(processed_root / "SYN" / f"{split}.parquet")
    return root


def tracking_on(params):
    params["tracking"] = {"uri": "sqlite:///ignored.db", "enabled": True}
    return params


def dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    assert not pid_alive(p.pid)
    return p.pid


def trial_runs(uri):
    client = mlflow.MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name("toy-tune")
    runs = client.search_runs([exp.experiment_id])
    by_trial = {}
    for r in runs:
        if r.data.tags.get("pernn.role") == "trial":
            by_trial.setdefault(int(r.data.tags["optuna.trial"]), []).append(r)
    return by_trial


def assert_consistent(study, uri):
    """Every trial is finished and has exactly one MLflow run in the matching state, nested
    under the study's parent run (TrialRuns.audit)."""
    assert all(t.state.is_finished() for t in study.trials)
    tracker = Tracker(TrackingConfig(uri=uri), f"{study.user_attrs['case_study']}-tune")
    parent = study.user_attrs["mlflow_parent_run_id"]
    assert TrialRuns(tracker, study.study_name, parent, "", "", {}).audit(study) == []
