"""Typed params for the NEE case study (sections ``nee_data``, ``nee_models``, ``train_nee``,
``nee_gaps``, ``evaluate_nee``, ``report_nee``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

from pernn.config import expand_variants, from_dict, get_section, load_params
from pernn.errors import ConfigError
from pernn.nn.registry import NeuralModelConfig
from pernn.train import runs
from pernn.train.loop import TrainConfig
from pernn.train.runs import TrainSettings


@dataclass(frozen=True)
class NeeDataConfig:
    site: str
    features: tuple[str, ...]  # model inputs besides NEE_t (raw units; normalised in the model)
    processed_dir: Path = Path("data/processed/flux")
    # other named driver sets a model entry may choose with `features: <name>`
    feature_sets: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def resolve(self, name: str | None) -> tuple[str, ...]:
        """The drivers of feature set ``name`` (None: ``features``, the paper's set)."""
        if name is None:
            return self.features
        if name not in self.feature_sets:
            raise ConfigError(
                f"params.yaml: nee_data.feature_sets has no {name!r}; "
                f"have {sorted(self.feature_sets)}"
            )
        return self.feature_sets[name]


@dataclass(frozen=True)
class NeuralEntry:
    net: NeuralModelConfig
    schedule: str  # key into train_nee.schedules
    kind: Literal["neural"] = "neural"
    description: str = ""
    features: str | None = None  # a set in nee_data.feature_sets (None: nee_data.features)


@dataclass(frozen=True)
class TreeEntry:
    kind: Literal["random_forest", "xgboost"]
    use_nee_t: bool = True  # False: a drivers-only regression, a real gap-filler
    params: dict[str, Any] = field(default_factory=dict)  # passed to the estimator
    description: str = ""
    features: str | None = None  # a set in nee_data.feature_sets (None: nee_data.features)


ModelEntry = NeuralEntry | TreeEntry


@dataclass(frozen=True)
class TrainNeeConfig(TrainSettings):
    """Section ``train_nee``: the shared training keys (:class:`TrainSettings`) plus NEE's."""

    NOT_TUNABLE: ClassVar[tuple[str, ...]] = (*TrainSettings.NOT_TUNABLE, "log_model")

    log_model: bool = True  # log each seed's model to MLflow (signature + input example)

    def train_config(self, schedule: str, section: str = "train_nee") -> TrainConfig:
        return super().train_config(schedule, section)


@dataclass(frozen=True)
class GapsConfig:
    """Artificial gaps in the validation and test periods (see pernn.nee.gaps)."""

    lengths_days: dict[str, float]  # label -> length, e.g. {"1d": 1, "1w": 7, "1m": 30, ...}
    counts: dict[str, int]  # label -> how many gaps of that length in one placement
    replicates: int = 5  # seeded placements per split and length (mean ± sd over them)
    splits: tuple[str, ...] = ("val", "test")  # val: choose fill variants; test: score
    seed: int = 0
    min_observed_fraction: float = 0.3  # of night half-hours in a gap with observed NEE
    max_tries: int = 100000  # candidate starts tried per placement and length


@dataclass(frozen=True)
class EvaluateNeeConfig:
    mmd_variant: Literal["standardised", "authors"] = "standardised"
    kl_variant: Literal["smoothed", "authors"] = "smoothed"
    reference_models: tuple[str, ...] = (
        "persistence",
        "mds",
        "lloyd_taylor",
        "lloyd_taylor_cal",
        "partition_reco",
    )
    anchor_iterations: int = 5  # fixed-point steps for the Reco anchor (see pernn.nee.gaps)
    calibration_days: float = 7.0  # windows before and after a gap (reco_cal, lloyd_taylor*)
    mds: dict[str, float] = field(default_factory=dict)  # overrides of MDS tolerances
    fallback: str = "mds"  # stands in where a filler cannot predict (scoring view `fallback`)
    hidden_in_gaps: tuple[str, ...] = ()  # drivers that fail with NEE (eddy covariance)


def load_models(params: Mapping[str, Any] | None = None) -> dict[str, ModelEntry]:
    """All entries of ``nee_models`` with variants (``base:`` + ``set:``) resolved."""
    params = params or load_params()
    raw = expand_variants(get_section(params, "nee_models"), where="nee_models")
    return {name: build_entry(entry, f"nee_models.{name}") for name, entry in raw.items()}


def build_entry(raw: Mapping[str, Any], where: str) -> ModelEntry:
    """One typed entry of ``nee_models`` (a network or a tree, by ``kind``)."""
    kind = raw.get("kind") if isinstance(raw, Mapping) else None
    if kind == "neural":
        return from_dict(NeuralEntry, raw, where=where)
    if kind in ("random_forest", "xgboost"):
        return from_dict(TreeEntry, raw, where=where)
    raise ConfigError(
        f"params.yaml: {where}: kind must be neural, random_forest or xgboost, got {kind!r}"
    )


def config_tree(params: Mapping[str, Any], model: str) -> dict[str, Any]:
    """What tuning may change for ``model`` (:func:`pernn.train.runs.config_tree` on
    ``nee_models`` and ``train_nee``)."""
    return runs.config_tree(params, "nee_models", "train_nee", model, TrainNeeConfig.NOT_TUNABLE)


def configured(
    params: Mapping[str, Any], model: str, overrides: Mapping[str, Any]
) -> tuple[ModelEntry, TrainNeeConfig]:
    """``model``'s entry and training configuration with ``overrides`` applied."""
    return runs.configured(
        params, "nee_models", "train_nee", TrainNeeConfig, model, overrides, build_entry
    )


def resolved(params: Mapping[str, Any], model: str) -> dict[str, Any]:
    """What ``model``'s stages run with (``params/resolved/nee/<model>.yaml``): its entry,
    the train keys, its phases, the seeds, its drivers and the physics constants."""
    data_cfg = load("nee_data", NeeDataConfig, params)
    entry = build_entry(
        runs.config_tree(params, "nee_models", "train_nee", model)["model"], f"nee_models.{model}"
    )
    return runs.resolved_model(
        params,
        "nee_models",
        "train_nee",
        model,
        TrainNeeConfig.NOT_TUNABLE,
        features=list(data_cfg.resolve(entry.features)),
        physics=model_physics(params, entry),
    )


def model_physics(params: Mapping[str, Any], entry: ModelEntry) -> dict[str, Any]:
    """The entries of the ``physics`` section that ``entry``'s network builds (its block only,
    so that adding a block for another study changes no model's configuration; a tree: none).
    A block the section lacks: the whole section, for build_model's error to list it."""
    if not isinstance(entry, NeuralEntry) or entry.net.physics is None:
        return {}
    section = dict(params.get("physics") or {})
    name = entry.net.physics
    return {name: section[name]} if name in section else section


def load(name: str, cls: type[Any], params: Mapping[str, Any] | None = None) -> Any:
    params = params or load_params()
    return from_dict(cls, get_section(params, name), where=name)
