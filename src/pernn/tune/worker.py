"""A tuning worker: runs trials of one study until the study has its budget of finished trials.

Several workers (processes on one machine, or machines sharing a PostgreSQL storage) cooperate
through the storage alone: before each trial a worker counts the study's finished (COMPLETE,
PRUNED) and running trials and starts one only while ``finished + running < budget``; when the
rest are running elsewhere it waits, so a trial lost with a dead worker is still replaced. The
count and the new trial's creation happen under a study-wide lock (:mod:`pernn.tune.claim`), so
two workers never both take the last place.

Lost trials (a worker killed mid-trial) are failed, never left RUNNING:

- **same machine**: each trial records its worker's pid and an owner key (host, boot id, pid
  namespace). Any worker or coordinator with the same owner key fails RUNNING trials whose
  pid is gone (at once, before every trial and when the coordinator finishes);
- **other machines**: Optuna's heartbeat. A running trial's worker records a heartbeat every
  ``tune.heartbeat_s``; a trial silent for ``tune.grace_s`` is failed by whichever worker
  starts a trial next (``optuna.storages.fail_stale_trials``).

Either way the lost trial's MLflow run is marked FAILED and its parameters are queued again
(``tune.max_retry`` times), so the configuration is not lost either.

Started by the coordinator as ``python -m pernn.tune.worker ...`` (see :func:`main`).
"""

from __future__ import annotations

import argparse
import collections
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
import warnings
from collections.abc import Callable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pernn.errors import PernnError
from pernn.progress import TrialProgress
from pernn.tune.casestudy import CaseStudy, TrialContext, load_case_study
from pernn.tune.claim import TrialClaim
from pernn.tune.config import ExecutionConfig, StudyConfig
from pernn.tune.interrupts import INTERRUPTS
from pernn.tune.runs import FAILURE_TAG, TrialRuns
from pernn.tune.space import Space

if TYPE_CHECKING:
    import optuna
    from optuna.trial import FrozenTrial

log = logging.getLogger("pernn.tune.worker")  # also when run as __main__

OWNER_ATTR = "pernn.owner"
PID_ATTR = "pernn.pid"
PARENT_ATTR = "mlflow_parent_run_id"
RETRY_ATTR = "pernn.retry_of"
DEFAULT_ATTR = "pernn.default"


class TuneError(PernnError):
    """A study could not run (every trial fails, the budget was not reached, a bad storage)."""


@lru_cache(maxsize=1)
def owner_key() -> str:
    """Host name, boot id and pid namespace: two processes with the same key see the same pids.

    Containers on one host share the boot id but not the pid namespace, so a pid check is only
    trusted between processes with the same key."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()[:8]
    except OSError:
        boot = "?"
    try:
        pidns = str(Path("/proc/self/ns/pid").stat().st_ino)
    except OSError:
        pidns = "?"
    return f"{socket.gethostname()}/{boot}/{pidns}"


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, killed but not yet reaped, counts as dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rpartition(")")[2].split()[0] != "Z"


def quiet_optuna() -> None:
    """Optuna's messages through our log format (one line per finished trial), no duplicates."""
    import optuna

    optuna.logging.disable_default_handler()
    optuna.logging.enable_propagation()
    optuna.logging.set_verbosity(optuna.logging.INFO)


def make_storage(
    url: str,
    cfg: ExecutionConfig,
    on_stale: Callable[[optuna.Study, FrozenTrial], None] | None = None,
) -> optuna.storages.RDBStorage:
    """RDB storage with heartbeats (sqlite waits for locks instead of failing at once)."""
    import optuna

    engine_kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        engine_kwargs["connect_args"] = {"timeout": 60}
    else:
        engine_kwargs["pool_pre_ping"] = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(
            url,
            engine_kwargs=engine_kwargs,
            heartbeat_interval=cfg.heartbeat_s,
            grace_period=cfg.grace_s,
            heartbeat_stale_trial_callback=on_stale,
        )


def derive_seed(base: int, n_existing: int, worker_index: int) -> int:
    """The sampler seed of a worker: the same study state and worker index give the same seed
    (one worker is reproducible), but a resumed study or a second worker draws new points
    instead of repeating the first ones."""
    return int(np.random.SeedSequence([base, n_existing, worker_index]).generate_state(1)[0])


def make_sampler(cfg: StudyConfig, seed: int) -> optuna.samplers.BaseSampler:
    import optuna

    if cfg.sampler.kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(
            seed=seed,
            n_startup_trials=cfg.sampler.n_startup_trials,
            multivariate=cfg.sampler.multivariate,
            constant_liar=True,  # running trials count as bad: parallel workers spread out
        )


def make_pruner(cfg: StudyConfig) -> optuna.pruners.BasePruner:
    import optuna

    p = cfg.pruner
    if p.kind == "none":
        return optuna.pruners.NopPruner()
    if p.kind == "successive_halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=max(1, p.n_warmup_steps))
    percentile = 50.0 if p.kind == "median" else p.percentile
    return optuna.pruners.PercentilePruner(
        percentile,
        n_startup_trials=p.n_startup_trials,
        n_warmup_steps=p.n_warmup_steps,
        interval_steps=p.interval_steps,
    )


def retry(study: optuna.Study, trial: FrozenTrial, max_retry: int) -> int | None:
    """Queue a lost trial's parameters again (at most ``max_retry`` times along a chain)."""
    import optuna

    chain = [*trial.system_attrs.get("pernn.retry_chain", []), trial.number]
    if len(chain) > max_retry or not trial.params:
        return None
    study.add_trial(
        optuna.trial.create_trial(
            state=optuna.trial.TrialState.WAITING,
            params=trial.params,
            distributions=trial.distributions,
            system_attrs={RETRY_ATTR: trial.number, "pernn.retry_chain": chain},
        )
    )
    return trial.number


class Lost:
    """What happens to a trial whose worker died: MLflow run FAILED, parameters queued again."""

    def __init__(self, cfg: ExecutionConfig) -> None:
        self.cfg = cfg
        self.runs: TrialRuns | None = None

    def __call__(self, study: optuna.Study, trial: FrozenTrial, reason: str = "") -> None:
        reason = reason or f"heartbeat stale (no heartbeat for {self.cfg.grace_s} s)"
        log.warning("trial %d of %s lost: %s", trial.number, study.study_name, reason)
        if self.runs is not None:
            self.runs.lost(trial, reason)
        again = retry(study, trial, self.cfg.max_retry)
        if again is not None:
            log.info("queued the parameters of trial %d again", again)


def sweep(study: optuna.Study, lost: Lost) -> int:
    """Fail the study's lost trials: heartbeat-stale ones (any machine) and those of dead
    workers on this machine. Returns how many this call failed."""
    import optuna
    from optuna.trial import TrialState

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        before = len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,)))
        optuna.storages.fail_stale_trials(study)  # calls `lost` for each trial it fails
        n = len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,))) - before
    storage = study._storage
    me = owner_key()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        pid = t.user_attrs.get(PID_ATTR)
        if t.user_attrs.get(OWNER_ATTR) != me or not isinstance(pid, int) or pid_alive(pid):
            continue
        reason = f"worker pid {pid} on this machine died during the trial"
        try:
            storage.set_trial_user_attr(t._trial_id, FAILURE_TAG, reason)
            if not storage.set_trial_state_values(t._trial_id, TrialState.FAIL):
                continue
        except optuna.exceptions.UpdateFinishedTrialError:
            continue  # another process failed it first
        n += 1
        lost(study, storage.get_trial(t._trial_id), reason)
    return n


class Objective:
    """Optuna's objective: sample, train on train, score on validation, feed the pruner."""

    def __init__(
        self,
        case: CaseStudy,
        model: str,
        space: Space,
        runs: TrialRuns,
        claim: TrialClaim | None = None,
    ) -> None:
        self.case, self.model, self.space, self.runs = case, model, space, runs
        self.claim = claim
        self.last_number: int | None = None

    def __call__(self, trial: optuna.Trial) -> float:
        import optuna

        if self.claim is not None:
            self.claim.release()  # the trial exists in the storage: other workers count it
        self.last_number = trial.number
        with INTERRUPTS.allowed():  # Optuna fails the trial on an interrupt from here on
            trial.set_user_attr(OWNER_ATTR, owner_key())
            trial.set_user_attr(PID_ATTR, os.getpid())
            run = self.runs.start(trial)
            try:
                overrides = self.space.suggest(trial)
                trial.set_user_attr("overrides", overrides)

                def report(step: int, value: float) -> None:
                    if not math.isfinite(value):
                        return
                    trial.report(float(value), int(step))
                    if trial.should_prune():
                        raise optuna.TrialPruned(f"pruned at step {step} ({value:.4g})")

                ctx = TrialContext(report, run, self.case.config.trial_seed, trial.number)
                return float(self.case.objective(self.model, overrides, ctx))
            except optuna.TrialPruned:
                raise
            except BaseException as exc:
                self.runs.fail_now(run, f"{type(exc).__name__}: {exc}")
                raise


def trial_tags(case: CaseStudy, model: str) -> dict[str, str]:
    from pernn.tracking import git_commit

    return {
        **case.tags(model),
        "seed": str(case.config.trial_seed),
        "git_commit": git_commit(),
        "data_version": case.data_version(),
        "dvc_stage": os.environ.get("PERNN_DVC_STAGE", f"tune_{case.name}@{model}"),
    }


def counts(study: optuna.Study) -> collections.Counter[str]:
    return collections.Counter(t.state.name for t in study.get_trials(deepcopy=False))


def run_worker(
    case: CaseStudy,
    model: str,
    cfg: ExecutionConfig,
    storage_url: str,
    study_name: str,
    budget: int,
    worker_index: int = 0,
    deadline: float | None = None,
) -> dict[str, int]:
    """Run trials until the study has ``budget`` finished trials (or ``deadline``, a
    ``time.time()`` value, passes). Returns the study's trial counts by state."""
    import optuna

    quiet_optuna()
    space = case.space(model)
    lost = Lost(cfg)
    storage = make_storage(storage_url, cfg, lost)
    n_existing = len(optuna.load_study(study_name=study_name, storage=storage).trials)
    seed = derive_seed(case.config.seed, n_existing, worker_index)
    study = optuna.load_study(
        study_name=study_name,
        storage=storage,
        sampler=make_sampler(case.config, seed),
        pruner=make_pruner(case.config),
    )
    runs = TrialRuns(
        case.tracker(),
        study_name,
        study.user_attrs.get(PARENT_ATTR),
        model,
        case.config.metric,
        trial_tags(case, model),
    )
    lost.runs = runs
    claim = TrialClaim(storage, study_name)
    objective = Objective(case, model, space, runs, claim)
    failures, ran = 0, 0
    log.info(
        "worker %d on %s (pid %d, sampler seed %d)", worker_index, study_name, os.getpid(), seed
    )
    n = counts(study)
    progress = TrialProgress(
        budget,
        label=study_name if worker_index == 0 else f"{study_name} (worker {worker_index})",
        metric=case.config.metric,
        initial=n["COMPLETE"] + n["PRUNED"],
    )
    with progress:
        while True:
            sweep(study, lost)
            with claim.held_for():  # count and create the trial with no other worker between
                n = counts(study)
                done = n["COMPLETE"] + n["PRUNED"]
                if done >= budget:
                    break
                if deadline is not None and time.time() >= deadline:
                    log.info(
                        "worker %d: study timeout reached with %d/%d trials",
                        worker_index,
                        done,
                        budget,
                    )
                    break
                if done + n["RUNNING"] >= budget:
                    claim.release()
                    time.sleep(cfg.poll_s)  # the last trials run elsewhere; replace them if lost
                    continue
                try:
                    with INTERRUPTS.deferred():  # never between Optuna's ask and tell
                        study.optimize(  # the objective releases the claim once asked
                            objective,
                            n_trials=1,
                            catch=(Exception,),
                            callbacks=[runs.finish, progress],
                        )
                except ValueError as exc:
                    if not str(exc).startswith("Cannot tell a"):
                        raise
                    # another worker failed this trial while it ran (a heartbeat came too
                    # late): its result is dropped, the other worker queued its parameters again
                    log.warning(
                        "trial %s was failed by another worker: %s", objective.last_number, exc
                    )
            ran += 1
            state = next(
                (
                    t.state.name
                    for t in study.get_trials(deepcopy=False)
                    if t.number == objective.last_number
                ),
                "FAIL",
            )
            failures = failures + 1 if state == "FAIL" else 0
            if failures >= case.config.max_consecutive_failures:
                raise TuneError(
                    f"{study_name}: {failures} trials in a row failed (see the warnings above); "
                    "the study stops"
                )
    log.info("worker %d done: ran %d trials; study %s", worker_index, ran, dict(counts(study)))
    return dict(counts(study))


def _exit_with_parent(parent: int) -> None:
    """Interrupt the worker (its trial is then failed cleanly) when the coordinator dies."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        log.warning("coordinator %d is gone: stopping", parent)
        os.kill(os.getpid(), signal.SIGTERM)  # handled by INTERRUPTS, as the coordinator's

    threading.Thread(target=watch, daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    """``python -m pernn.tune.worker``: one worker process (started by the coordinator)."""
    from pernn.config import load_params
    from pernn.logs import setup_logging
    from pernn.tune.config import load_execution_config

    ap = argparse.ArgumentParser(description="pernn tuning worker (started by `pernn tune`)")
    ap.add_argument("--case-study", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--params-file", type=Path, required=True)
    ap.add_argument("--storage", required=True)
    ap.add_argument("--study", required=True)
    ap.add_argument("--budget", type=int, required=True)
    ap.add_argument("--worker-index", type=int, default=0)
    ap.add_argument("--deadline", type=float, default=None)
    ap.add_argument("--parent-pid", type=int, default=None)
    args = ap.parse_args(argv)
    setup_logging()

    with INTERRUPTS.installed():
        if args.parent_pid:
            _exit_with_parent(args.parent_pid)
        try:
            params: Mapping[str, Any] = load_params(args.params_file)
            case = load_case_study(args.case_study, params)
            run_worker(
                case,
                args.model,
                load_execution_config(params),
                args.storage,
                args.study,
                args.budget,
                args.worker_index,
                args.deadline,
            )
        except KeyboardInterrupt:
            log.warning("worker %d interrupted", args.worker_index)
            return 130
        except PernnError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
