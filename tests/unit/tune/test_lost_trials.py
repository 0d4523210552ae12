"""Lost trials (a worker killed mid-trial) become FAILED in Optuna and MLflow, their
parameters are queued again, and MLflow is reconciled with Optuna: no trial is lost, none is
recorded twice, nothing stays RUNNING. Single process, sqlite (the multi-process and
PostgreSQL versions are in tests/integration/test_tune_postgres.py)."""

import subprocess
import time

import mlflow
import optuna
import pytest

from pernn.tune.casestudy import load_case_study
from pernn.tune.config import load_execution_config
from pernn.tune.study import open_study, tune
from pernn.tune.worker import OWNER_ATTR, PID_ATTR, RETRY_ATTR, owner_key, pid_alive, sweep
from tests.unit.tune.conftest import assert_consistent, dead_pid, toy_params, trial_runs

pytestmark = pytest.mark.filterwarnings("ignore:Heartbeat of storage:UserWarning")


def test_a_dead_workers_trial_is_failed_retried_and_the_study_completes(stores, tmp_path):
    params = toy_params(n_trials=3)
    params["tune"]["grace_s"] = 2
    case = load_case_study("toy", params)
    cfg = load_execution_config(case.params)
    study, runs, lost = open_study(case, "quadratic", stores["optuna"], cfg)
    # a worker on this machine started trial 0, its MLflow run, then died
    trial = study.ask()
    trial.suggest_float("x", -5, 5)
    trial.suggest_float("y", -5, 5)
    trial.set_user_attr(OWNER_ATTR, owner_key())
    trial.set_user_attr(PID_ATTR, dead_pid())
    runs.start(trial)
    # a trial on another machine is alive (its heartbeat is fresh): it must be left alone
    other = study.ask()
    other.set_user_attr(OWNER_ATTR, "elsewhere/x/1")
    other.set_user_attr(PID_ATTR, dead_pid())
    study._storage.record_heartbeat(other._trial_id)

    assert sweep(study, lost) == 1
    t0 = study.trials[trial.number]
    assert t0.state.name == "FAIL" and "died" in t0.user_attrs["pernn.failure"]
    assert study.trials[other.number].state.name == "RUNNING"
    run = trial_runs(stores["mlflow"])[trial.number][0]
    assert run.info.status == "FAILED" and "died" in run.data.tags["pernn.failure"]
    retries = [t for t in study.trials if t.system_attrs.get(RETRY_ATTR) == trial.number]
    assert len(retries) == 1 and retries[0].state.name == "WAITING"
    assert retries[0].params == t0.params  # the configuration is not lost

    time.sleep(2.5)  # the other machine goes silent past grace_s: its heartbeat is stale
    tune(case, "quadratic", tmp_path / "t.yaml", storage=stores["optuna"])
    study = optuna.load_study(study_name=study.study_name, storage=stores["optuna"])
    states = [t.state.name for t in study.trials]
    assert states.count("COMPLETE") == 3 and states.count("FAIL") == 2
    done = {t.number: t for t in study.trials if t.state.name == "COMPLETE"}
    assert any(t.params == t0.params for t in done.values())  # the retry ran
    assert_consistent(study, stores["mlflow"])


def test_reconcile_finishes_a_run_left_running_and_removes_a_duplicate(stores, tmp_path):
    case = load_case_study("toy", toy_params(n_trials=2))
    tune(case, "quadratic", tmp_path / "t.yaml", storage=stores["optuna"])
    cfg = load_execution_config(case.params)
    study, runs, _ = open_study(case, "quadratic", stores["optuna"], cfg)
    client = mlflow.MlflowClient(tracking_uri=stores["mlflow"])
    first = trial_runs(stores["mlflow"])[0][0]
    # killed after Optuna stored COMPLETE, before the MLflow run was finished ...
    client.set_terminated(first.info.run_id, "RUNNING")
    client.set_tag(first.info.run_id, "optuna.state", "RUNNING")
    # ... and a second run for the same trial (e.g. a retried callback)
    runs._create(1, "RUNNING")
    fixed = runs.reconcile(study)
    assert fixed == {"finished": 1, "created": 0, "deleted": 1}
    assert_consistent(study, stores["mlflow"])
    assert runs.reconcile(study) == {"finished": 0, "created": 0, "deleted": 0}


@pytest.mark.parametrize("alive", [True, False])
def test_pid_alive(alive):
    if alive:
        p = subprocess.Popen(["sleep", "5"])
        try:
            assert pid_alive(p.pid)
            p.kill()
            time.sleep(0.2)
            assert not pid_alive(p.pid)  # a zombie (not reaped yet) counts as dead
        finally:
            p.wait()
    else:
        assert not pid_alive(dead_pid())


@pytest.mark.parametrize("where", ["after_ask", "before_tell"])
def test_sigterm_inside_optunas_bookkeeping_leaves_no_trial_running(stores, tmp_path, where):
    """A SIGTERM between Optuna creating a trial and the objective recording the worker's pid
    (or while Optuna records the result) is held back to where the trial can be failed or has
    been told: the run stops, and no trial is left RUNNING with nothing to mark its owner."""
    import os
    import signal

    from optuna.study import _optimize

    case = load_case_study("toy", toy_params(n_trials=3))
    if where == "after_ask":
        ask = optuna.study.Study.ask

        def patched(self, *args, **kwargs):
            trial = ask(self, *args, **kwargs)
            os.kill(os.getpid(), signal.SIGTERM)
            return trial

        target, name = optuna.study.Study, "ask"
    else:
        tell = _optimize._tell_with_warning

        def patched(*args, **kwargs):
            os.kill(os.getpid(), signal.SIGTERM)
            return tell(*args, **kwargs)

        target, name = _optimize, "_tell_with_warning"
    mp = pytest.MonkeyPatch()
    mp.setattr(target, name, patched)
    try:
        with pytest.raises(KeyboardInterrupt, match="signal 15"):
            tune(case, "quadratic", tmp_path / "t.yaml", storage=stores["optuna"], workers=1)
    finally:
        mp.undo()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is put back
    study = optuna.load_study(study_name=case.study_name("quadratic"), storage=stores["optuna"])
    states = [t.state.name for t in study.trials]
    assert states[0] == ("FAIL" if where == "after_ask" else "COMPLETE"), states
    assert "RUNNING" not in states
    assert not (tmp_path / "t.yaml").exists()
