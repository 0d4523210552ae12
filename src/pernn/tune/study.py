"""The coordinator: one study per model, workers, lost-trial sweeps, the tuned file.

:func:`tune` is what the ``tune_<case>`` stages and ``pernn tune`` run:

1. budget 0 (the quick profile): write ``tuned: false`` and return (no study, no database);
2. create the study and the MLflow database and experiment **once, before any worker starts**
   (two workers racing to create a fresh MLflow sqlite database fail), the study's parent run
   and the default trial (the params.yaml configuration, so tuning never reports a result
   worse than the default on validation);
3. sweep lost trials and reconcile MLflow (a previous run may have been killed);
4. run the workers: in this process for one worker, else ``workers`` processes of
   :mod:`pernn.tune.worker`, each in its own process group, stopped with it;
5. sweep and reconcile again, then write the best trial as the tuned file (atomically).

Rerunning resumes: the study keeps every recorded trial, only the missing ones run.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pernn import io
from pernn.overrides import TunedFile, write_tuned
from pernn.progress import ENV_MODE, TrialProgress, resolve_mode
from pernn.tune.casestudy import CaseStudy
from pernn.tune.config import ExecutionConfig, load_execution_config, redact, resolve_storage
from pernn.tune.interrupts import INTERRUPTS, STOP_GRACE_S
from pernn.tune.runs import TrialRuns
from pernn.tune.worker import (
    DEFAULT_ATTR,
    PARENT_ATTR,
    Lost,
    TuneError,
    counts,
    make_storage,
    quiet_optuna,
    run_worker,
    sweep,
    trial_tags,
)

if TYPE_CHECKING:
    import optuna

log = logging.getLogger(__name__)


def open_study(
    case: CaseStudy, model: str, storage_url: str, cfg: ExecutionConfig
) -> tuple[optuna.Study, TrialRuns, Lost]:
    """Create (or load) the study, its MLflow parent run and the default trial."""
    import optuna

    quiet_optuna()
    space = case.space(model)
    case.check(model, space.overrides(space.corner()))  # a bad target fails before any trial
    name = case.study_name(model)
    tracker = case.tracker()  # creates the MLflow schema and experiment, once, here
    lost = Lost(cfg)
    storage = make_storage(storage_url, cfg, lost)
    study = optuna.create_study(
        study_name=name, storage=storage, direction=case.config.direction, load_if_exists=True
    )
    if "space" not in study.user_attrs:
        study.set_user_attr("case_study", case.name)
        study.set_user_attr("model", model)
        study.set_user_attr("metric", case.config.metric)
        study.set_user_attr("space", space.describe())
    if PARENT_ATTR not in study.user_attrs:
        parent = tracker.parent(
            f"tune-{model}",
            group=name,
            tags={**case.tags(model), "optuna.study": name, "data_version": case.data_version()},
        )
        study.set_user_attr(PARENT_ATTR, parent.run_id)
    runs = TrialRuns(
        tracker,
        name,
        study.user_attrs.get(PARENT_ATTR),
        model,
        case.config.metric,
        trial_tags(case, model),
    )
    lost.runs = runs
    trials = study.get_trials(deepcopy=False)
    if case.config.enqueue_default and not any(t.user_attrs.get(DEFAULT_ATTR) for t in trials):
        study.enqueue_trial(space.default_values(), user_attrs={DEFAULT_ATTR: True})
    return study, runs, lost


def _worker_cmd(
    case: CaseStudy,
    model: str,
    params_file: Path,
    storage_url: str,
    study: str,
    budget: int,
    index: int,
    deadline: float | None,
) -> list[str]:
    cmd = [
        sys.executable,
        "-m",
        "pernn.tune.worker",
        "--case-study",
        case.name,
        "--model",
        model,
        "--params-file",
        str(params_file),
        "--storage",
        storage_url,
        "--study",
        study,
        "--budget",
        str(budget),
        "--worker-index",
        str(index),
        "--parent-pid",
        str(os.getpid()),
    ]
    if deadline is not None:
        cmd += ["--deadline", repr(deadline)]
    return cmd


def _stop(procs: list[subprocess.Popen[bytes]], timeout: float = STOP_GRACE_S) -> None:
    """SIGTERM each live worker's process group, then SIGKILL what is left; reap all."""
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
    end = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        with contextlib.suppress(ProcessLookupError):  # anything the worker left behind
            os.killpg(p.pid, signal.SIGKILL)


def run_workers(
    case: CaseStudy,
    model: str,
    storage_url: str,
    study_name: str,
    budget: int,
    workers: int,
    deadline: float | None,
    study: optuna.Study | None = None,
) -> list[int]:
    """``workers`` worker processes on one study; returns their exit codes.

    On a terminal (progress mode ``bar``) the workers show no progress of their own and this
    process shows one bar for the study's trials (polling ``study``, when given); otherwise
    each worker logs its own progress lines."""
    env, watch = None, None
    if resolve_mode() == "bar":
        env = {**os.environ, ENV_MODE: "off"}  # one bar on the terminal, not one per worker
        if study is not None:
            n = counts(study)
            watch = TrialProgress(
                budget,
                label=study_name,
                metric=case.config.metric,
                initial=n["COMPLETE"] + n["PRUNED"],
                mode="bar",
            )
    with tempfile.TemporaryDirectory(prefix="pernn-tune-") as tmp:
        params_file = io.write_yaml(dict(case.params), Path(tmp) / "params.yaml")
        procs: list[subprocess.Popen[bytes]] = []
        try:
            for i in range(workers):
                cmd = _worker_cmd(
                    case, model, params_file, storage_url, study_name, budget, i, deadline
                )
                procs.append(subprocess.Popen(cmd, start_new_session=True, env=env))
            log.info("%s: %d workers (pids %s)", study_name, workers, [p.pid for p in procs])
            shown = time.monotonic()
            while any(p.poll() is None for p in procs):
                time.sleep(0.2)  # polling reaps a killed worker at once (no zombie pid)
                if watch is not None and study is not None and time.monotonic() - shown >= 2:
                    watch.show(study)
                    shown = time.monotonic()
        finally:
            _stop(procs)
            if watch is not None:
                watch.close()
    codes = [int(p.returncode) for p in procs]
    for i, code in enumerate(codes):
        if code != 0:
            log.warning("worker %d (pid %d) exited with %d", i, procs[i].pid, code)
    return codes


def best_file(case: CaseStudy, model: str, study: optuna.Study) -> TunedFile:
    n = counts(study)
    complete = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    common: dict[str, Any] = {
        "case_study": case.name,
        "model": model,
        "data_source": case.data_source(),
        "data_version": case.data_version(),
        "study": study.study_name,
        "metric": case.config.metric,
        "direction": case.config.direction,
        "n_complete": n["COMPLETE"],
        "n_pruned": n["PRUNED"],
        "n_failed": n["FAIL"],
    }
    if not complete:
        return TunedFile(tuned=False, reason="no trial completed", **common)
    best = study.best_trial
    default = [t for t in complete if t.user_attrs.get(DEFAULT_ATTR)]
    space = case.space(model)
    return TunedFile(
        tuned=True,
        best_trial=best.number,
        best_value=float(best.value) if best.value is not None else None,
        default_value=float(default[0].value)
        if default and default[0].value is not None
        else None,
        params=dict(best.params),
        overrides=space.overrides(best.params),
        **common,
    )


def tune(
    case: CaseStudy,
    model: str,
    out: Path | None,
    metrics_path: Path | None = None,
    *,
    storage: str | None = None,
    workers: int | None = None,
    n_trials: int | None = None,
    exec_cfg: ExecutionConfig | None = None,
) -> TunedFile:
    """Tune ``model`` (see the module docstring); write the tuned file to ``out``."""
    cfg = exec_cfg or load_execution_config(case.params)
    budget = case.config.n_trials if n_trials is None else n_trials
    n_workers = workers or cfg.workers
    if model not in case.models():
        raise TuneError(f"{case.name} has no model {model!r}; have {list(case.models())}")
    t0 = time.perf_counter()
    if budget == 0:
        case.space(model)  # still check the space
        tuned = TunedFile(
            case.name,
            model,
            tuned=False,
            reason=f"tune_{case.name}.n_trials is 0 (no tuning)",
            data_source=case.data_source(),
            data_version=case.data_version(),
        )
        _write(tuned, out, metrics_path, {"n_trials": 0, "seconds": time.perf_counter() - t0})
        log.info("%s %s: no tuning (budget 0): wrote %s", case.name, model, out)
        return tuned
    url = resolve_storage(storage, cfg)
    with INTERRUPTS.installed():  # SIGTERM (kill, a CI timeout) stops as Ctrl-C does
        study, runs, lost = open_study(case, model, url, cfg)
        sweep(study, lost)
        runs.reconcile(study)
        before = counts(study)
        done = before["COMPLETE"] + before["PRUNED"]
        log.info(
            "%s: %d/%d trials finished, storage %s, %d worker(s)",
            study.study_name,
            done,
            budget,
            redact(url),
            n_workers,
        )
        timeout = case.config.timeout_s
        deadline = time.time() + timeout if timeout else None
        try:
            if done < budget:
                if n_workers == 1:
                    run_worker(case, model, cfg, url, study.study_name, budget, 0, deadline)
                else:
                    run_workers(
                        case, model, url, study.study_name, budget, n_workers, deadline, study
                    )
        finally:
            sweep(study, lost)
            runs.reconcile(study)
    after = counts(study)
    done = after["COMPLETE"] + after["PRUNED"]
    timed_out = deadline is not None and time.time() >= deadline
    if done < budget and not timed_out:
        raise TuneError(
            f"{study.study_name}: {done} of {budget} trials finished (workers failed: see the "
            "log above); rerun to resume the study"
        )
    tuned = best_file(case, model, study)
    seconds = time.perf_counter() - t0
    new = done - (before["COMPLETE"] + before["PRUNED"])
    metrics = {
        "study": study.study_name,
        "storage": redact(url),
        "n_trials": budget,
        "workers": n_workers,
        "complete": after["COMPLETE"],
        "pruned": after["PRUNED"],
        "failed": after["FAIL"],
        "new_trials": new,
        "best_value": tuned.best_value,
        "default_value": tuned.default_value,
        "seconds": seconds,
        "trials_per_minute": 60.0 * new / seconds if new else None,
    }
    _log_parent(runs, tuned, metrics)
    _write(tuned, out, metrics_path, metrics)
    log.info(
        "%s: best %s=%.5g (trial %s; default %s) -> %s",
        study.study_name,
        case.config.metric,
        tuned.best_value if tuned.best_value is not None else math.nan,
        tuned.best_trial,
        tuned.default_value,
        out,
    )
    return tuned


def _log_parent(runs: TrialRuns, tuned: TunedFile, metrics: Mapping[str, Any]) -> None:
    from pernn.tracking import Run

    parent = Run(runs.parent_run_id if runs.enabled else None)
    values = {k: v for k, v in metrics.items() if isinstance(v, int | float)}
    if tuned.best_value is not None:
        values[f"best/{runs.metric}"] = tuned.best_value
    if tuned.default_value is not None:
        values[f"default/{runs.metric}"] = tuned.default_value
    parent.log_metrics(values)
    parent.set_tags({"optuna.best_trial": tuned.best_trial, "optuna.storage": metrics["storage"]})


def _write(
    tuned: TunedFile, out: Path | None, metrics_path: Path | None, metrics: Mapping[str, Any]
) -> None:
    if out is not None:
        write_tuned(tuned, out)
    if metrics_path is not None:
        io.write_json(dict(metrics), metrics_path)


def trials_table(study: optuna.Study) -> list[dict[str, Any]]:
    """One row per trial (for ``pernn tune show``)."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        seconds = (
            (t.datetime_complete - t.datetime_start).total_seconds()
            if t.datetime_complete and t.datetime_start
            else None
        )
        rows.append(
            {
                "trial": t.number,
                "state": t.state.name,
                "value": t.value,
                "seconds": seconds,
                "default": bool(t.user_attrs.get(DEFAULT_ATTR)),
                **t.params,
            }
        )
    return rows
