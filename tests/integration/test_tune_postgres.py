"""Several worker processes on one study, through the real `pernn tune` command, on a real
PostgreSQL 15 server on 127.0.0.1 (and on sqlite): one worker is killed (SIGKILL) in the middle
of a trial, and still every finished trial is recorded exactly once in Optuna and in MLflow,
the killed trial is FAILED (in both), its parameters ran again, and a rerun resumes without
repeating recorded trials. The server and every worker are stopped, also on failure.
"""

from __future__ import annotations

import copy
import functools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import mlflow
import optuna
import pytest
import yaml

from pernn.config import load_params
from pernn.nee import synthetic
from pernn.tracking import Tracker, TrackingConfig
from pernn.tune.casestudy import load_case_study
from pernn.tune.claim import TrialClaim
from pernn.tune.postgres import TempPostgres, find_bin_dir
from pernn.tune.runs import TrialRuns
from pernn.tune.study import tune
from pernn.tune.toy import toy_params
from pernn.tune.worker import PID_ATTR, RETRY_ATTR

PERNN = [sys.executable, "-m", "pernn.cli"]


@functools.cache
def _storage(url: str) -> optuna.storages.RDBStorage:
    """One storage (one connection pool) per URL for the whole test process. A fresh
    ``optuna.load_study(storage=url)`` per poll opens a new SQLAlchemy pool each time, and
    the old pools' connections stay open until the garbage collector finds them (measured:
    about 40 idle connections after 120 polls), enough with the workers' own to reach
    PostgreSQL's max_connections ("sorry, too many clients already")."""
    return optuna.storages.RDBStorage(url)


def _load(name: str, url: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=_storage(url))


def assert_consistent(study, mlflow_uri):
    """Every trial finished, with exactly one MLflow run in the matching state, nested under
    the study's parent run."""
    assert all(t.state.is_finished() for t in study.trials)
    tracker = Tracker(TrackingConfig(uri=mlflow_uri), f"{study.user_attrs['case_study']}-tune")
    parent = study.user_attrs["mlflow_parent_run_id"]
    problems = TrialRuns(tracker, study.study_name, parent, "", "", {}).audit(study)
    assert problems == [], (parent, problems)


def trial_runs(mlflow_uri, experiment="toy-tune"):
    client = mlflow.MlflowClient(tracking_uri=mlflow_uri)
    exp = client.get_experiment_by_name(experiment)
    out = {}
    for r in client.search_runs([exp.experiment_id]):
        if r.data.tags.get("pernn.role") == "trial":
            out.setdefault(int(r.data.tags["optuna.trial"]), []).append(r)
    return out


def small_nee_params(processed_root: Path, n_trials: int) -> dict:
    """The real params.yaml on generated data, made tiny (3 epochs, small spaces)."""
    params = copy.deepcopy(load_params())
    params["nee_data"] = {
        "site": "SYN",
        "processed_dir": str(processed_root),
        "features": list(synthetic.FEATURES),
    }
    params["train_nee"]["seeds"] = [0]
    for phases in params["train_nee"]["schedules"].values():
        for ph in phases:
            ph["epochs"] = 3
    params["tracking"] = {"uri": "sqlite:///ignored.db", "enabled": True}
    params["tune"].update(heartbeat_s=1, grace_s=3, poll_s=0.2)
    space = params["tune_nee"]["spaces"]["physics_encoded"]
    space["warm_start_epochs"].update(low=1, high=3)
    space["encoder"]["width"] = [8, 32]
    params["tune_nee"].update(n_trials=n_trials)
    params["tune_nee"]["pruner"].update(n_startup_trials=1, n_warmup_steps=0)
    return params


@pytest.fixture(scope="module")
def processed_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("processed")
    synthetic.write_processed(root, site="SYN", days=200, seed=3)
    return root


@pytest.fixture(scope="module")
def pg():
    if find_bin_dir() is None:
        pytest.fail(  # as the torcs tests: a missing server fails, it never passes silently
            "no PostgreSQL server binaries (`make system` installs postgresql); "
            "deselect these tests with -m 'not postgres'"
        )
    with TempPostgres(databases=()) as server:
        yield server
    assert not server.alive()


@pytest.fixture
def storages(request, tmp_path):
    """(optuna URL, mlflow URL) on sqlite or on a fresh pair of PostgreSQL databases."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'optuna.db'}", f"sqlite:///{tmp_path / 'mlflow.db'}"
    server = request.getfixturevalue("pg")
    name = request.node.name.split("[")[0][-20:] + str(time.monotonic_ns())[-6:]
    return server.create_database(f"o_{name}"), server.create_database(f"m_{name}")


def _env(params: dict, tmp_path: Path, mlflow_uri: str) -> dict[str, str]:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return {
        **os.environ,
        "PERNN_PARAMS": str(path),
        "MLFLOW_TRACKING_URI": mlflow_uri,
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "PYTHONWARNINGS": "ignore",
    }


def _workers_of(coordinator: int) -> list[int]:
    """Live worker processes started by ``coordinator`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"pernn.tune.worker" in cmd and str(coordinator).encode() in cmd:
            out.append(int(d.name))
    return out


def _pernn_tune(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([*PERNN, "tune", *args], env=env, cwd=cwd, start_new_session=True)


def _finish(proc: subprocess.Popen[bytes], timeout: float) -> int:
    try:
        return proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.parametrize(
    "storages", ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)], indirect=True
)
def test_killed_worker_loses_nothing_and_a_rerun_resumes(storages, tmp_path, monkeypatch):
    optuna_url, mlflow_url = storages
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_url)  # mlflow.set_tracking_uri sets it too
    params = toy_params(n_trials=8, epoch_s=0.3, epochs=4)
    env = _env(params, tmp_path, mlflow_url)
    case = load_case_study("toy", params)
    name = case.study_name("quadratic")
    args = ["--case-study", "toy", "--workers", "2", "--storage", optuna_url]
    args += ["--out-dir", str(tmp_path / "tuned")]

    coordinator = _pernn_tune(args, env, tmp_path)
    killed = None
    try:
        end = time.monotonic() + 90
        while killed is None and time.monotonic() < end and coordinator.poll() is None:
            time.sleep(0.1)
            try:
                study = _load(name, optuna_url)
            except KeyError:
                continue  # not created yet
            for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
                if t.number >= 1 and t.intermediate_values and PID_ATTR in t.user_attrs:
                    killed = (t.number, t.user_attrs[PID_ATTR])  # mid-trial: it has reported
                    os.kill(killed[1], signal.SIGKILL)
                    break
        assert killed is not None, "no trial was seen running"
        assert _finish(coordinator, 120) == 0
    finally:
        if coordinator.poll() is None:
            os.killpg(coordinator.pid, signal.SIGKILL)
            coordinator.wait()
    assert _workers_of(coordinator.pid) == []  # no orphans

    study = _load(name, optuna_url)
    n_trials = len(study.trials)
    by_state = {}
    for t in study.trials:
        by_state.setdefault(t.state.name, []).append(t)
    assert len(by_state["COMPLETE"]) == 8  # the budget, despite the kill
    (lost,) = by_state["FAIL"]
    assert (lost.number, lost.user_attrs[PID_ATTR]) == killed
    retry = [t for t in study.trials if t.system_attrs.get(RETRY_ATTR) == lost.number]
    assert len(retry) == 1 and retry[0].state.name == "COMPLETE"
    assert retry[0].params == lost.params
    assert_consistent(study, mlflow_url)  # one run per trial, states match, none RUNNING
    killed_run = trial_runs(mlflow_url)[lost.number][0]
    assert killed_run.info.status == "FAILED" and "pernn.failure" in killed_run.data.tags
    assert (
        len(
            {t.data.tags["mlflow.parentRunId"] for r in trial_runs(mlflow_url).values() for t in r}
        )
        == 1
    )

    # a rerun with the same budget runs nothing; a larger one only the missing trials (the
    # coordinator in this process this time: the same function the command calls)
    out = tmp_path / "tuned" / "quadratic.yaml"
    tune(case, "quadratic", out, storage=optuna_url, workers=2)
    assert len(_load(name, optuna_url).trials) == n_trials
    tune(case, "quadratic", out, storage=optuna_url, workers=2, n_trials=10)
    again = _load(name, optuna_url)
    done = [t for t in again.trials if t.state.name == "COMPLETE"]
    assert len(done) == 10 and len(again.trials) == n_trials + 2
    assert {t.number for t in by_state["COMPLETE"]} <= {t.number for t in done}
    # no configuration ran twice, except the retry of the killed trial
    configs = [tuple(sorted(t.params.items())) for t in again.trials if t.number != lost.number]
    assert len(set(configs)) == len(configs)
    assert_consistent(again, mlflow_url)
    tuned = yaml.safe_load((tmp_path / "tuned" / "quadratic.yaml").read_text())
    assert tuned["tuned"] and tuned["n_complete"] == 10


@pytest.mark.postgres
@pytest.mark.parametrize("storages", ["postgresql"], indirect=True)
def test_two_workers_tune_a_nee_model_on_postgresql(
    storages, processed_root, tmp_path, monkeypatch
):
    optuna_url, mlflow_url = storages
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_url)
    params = small_nee_params(processed_root, n_trials=6)
    env = _env(params, tmp_path, mlflow_url)
    out = tmp_path / "tuned"
    proc = _pernn_tune(
        ["--model", "pernn", "--workers", "2", "--storage", optuna_url, "--out-dir", str(out)],
        env,
        tmp_path,
    )
    assert _finish(proc, 240) == 0
    assert _workers_of(proc.pid) == []
    case = load_case_study("nee", params)
    study = _load(case.study_name("pernn"), optuna_url)
    assert len([t for t in study.trials if t.state.name in ("COMPLETE", "PRUNED")]) == 6
    pids = {t.user_attrs[PID_ATTR] for t in study.trials}
    assert len(pids) == 2  # both workers ran trials
    client = mlflow.MlflowClient(tracking_uri=mlflow_url)
    exp = client.get_experiment_by_name("nee-tune")
    runs = client.search_runs([exp.experiment_id])
    trial_numbers = sorted(
        int(r.data.tags["optuna.trial"]) for r in runs if "optuna.trial" in r.data.tags
    )
    assert trial_numbers == [t.number for t in study.trials]
    tuned = yaml.safe_load((out / "pernn.yaml").read_text())
    assert tuned["tuned"] and tuned["study"] == study.study_name


def test_stopping_the_coordinator_fails_running_trials_and_writes_nothing(tmp_path, monkeypatch):
    """`dvc repro` killed (SIGTERM to the stage) in the middle of a study."""
    optuna_url, mlflow_url = f"sqlite:///{tmp_path / 'o.db'}", f"sqlite:///{tmp_path / 'm.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_url)
    params = toy_params(n_trials=6, epoch_s=0.3, epochs=4)
    env = _env(params, tmp_path, mlflow_url)
    case = load_case_study("toy", params)
    name, out = case.study_name("quadratic"), tmp_path / "tuned"
    args = [
        "--case-study",
        "toy",
        "--workers",
        "2",
        "--storage",
        optuna_url,
        "--out-dir",
        str(out),
    ]
    coordinator = _pernn_tune(args, env, tmp_path)
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end:
            time.sleep(0.1)
            try:
                study = _load(name, optuna_url)
            except KeyError:
                continue
            states = [t.state.name for t in study.get_trials(deepcopy=False)]
            if "COMPLETE" in states and states.count("RUNNING") == 2:
                break
        else:
            pytest.fail("the study did not get going")
        os.kill(coordinator.pid, signal.SIGTERM)
        assert _finish(coordinator, 60) != 0
    finally:
        if coordinator.poll() is None:
            os.killpg(coordinator.pid, signal.SIGKILL)
            coordinator.wait()
    assert _workers_of(coordinator.pid) == []
    assert not (out / "quadratic.yaml").exists()  # nothing half-done
    study = _load(name, optuna_url)
    assert "RUNNING" not in {t.state.name for t in study.trials}
    assert_consistent(study, mlflow_url)
    tune(case, "quadratic", out / "quadratic.yaml", storage=optuna_url)  # the rerun finishes it
    again = _load(name, optuna_url)
    assert sum(t.state.name == "COMPLETE" for t in again.trials) == 6
    assert (out / "quadratic.yaml").exists()


def _claim_in_thread(claim, study):
    """Acquire ``claim`` in a thread; the thread records the study's trial states it counted
    once it got the claim (what a worker decides on)."""
    seen: list[list[str]] = []

    def take():
        with claim.held_for():
            seen.append([t.state.name for t in study.get_trials(deepcopy=False)])

    thread = threading.Thread(target=take, daemon=True)
    thread.start()
    return thread, seen


@pytest.mark.parametrize(
    "storages", ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)], indirect=True
)
def test_a_second_worker_counts_only_after_the_first_created_its_trial(storages):
    """The race behind 7 finished trials for a budget of 6 (two workers counting 5 at the same
    moment): a worker holding the claim creates its trial before any other worker counts."""
    url, _ = storages
    first, second = optuna.storages.RDBStorage(url), optuna.storages.RDBStorage(url)
    study = optuna.create_study(study_name="claims", storage=first)
    mine = TrialClaim(first, "claims", poll_s=0.01)
    mine.acquire()
    thread, seen = _claim_in_thread(
        TrialClaim(second, "claims", poll_s=0.01),
        optuna.load_study(study_name="claims", storage=second),
    )
    time.sleep(0.5)
    assert seen == [] and thread.is_alive()  # waits while the claim is held
    study.ask()  # the trial is created (RUNNING) ...
    mine.release()  # ... then the claim is given back, as the objective does
    thread.join(10)
    assert seen == [["RUNNING"]]
    # another study's claim is independent
    with TrialClaim(second, "another study").held_for():
        mine.acquire()
        mine.release()


@pytest.mark.parametrize(
    "storages", ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)], indirect=True
)
def test_a_killed_worker_holding_the_claim_does_not_block_the_study(storages, tmp_path):
    url, _ = storages
    code = (
        "import sys, time, optuna\n"
        "from pernn.tune.claim import TrialClaim\n"
        "claim = TrialClaim(optuna.storages.RDBStorage(sys.argv[1]), 'claims')\n"
        "claim.acquire()\n"
        "print('held', flush=True)\n"
        "time.sleep(600)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code, url], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        storage = optuna.storages.RDBStorage(url)
        optuna.create_study(study_name="claims", storage=storage, load_if_exists=True)
        thread, seen = _claim_in_thread(
            TrialClaim(storage, "claims", poll_s=0.01),
            optuna.load_study(study_name="claims", storage=storage),
        )
        time.sleep(0.5)
        assert thread.is_alive()
        holder.kill()  # SIGKILL: no cleanup in the holder; the server or the kernel drops it
        thread.join(10)
        assert seen == [[]]
    finally:
        holder.kill()
        holder.wait()
