"""Typed params for the NEE case study (sections ``nee_data``, ``nee_models``, ``train_nee``,
``nee_gaps``, ``evaluate_nee``, ``report_nee``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pernn.config import expand_variants, from_dict, get_section, load_params
from pernn.errors import ConfigError
from pernn.nn.registry import NeuralModelConfig
from pernn.train.loop import PhaseConfig, SchedulerConfig, TrainConfig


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
class TrainNeeConfig:
    models: tuple[str, ...]  # trained and evaluated by `dvc repro` (the stage matrix)
    seeds: tuple[int, ...]
    schedules: dict[str, tuple[PhaseConfig, ...]]
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    loss_scale: Literal["standard", "raw"] = "standard"
    grad_clip: float | None = None
    scheduler: SchedulerConfig | None = None
    threads: int = 1
    log_model: bool = True  # log each seed's model to MLflow (signature + input example)
    use_tuned: bool = True  # apply the tune stage's best configuration (when it found one)

    def train_config(self, schedule: str) -> TrainConfig:
        if schedule not in self.schedules:
            raise ConfigError(
                f"params.yaml: train_nee.schedules has no {schedule!r}; "
                f"have {sorted(self.schedules)}"
            )
        return TrainConfig(
            phases=self.schedules[schedule],
            batch_size=self.batch_size,
            lr=self.lr,
            weight_decay=self.weight_decay,
            loss_scale=self.loss_scale,
            grad_clip=self.grad_clip,
            scheduler=self.scheduler,
            threads=self.threads,
        )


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
    out: dict[str, ModelEntry] = {}
    for name, entry in raw.items():
        kind = entry.get("kind") if isinstance(entry, Mapping) else None
        if kind == "neural":
            out[name] = from_dict(NeuralEntry, entry, where=f"nee_models.{name}")
        elif kind in ("random_forest", "xgboost"):
            out[name] = from_dict(TreeEntry, entry, where=f"nee_models.{name}")
        else:
            raise ConfigError(
                f"params.yaml: nee_models.{name}: kind must be neural, random_forest or xgboost,"
                f" got {kind!r}"
            )
    return out


# Keys of train_nee that are not one model's training configuration (never tuned).
_NOT_TUNABLE = ("models", "seeds", "schedules", "use_tuned", "log_model")


def config_tree(params: Mapping[str, Any], model: str) -> dict[str, Any]:
    """What tuning may change for ``model``, as plain data with three roots: ``model`` (its
    resolved nee_models entry), ``train`` (train_nee settings such as ``lr``, ``batch_size``)
    and ``phase`` (its schedule's phases by name; networks only)."""
    raw = expand_variants(get_section(params, "nee_models"), where="nee_models")
    if model not in raw:
        raise ConfigError(f"params.yaml: nee_models has no {model!r}; have {sorted(raw)}")
    entry = raw[model]
    train = get_section(params, "train_nee")
    tree: dict[str, Any] = {
        "model": entry,
        "train": {k: v for k, v in train.items() if k not in _NOT_TUNABLE},
        "phase": {},
    }
    if entry.get("kind") == "neural":
        schedule = entry.get("schedule")
        phases = (train.get("schedules") or {}).get(schedule)
        if phases is None:
            raise ConfigError(f"params.yaml: train_nee.schedules has no {schedule!r} ({model})")
        tree["phase"] = {str(ph["name"]): ph for ph in phases}
    return tree


def configured(
    params: Mapping[str, Any], model: str, overrides: Mapping[str, Any]
) -> tuple[ModelEntry, TrainNeeConfig]:
    """``model``'s entry and training configuration with ``overrides`` (dotted keys of
    :func:`config_tree`, e.g. from the tuned file) applied."""
    from pernn.tune.overrides import apply_overrides

    tree = apply_overrides(config_tree(params, model), overrides)
    entry_raw = tree["model"]
    where = f"nee_models.{model} (tuned)"
    entry: ModelEntry
    if entry_raw.get("kind") == "neural":
        entry = from_dict(NeuralEntry, entry_raw, where=where)
    else:
        entry = from_dict(TreeEntry, entry_raw, where=where)
    train = dict(get_section(params, "train_nee"))
    train.update(tree["train"])
    if isinstance(entry, NeuralEntry):
        train["schedules"] = {**train["schedules"], entry.schedule: list(tree["phase"].values())}
    return entry, from_dict(TrainNeeConfig, train, where="train_nee (tuned)")


def load(name: str, cls: type[Any], params: Mapping[str, Any] | None = None) -> Any:
    params = params or load_params()
    return from_dict(cls, get_section(params, name), where=name)
