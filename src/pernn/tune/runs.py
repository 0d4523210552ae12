"""One MLflow run per Optuna trial, nested under the study's parent run (our own callback:
optuna-integration's ``MLflowCallback`` is deprecated).

A trial's run is created when the trial starts (tags ``optuna.study``, ``optuna.trial``,
``optuna.state=RUNNING``) so its per-epoch history can be logged into it, and finished by the
study callback once Optuna has stored the trial's final state: parameters, the objective
value, the pruner's intermediate values, ``optuna.state`` and the run status (FINISHED for
COMPLETE and PRUNED, FAILED for FAIL).

A worker can die between those two moments. :meth:`TrialRuns.reconcile` (run by the
coordinator before and after its workers, and on every lost trial) makes MLflow agree with
Optuna: every finished trial has exactly one run, in the matching state; a run still RUNNING
for a finished trial is finished; a duplicate is deleted; a failed trial without a run gets one.
Runs are found by their tags, so nothing depends on a worker having saved the run id.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from pernn.tracking import PARENT_TAG, Run, Tracker, _clean_params

if TYPE_CHECKING:
    import optuna
    from optuna.trial import FrozenTrial

log = logging.getLogger(__name__)

STUDY_TAG = "optuna.study"
TRIAL_TAG = "optuna.trial"
STATE_TAG = "optuna.state"
FAILURE_TAG = "pernn.failure"
RUN_ID_ATTR = "mlflow_run_id"


class TrialRuns:
    """MLflow side of one study (a no-op when tracking is off)."""

    def __init__(
        self,
        tracker: Tracker,
        study_name: str,
        parent_run_id: str | None,
        model: str,
        metric: str,
        tags: Mapping[str, Any],
    ) -> None:
        self.tracker = tracker
        self.study_name = study_name
        self.parent_run_id = parent_run_id
        self.model = model
        self.metric = metric
        self.tags = {k: str(v) for k, v in tags.items()}

    @property
    def enabled(self) -> bool:
        return self.tracker.enabled and self.tracker.experiment_id is not None

    def _client(self) -> Any:
        import mlflow

        return mlflow.MlflowClient(tracking_uri=self.tracker.uri)

    def _create(self, number: int, state: str) -> str:
        tags = {
            **self.tags,
            PARENT_TAG: "trial",
            STUDY_TAG: self.study_name,
            TRIAL_TAG: str(number),
            STATE_TAG: state,
        }
        if self.parent_run_id:
            tags["mlflow.parentRunId"] = self.parent_run_id
        run = self._client().create_run(
            str(self.tracker.experiment_id), run_name=f"{self.model}-trial{number:03d}", tags=tags
        )
        return str(run.info.run_id)

    def start(self, trial: optuna.Trial) -> Run:
        """The trial's run, created RUNNING (its id also goes to the trial's user attrs)."""
        if not self.enabled:
            return Run(None)
        run_id = self._create(trial.number, "RUNNING")
        trial.set_user_attr(RUN_ID_ATTR, run_id)
        return Run(run_id)

    def fail_now(self, run: Run, reason: str) -> None:
        """Mark a trial's run FAILED at once (the worker is about to re-raise an error)."""
        if run.run_id is None:
            return
        client = self._client()
        client.set_tag(run.run_id, FAILURE_TAG, reason[:5000])
        client.set_tag(run.run_id, STATE_TAG, "FAIL")
        client.set_terminated(run.run_id, "FAILED")

    def finish(self, study: optuna.Study, trial: FrozenTrial) -> None:
        """Study callback: record the trial's final state (Optuna has already stored it)."""
        if not self.enabled:
            return
        run_id = trial.user_attrs.get(RUN_ID_ATTR)
        if not run_id:
            found = self._runs().get(trial.number, [])
            run_id = found[0].info.run_id if found else self._create(trial.number, "FAIL")
        self._finalize(str(run_id), trial)

    def lost(self, trial: FrozenTrial, reason: str) -> None:
        """A trial whose worker died: its run becomes FAILED with the reason."""
        if not self.enabled:
            return
        found = self._runs().get(trial.number, [])
        run_id = found[0].info.run_id if found else self._create(trial.number, "FAIL")
        self._client().set_tag(run_id, FAILURE_TAG, reason)
        self._finalize(run_id, trial)

    def _finalize(self, run_id: str, trial: FrozenTrial) -> None:
        from mlflow.entities import Metric

        client = self._client()
        now = int(time.time() * 1000)
        state = trial.state.name
        metrics = [
            Metric(f"trial/{self.metric}", float(v), now, int(step))
            for step, v in sorted(trial.intermediate_values.items())
            if math.isfinite(v)
        ]
        if trial.value is not None and math.isfinite(trial.value):
            # its own key: the per-epoch history already logs ``self.metric`` (steps 0..n), and
            # MLflow shows a key's value at the highest step, the last epoch, not the best one
            metrics.append(Metric(f"objective/{self.metric}", float(trial.value), now, 0))
        if trial.datetime_start is not None and trial.datetime_complete is not None:
            seconds = (trial.datetime_complete - trial.datetime_start).total_seconds()
            metrics.append(Metric("trial/seconds", seconds, now, 0))
        values = {
            **trial.params,
            **{f"override.{k}": v for k, v in self._overrides(trial).items()},
        }
        for i in range(0, len(metrics), 1000):
            client.log_batch(run_id, metrics=metrics[i : i + 1000])
        client.set_tag(run_id, STATE_TAG, state)
        self._log_params(run_id, _clean_params(values))
        client.set_terminated(run_id, "FAILED" if state == "FAIL" else "FINISHED")

    def _log_params(self, run_id: str, params: Mapping[str, str]) -> None:
        """Log the params not there yet. Two processes may finalize one run at the same time
        (a trial failed by another worker's sweep while it finished): a conflict on a param
        that the other has just logged is not an error."""
        from mlflow.entities import Param
        from mlflow.exceptions import MlflowException

        client = self._client()
        for _attempt in range(3):
            logged = client.get_run(run_id).data.params
            todo = [Param(k, v) for k, v in params.items() if k not in logged]
            try:
                for i in range(0, len(todo), 100):
                    client.log_batch(run_id, params=todo[i : i + 100])
                return
            except MlflowException as exc:
                log.debug("params of run %s: %s; retrying", run_id, exc)
        log.warning("could not log every param of run %s", run_id)

    @staticmethod
    def _overrides(trial: FrozenTrial) -> dict[str, Any]:
        value = trial.user_attrs.get("overrides")
        return dict(value) if isinstance(value, Mapping) else {}

    def _runs(self) -> dict[int, list[Any]]:
        """This study's trial runs by trial number, oldest first."""
        client = self._client()
        out: dict[int, list[Any]] = {}
        token = None
        while True:
            page = client.search_runs(
                [str(self.tracker.experiment_id)],
                filter_string=f"tags.`{STUDY_TAG}` = '{self.study_name}'",
                max_results=1000,
                order_by=["attributes.start_time ASC"],
                page_token=token,
            )
            for r in page:
                number = r.data.tags.get(TRIAL_TAG)
                if number is not None:
                    out.setdefault(int(number), []).append(r)
            token = page.token
            if not token:
                return out

    def reconcile(self, study: optuna.Study) -> dict[str, int]:
        """Make MLflow agree with Optuna for every finished trial (see the module docstring)."""
        fixed = {"finished": 0, "created": 0, "deleted": 0}
        if not self.enabled:
            return fixed
        client = self._client()
        runs = self._runs()
        for trial in study.get_trials(deepcopy=False):
            if not trial.state.is_finished():
                continue
            found = runs.get(trial.number, [])
            for extra in found[1:]:
                log.warning(
                    "trial %d of %s had a second MLflow run %s: deleted",
                    trial.number,
                    self.study_name,
                    extra.info.run_id,
                )
                client.delete_run(extra.info.run_id)
                fixed["deleted"] += 1
            if not found:
                run_id = self._create(trial.number, trial.state.name)
                if trial.state.name == "FAIL":
                    client.set_tag(run_id, FAILURE_TAG, "no run was recorded (worker lost)")
                self._finalize(run_id, trial)
                fixed["created"] += 1
                continue
            run = found[0]
            if run.info.status == "RUNNING" or run.data.tags.get(STATE_TAG) != trial.state.name:
                if trial.state.name == "FAIL" and FAILURE_TAG not in run.data.tags:
                    client.set_tag(run.info.run_id, FAILURE_TAG, "worker lost during the trial")
                self._finalize(run.info.run_id, trial)
                fixed["finished"] += 1
        if any(fixed.values()):
            log.info("MLflow reconciled with study %s: %s", self.study_name, fixed)
        return fixed

    def audit(self, study: optuna.Study) -> list[str]:
        """Disagreements between Optuna and MLflow (empty when every finished trial has
        exactly one run, in the matching state, nested under the study's parent)."""
        if not self.enabled:
            return []
        runs = self._runs()
        problems = []
        for trial in study.get_trials(deepcopy=False):
            found = runs.pop(trial.number, [])
            if not trial.state.is_finished():
                continue
            if len(found) != 1:
                problems.append(f"trial {trial.number} ({trial.state.name}): {len(found)} runs")
                continue
            run = found[0]
            status = "FAILED" if trial.state.name == "FAIL" else "FINISHED"
            if run.info.status != status or run.data.tags.get(STATE_TAG) != trial.state.name:
                problems.append(
                    f"trial {trial.number} ({trial.state.name}): run {run.info.status}, "
                    f"tag {run.data.tags.get(STATE_TAG)}"
                )
            if (
                self.parent_run_id
                and run.data.tags.get("mlflow.parentRunId") != self.parent_run_id
            ):
                problems.append(f"trial {trial.number}: not nested under the study's parent run")
        problems += [f"runs for trial {n}, which is not in the study" for n in runs]
        return problems
