"""MLflow as a side channel: runs, tags, params, per-epoch metrics and artifacts.

Nothing in the pipeline reads MLflow back; DVC outputs are the source of truth and MLflow is
where people compare runs. Layout: one experiment per case study (``nee``, ``steering``), one
*parent* run per model variant and configuration, one *nested* run per seed. Tags carry what a
user filters by: ``case_study``, ``model``, ablation flags (``physics``, ``physics_mode``,
``residual``, ``layer``), ``seed``, ``tuned`` (with ``tune_study``, ``tune_trial``),
``git_commit``, ``data_version``, ``dvc_stage``. Tuning trials: :mod:`pernn.tune.runs`;
the whole layout: docs/tracking.md.

Set ``tracking.enabled: false`` in params.yaml (or ``PERNN_TRACKING=0``) to switch it off; the
tracking URI defaults to ``sqlite:///mlflow.db`` at the repository root (``$MLFLOW_TRACKING_URI``
overrides it, e.g. for a server).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import subprocess
import time
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pernn.config import PROJECT_ROOT, flatten

log = logging.getLogger(__name__)

PARENT_TAG = "pernn.role"
GROUP_TAG = "pernn.group"


@dataclass(frozen=True)
class TrackingConfig:
    uri: str = "sqlite:///mlflow.db"
    enabled: bool = True


def resolve_uri(uri: str) -> str:
    """``sqlite:///relative.db`` is taken relative to the repository root, so stages, tests
    started elsewhere and the UI all see one store; ``$MLFLOW_TRACKING_URI`` wins."""
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    prefix = "sqlite:///"
    if uri.startswith(prefix) and not uri.startswith(prefix + "/"):
        return prefix + str((PROJECT_ROOT / uri[len(prefix) :]).resolve())
    return uri


# Files the pipeline itself writes and git tracks (DVC outputs with ``cache: false``, the lock,
# DVC's .gitignore entries): a run changes them, so they do not make the code ``-dirty``.
PIPELINE_OUTPUTS = ("dvc.lock", "metrics/", "reports/", "params/tuned_", "params/resolved/")


def _is_pipeline_output(path: str) -> bool:
    return path.startswith(PIPELINE_OUTPUTS) or path.endswith(".gitignore")


def git_commit(root: Path = PROJECT_ROOT) -> str:
    """Current commit, with ``-dirty`` when tracked files other than the pipeline's own outputs
    (:data:`PIPELINE_OUTPUTS`) have uncommitted changes (a code or params change), or
    ``unknown`` outside a git checkout."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        changed = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "-z"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    paths = [entry[3:] for entry in changed.split("\0") if len(entry) > 3]
    dirty = any(not _is_pipeline_output(p) for p in paths)
    return f"{sha}-dirty" if dirty else sha


def file_digest(*paths: str | Path, length: int = 12) -> str:
    """Short content hash of input files: the ``data_version`` tag (same data, same tag)."""
    h = hashlib.md5(usedforsecurity=False)
    for p in paths:
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()[:length]


def config_digest(obj: Any, length: int = 10) -> str:
    text = json.dumps(obj, sort_keys=True, default=str)
    return hashlib.sha1(text.encode(), usedforsecurity=False).hexdigest()[:length]


def _clean_params(params: Mapping[str, Any]) -> dict[str, str]:
    flat = flatten(params)
    # MLflow caps a param value at 6000 characters
    return {
        k: (json.dumps(v) if isinstance(v, list | dict) else str(v))[:6000]
        for k, v in flat.items()
    }


class Run:
    """A started MLflow run (or a no-op stand-in when tracking is off)."""

    def __init__(self, run_id: str | None) -> None:
        self.run_id = run_id

    @property
    def active(self) -> bool:
        return self.run_id is not None

    def log_params(self, params: Mapping[str, Any]) -> None:
        if not self.active:
            return
        import mlflow

        items = _clean_params(params)
        keys = list(items)
        for i in range(0, len(keys), 100):  # MLflow's batch limit
            mlflow.log_params({k: items[k] for k in keys[i : i + 100]}, run_id=self.run_id)

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        if not self.active:
            return
        import math

        import mlflow

        clean = {k: float(v) for k, v in metrics.items() if v is not None and math.isfinite(v)}
        if clean:
            mlflow.log_metrics(clean, step=step, run_id=self.run_id)

    def log_history(self, history: list[dict[str, Any]], step_key: str = "global_epoch") -> None:
        """Per-epoch metrics of a whole training in a few batched calls (one call per epoch
        would cost seconds on a sqlite store)."""
        if not self.active or not history:
            return
        import math
        import time

        import mlflow
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        entries = [
            Metric(key, float(value), now, int(row[step_key]))
            for row in history
            for key, value in row.items()
            if "/" in key or key == "lr"
            if isinstance(value, int | float) and math.isfinite(value)
        ]
        client = mlflow.MlflowClient()
        for i in range(0, len(entries), 1000):  # MLflow's batch limit
            client.log_batch(str(self.run_id), metrics=entries[i : i + 1000])

    def set_tags(self, tags: Mapping[str, Any]) -> None:
        if not self.active:
            return
        import mlflow

        client = mlflow.MlflowClient()
        for k, v in tags.items():
            client.set_tag(str(self.run_id), k, str(v))

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        if not self.active:
            return
        import mlflow

        mlflow.log_artifact(str(path), artifact_path=artifact_path, run_id=self.run_id)

    def log_dataset(
        self, name: str, source: str | Path, digest: str, context: str = "training"
    ) -> None:
        """Record the run's input data as an MLflow dataset (the runs table's Dataset column):
        ``source`` the data's path, ``digest`` its DVC data version."""
        if not self.active:
            return
        import mlflow
        from mlflow.data.dataset_source_registry import resolve_dataset_source
        from mlflow.data.meta_dataset import MetaDataset
        from mlflow.entities import DatasetInput, InputTag

        with warnings.catch_warnings():  # MLflow registers its local source twice
            warnings.filterwarnings("ignore", message=".*interpreted in multiple ways.*")
            src = resolve_dataset_source(str(Path(source).resolve()))
        dataset = MetaDataset(source=src, name=name, digest=digest)  # type: ignore[abstract]
        entity = DatasetInput(
            dataset._to_mlflow_entity(), tags=[InputTag("mlflow.data.context", context)]
        )
        client = mlflow.MlflowClient()
        for attempt in range(3):
            try:
                client.log_inputs(str(self.run_id), datasets=[entity])
                return
            except mlflow.exceptions.MlflowException as exc:
                # seeds trained in parallel processes log the same dataset at once: the store
                # finds it missing in both and the second insert fails; the retry finds it
                race = "UNIQUE constraint" in str(exc) or "duplicate key" in str(exc)
                if not race or attempt == 2:
                    raise
                time.sleep(0.2 * (attempt + 1))

    def log_dict(self, obj: Any, name: str) -> None:
        if not self.active:
            return
        import mlflow

        mlflow.log_dict(obj, name, run_id=self.run_id)


EXPERIMENT_KIND_TAG = "mlflow.experimentKind"  # read by the MLflow 3 UI
EXPERIMENT_KIND = "custom_model_development"


class Tracker:
    """Starts runs in one experiment; finds or creates the parent run of a model variant."""

    def __init__(self, cfg: TrackingConfig, experiment: str) -> None:
        self.enabled = cfg.enabled and os.environ.get("PERNN_TRACKING", "1") != "0"
        self.experiment = experiment
        self.uri = resolve_uri(cfg.uri)
        self._experiment_id: str | None = None
        if self.enabled:
            import mlflow

            self._use_store()
            exp = mlflow.set_experiment(experiment)
            self._experiment_id = exp.experiment_id
            if exp.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:
                # open in MLflow 3's model-training view, not its GenAI "first trace" page
                mlflow.MlflowClient().set_experiment_tag(
                    exp.experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND
                )

    def _use_store(self) -> None:
        """Make this tracker's store MLflow's current one in this process."""
        import mlflow

        warnings.filterwarnings("ignore", message=".*noload.*")
        # mlflow.set_tracking_uri also exports $MLFLOW_TRACKING_URI, which resolve_uri gives
        # precedence: put back what the user had, or every later Tracker in this process
        # (a second stage or test with its own tracking.uri) would log to this store
        user_uri = os.environ.get("MLFLOW_TRACKING_URI")
        mlflow.set_tracking_uri(self.uri)
        if user_uri is None:
            os.environ.pop("MLFLOW_TRACKING_URI", None)
        else:
            os.environ["MLFLOW_TRACKING_URI"] = user_uri

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickled in a worker process (parallel seeds): log to the same store there."""
        self.__dict__.update(state)
        if self.enabled:
            self._use_store()

    @property
    def experiment_id(self) -> str | None:
        """The MLflow experiment's id (None when tracking is off)."""
        return self._experiment_id

    def parent(
        self,
        name: str,
        group: str,
        tags: Mapping[str, Any],
        params: Mapping[str, Any] | None = None,
    ) -> Run:
        """The parent run tagged ``group`` (created on first use with ``params``, the model's
        configuration; reused by later seeds and reruns of the same configuration)."""
        if not self.enabled:
            return Run(None)
        import mlflow

        client = mlflow.MlflowClient()
        found = client.search_runs(
            [str(self._experiment_id)],
            filter_string=f"tags.`{PARENT_TAG}` = 'parent' and tags.`{GROUP_TAG}` = '{group}'",
            max_results=1,
            order_by=["attributes.start_time DESC"],
        )
        if found:
            return Run(found[0].info.run_id)
        run = client.create_run(
            str(self._experiment_id),
            run_name=name,
            tags={PARENT_TAG: "parent", GROUP_TAG: group, **{k: str(v) for k, v in tags.items()}},
        )
        parent = Run(run.info.run_id)
        if params:
            parent.log_params(params)
        client.set_terminated(run.info.run_id, "FINISHED")
        return parent

    @contextlib.contextmanager
    def run(self, name: str, tags: Mapping[str, Any], parent: Run | None = None) -> Iterator[Run]:
        """A run (nested under ``parent`` if given) that ends FINISHED, or FAILED on error."""
        if not self.enabled:
            yield Run(None)
            return
        import mlflow

        client = mlflow.MlflowClient()
        all_tags = {k: str(v) for k, v in tags.items()}
        if parent is not None and parent.run_id is not None:
            all_tags["mlflow.parentRunId"] = parent.run_id
        created = client.create_run(str(self._experiment_id), run_name=name, tags=all_tags)
        run_id = created.info.run_id
        try:
            yield Run(run_id)
        except BaseException:
            client.set_terminated(run_id, "FAILED")
            raise
        client.set_terminated(run_id, "FINISHED")

    def log_model(
        self,
        run: Run,
        model: Any,
        input_example: Any,
        name: str = "model",
    ) -> None:
        """Log a torch model with signature and input example (torch.export format)."""
        if not run.active:
            return
        import mlflow
        import mlflow.pytorch

        with mlflow.start_run(run_id=run.run_id, nested=True):
            mlflow.pytorch.log_model(
                model,
                name=name,
                input_example=input_example,
                pip_requirements=["torch==2.13.0"],
            )
