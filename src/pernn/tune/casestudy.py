"""The small interface a case study implements to be tuned, and the registry of case studies.

A case study says which models it has, which family's search space a model uses, the model's
configuration tree (what overrides apply to), and how to train one configuration and score it
on the **validation** split (:meth:`CaseStudy.objective`). Everything else (studies, storage,
workers, pruning, MLflow runs, the tuned file) is generic.

Worker processes rebuild a case study from its registry name and the params mapping, so the
registry maps names to import paths (``module:Class``).
"""

from __future__ import annotations

import abc
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from pernn.errors import ConfigError
from pernn.tracking import Run, Tracker, TrackingConfig, config_digest
from pernn.train.loop import EpochCallback
from pernn.tune.config import StudyConfig, load_study_config
from pernn.tune.space import Space, resolve_space

CASE_STUDIES: dict[str, str] = {
    "nee": "pernn.tune.nee:NeeCaseStudy",
    "steering": "pernn.tune.steering:SteeringCaseStudy",
    "toy": "pernn.tune.toy:ToyCaseStudy",
}


@dataclass
class TrialContext:
    """What an objective gets besides the overrides.

    ``report(step, value)`` feeds the pruner (it raises ``optuna.TrialPruned`` when the trial
    should stop: let it propagate); ``run`` is the trial's MLflow run (log history there)."""

    report: Callable[[int, float], None]
    run: Run
    seed: int
    number: int


class CaseStudy(abc.ABC):
    """One case study's tuning hooks. Subclasses set ``name`` and implement the methods."""

    name: str = ""

    def __init__(self, params: Mapping[str, Any]) -> None:
        self.params = params
        self.config: StudyConfig = load_study_config(params, self.name)

    # --- to implement -------------------------------------------------------------------
    @abc.abstractmethod
    def models(self) -> tuple[str, ...]:
        """The models one can tune (each gets its own study)."""

    @abc.abstractmethod
    def family(self, model: str) -> str:
        """The key of ``tune_<case>.spaces`` whose space ``model`` uses."""

    @abc.abstractmethod
    def tree(self, model: str) -> dict[str, Any]:
        """The model's configuration tree (plain data) that overrides apply to."""

    @abc.abstractmethod
    def check(self, model: str, overrides: Mapping[str, Any]) -> None:
        """Build the typed configuration with ``overrides`` (ConfigError if invalid)."""

    @abc.abstractmethod
    def data_version(self) -> str:
        """A digest of the training and validation data (part of the study's identity)."""

    def data_source(self) -> str:
        """Where the data come from in words (e.g. the flux site); recorded in the tuned file so
        a configuration tuned on one site is never applied to another."""
        return ""

    @abc.abstractmethod
    def tags(self, model: str) -> dict[str, str]:
        """MLflow tags for the model's runs (case study, model, ablation flags)."""

    @abc.abstractmethod
    def objective(self, model: str, overrides: Mapping[str, Any], ctx: TrialContext) -> float:
        """Train ``model`` with ``overrides`` and return ``config.metric`` on validation."""

    # --- generic ------------------------------------------------------------------------
    def pruning_callback(self, ctx: TrialContext, last_phase: str) -> EpochCallback:
        """An epoch callback that reports the objective of every epoch of ``last_phase`` (the
        phase that optimises it) to the pruner: step = epoch in that phase, so trials with
        different warm-start lengths compare like with like."""
        metric = self.config.metric

        def on_epoch(
            phase: str, epoch: int, global_epoch: int, metrics: Mapping[str, float]
        ) -> None:
            if phase == last_phase and metric in metrics:
                ctx.report(epoch, metrics[metric])

        return on_epoch

    def objective_value(self, model: str, summary: Mapping[str, Any]) -> float:
        """The objective (``config.metric``, a validation metric) from a seed's summary."""
        key = self.config.metric.removeprefix("val/")
        if key not in summary["val"]:
            raise KeyError(
                f"objective {self.config.metric!r} is not a validation metric of {model}; "
                f"have {sorted(summary['val'])}"
            )
        return float(summary["val"][key])

    def space(self, model: str) -> Space:
        family = self.family(model)
        spaces = self.config.spaces
        if family not in spaces:
            raise ConfigError(
                f"params.yaml: tune_{self.name}.spaces has no {family!r} (the family of "
                f"{model!r}); have {sorted(spaces)}"
            )
        space = resolve_space(
            spaces[family], self.tree(model), f"tune_{self.name}.spaces.{family}"
        )
        if not space:
            raise ConfigError(
                f"params.yaml: tune_{self.name}.spaces.{family}: nothing applies to {model!r}"
            )
        return space

    def study_name(self, model: str) -> str:
        """``<case>-<model>-<digest>``: the digest covers the space, the base configuration, the
        data, the objective and the trial seed, so the same setting resumes the same study and
        a changed one starts afresh (the budget ``n_trials`` is not part of it: raising it
        continues the study)."""
        ident = {
            "space": self.space(model).describe(),
            "tree": self.tree(model),
            "data": self.data_version(),
            "metric": self.config.metric,
            "direction": self.config.direction,
            "trial_seed": self.config.trial_seed,
        }
        return f"{self.name}-{model}-{config_digest(ident, length=8)}"

    def tracker(self) -> Tracker:
        """The MLflow tracker of the tuning experiment ``<case>-tune``."""
        from pernn.config import from_dict

        cfg = from_dict(TrackingConfig, self.params.get("tracking") or {}, where="tracking")
        return Tracker(cfg, f"{self.name}-tune")


def load_case_study(name: str, params: Mapping[str, Any]) -> CaseStudy:
    """The case study ``name`` (a registry key, or ``module:Class``) built on ``params``."""
    target = CASE_STUDIES.get(name, name)
    module_name, sep, cls_name = target.partition(":")
    if not sep:
        raise ConfigError(f"unknown case study {name!r}; have {sorted(CASE_STUDIES)}")
    cls = getattr(importlib.import_module(module_name), cls_name)
    if not (isinstance(cls, type) and issubclass(cls, CaseStudy)):
        raise ConfigError(f"{target} is not a pernn.tune.casestudy.CaseStudy")
    return cls(params)
