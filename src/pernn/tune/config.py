"""The tuning params: ``tune:`` says *how* studies run (storage, workers, heartbeats; not a DVC
dependency: changing it never changes a result) and ``tune_<case>:`` says *what* is searched
(budget, spaces per model family, objective, sampler, pruner)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from pernn.config import PROJECT_ROOT, from_dict
from pernn.errors import ConfigError

STORAGE_ENV = "PERNN_OPTUNA_STORAGE"


@dataclass(frozen=True)
class ParamSpec:
    """One hyper-parameter. ``targets`` are dotted keys of the model's configuration tree that
    all receive its value (``model.…``, ``train.…``, ``phase.<phase name>.…``).

    - ``float`` / ``int``: ``low``..``high`` (``log`` scale, optional ``step``)
    - ``categorical``: one of ``choices`` (numbers, strings, booleans)
    - ``layers``: ``d`` hidden layers of widths ``w, w*shrink, w*shrink^2, ...`` (rounded)
      with ``w`` in ``width`` (log scale) and ``d`` in ``depth`` (``0``: no hidden layer, a
      linear block); Optuna sees two parameters, ``<name>.width`` and ``<name>.depth``
    """

    type: Literal["float", "int", "categorical", "layers"]
    targets: tuple[str, ...]
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: tuple[Any, ...] = ()
    width: tuple[int, int] | None = None
    depth: tuple[int, int] | None = None
    shrink: float = 1.0  # layers: each layer this times the previous one's width
    optional: bool = False  # a model whose configuration lacks a target skips this parameter

    def __post_init__(self) -> None:
        if not self.targets:
            raise ConfigError("a search-space parameter needs at least one target")
        if self.type in ("float", "int"):
            if self.low is None or self.high is None or self.low > self.high:
                raise ConfigError(f"a {self.type} parameter needs low <= high")
            if self.log and self.low <= 0:
                raise ConfigError("a log-scale parameter needs low > 0")
        elif self.type == "categorical":
            if not self.choices:
                raise ConfigError("a categorical parameter needs choices")
            bad = [c for c in self.choices if not isinstance(c, bool | int | float | str)]
            if bad:
                raise ConfigError(f"categorical choices must be numbers or strings, got {bad}")
        elif self.type == "layers":
            if self.width is None or self.depth is None:
                raise ConfigError(
                    "a layers parameter needs width: [min, max] and depth: [min, max]"
                )
            if not (0 < self.width[0] <= self.width[1] and 0 <= self.depth[0] <= self.depth[1]):
                raise ConfigError(
                    "layers: width range positive, depth range >= 0 (0: no hidden layer), "
                    "min <= max"
                )
            if not 0 < self.shrink <= 1:
                raise ConfigError("layers: shrink must be in (0, 1]")


@dataclass(frozen=True)
class SamplerConfig:
    kind: Literal["tpe", "random"] = "tpe"
    n_startup_trials: int = 10  # TPE: random trials before the model-based search
    multivariate: bool = True  # TPE: model parameter interactions


@dataclass(frozen=True)
class PrunerConfig:
    """Stops trials early from their per-epoch validation reports (never on test data)."""

    kind: Literal["median", "percentile", "successive_halving", "none"] = "median"
    n_startup_trials: int = 5  # no pruning before this many trials finished
    n_warmup_steps: int = 10  # nor before this many epochs of a trial's final phase
    interval_steps: int = 1
    percentile: float = 50.0  # `percentile`: prune below this percentile of other trials


@dataclass(frozen=True)
class StudyConfig:
    """Section ``tune_<case>``: what a case study's studies search (one study per model)."""

    n_trials: int  # finished (complete + pruned) trials per model; 0 = no tuning (a no-op)
    spaces: dict[str, dict[str, ParamSpec]]  # model family -> parameter name -> spec
    metric: str = "val/loss"  # validation metric the objective returns
    direction: Literal["minimize", "maximize"] = "minimize"
    seed: int = 0  # sampler seed (worker k of a study draws from a seed derived from it)
    trial_seed: int = 0  # training seed inside every trial
    timeout_s: float | None = None  # per study, wall clock; null: until n_trials are done
    enqueue_default: bool = True  # trial 0 is the params.yaml configuration
    max_consecutive_failures: int = 5  # a worker stops after this many failed trials in a row
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    pruner: PrunerConfig = field(default_factory=PrunerConfig)

    def __post_init__(self) -> None:
        if self.n_trials < 0:
            raise ConfigError("n_trials must be >= 0")
        if not self.metric.startswith("val/"):
            raise ConfigError(
                f"the objective must be a validation metric (val/...), not {self.metric!r}"
            )


@dataclass(frozen=True)
class ExecutionConfig:
    """Section ``tune``: how studies run. Not a DVC dependency of the tune stages."""

    storage: str = "sqlite:///optuna.db"  # relative sqlite paths: from the repository root
    workers: int = 1  # worker processes per study on this machine
    heartbeat_s: int = 10  # a running trial's worker records a heartbeat this often ...
    grace_s: int = 60  # ... and a trial silent for longer is failed by any other worker
    max_retry: int = 1  # a lost trial's parameters are queued again this many times
    poll_s: float = 1.0  # a worker waiting for others' last trials checks this often

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ConfigError("tune.workers must be >= 1")
        if self.heartbeat_s < 1 or self.grace_s <= self.heartbeat_s:
            raise ConfigError("tune: need heartbeat_s >= 1 and grace_s > heartbeat_s")


def load_study_config(params: Mapping[str, Any], case_study: str) -> StudyConfig:
    section = f"tune_{case_study}"
    if section not in params:
        raise ConfigError(f"params.yaml: missing section '{section}' (search spaces, budget)")
    return from_dict(StudyConfig, params[section], where=section)


def load_execution_config(params: Mapping[str, Any]) -> ExecutionConfig:
    return from_dict(ExecutionConfig, params.get("tune") or {}, where="tune")


def resolve_storage(url: str | None, cfg: ExecutionConfig) -> str:
    """The study storage: ``url`` (the CLI's ``--storage``), else ``$PERNN_OPTUNA_STORAGE``,
    else ``tune.storage``. A relative sqlite path is taken from the repository root, so the
    stages, the CLI and tests started elsewhere share one ``optuna.db``.

    >>> resolve_storage("postgresql://u@127.0.0.1/optuna", ExecutionConfig())
    'postgresql+psycopg2://u@127.0.0.1/optuna'
    """
    url = url or os.environ.get(STORAGE_ENV) or cfg.storage
    prefix = "sqlite:///"
    if url.startswith(prefix) and not url.startswith(prefix + "/"):
        return prefix + str((PROJECT_ROOT / url[len(prefix) :]).resolve())
    if url.startswith("postgresql://"):
        return "postgresql+psycopg2://" + url[len("postgresql://") :]
    return url


def redact(url: str) -> str:
    """A storage URL without its password, for logs and tags.

    >>> redact("postgresql+psycopg2://me:secret@db:5432/optuna")
    'postgresql+psycopg2://me:***@db:5432/optuna'
    """
    scheme, sep, rest = url.partition("://")
    creds, at, host = rest.rpartition("@")
    if not at or ":" not in creds:
        return url
    user = creds.split(":", 1)[0]
    return f"{scheme}{sep}{user}:***@{host}"
