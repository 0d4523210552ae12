"""Typed params of the steering case study: one section per stage (``ingest_torcs``,
``validate_torcs``, ``clean_torcs``, ``split_steering``, ``train_steering``,
``evaluate_steering``, ``report_steering``) plus the shared ``steering_models``,
``steering_physics``, ``steering_metrics`` and ``steering_data``. Built strictly by
:func:`pernn.config.from_dict`: an unknown key is an error naming it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

from pernn.config import expand_variants, from_dict, get_section, load_params
from pernn.nn.registry import NeuralModelConfig
from pernn.train import runs
from pernn.train.loop import TrainConfig
from pernn.train.runs import TrainSettings

SourceFormat = Literal["scr_csv", "bridge"]


@dataclass(frozen=True)
class SourceConfig:
    """A folder of raw logs laid out ``<scenario>/<track>/episode-<k>.<csv|parquet>``:
    ``scr_csv`` = SCR-style CSVs (the authors' 79 columns, exact headers; an optional
    ``manifest.csv`` from collect_torcs adds the steering-noise level), ``bridge`` = the
    bridge's own tick logs (:func:`pernn.steering.ingest.write_bridge_log`).

    Logs of other groups (``scr_csv`` only, see :mod:`pernn.steering.ingest`): ``columns``
    maps canonical names to the file's columns (``{speedX: speed}``; unmapped columns are
    looked up by the authors' or the canonical name, those not found are recorded as absent),
    or lists one canonical name (or group, or null) per field of a header-less file;
    ``scenario`` / ``track`` / ``category`` name what the folder layout does not."""

    path: Path
    format: SourceFormat = "scr_csv"
    columns: dict[str, str] | tuple[str | None, ...] | None = None  # None: the authors' 79
    scenario: str | None = None  # every file's scenario: no <scenario>/ folder level
    track: str | None = None  # every file's track: no <track>/ folder level
    category: str | None = None  # road | dirt | oval of every file (else manifest / TORCS)


@dataclass(frozen=True)
class IngestConfig:
    sources: tuple[SourceConfig, ...]
    workers: int = 2  # files read in parallel (pyarrow releases the GIL)


@dataclass(frozen=True)
class ValidateConfig:
    scenarios: tuple[str, ...] = ("D1", "D2")  # scenario ids the table may contain
    tick_s: tuple[float, float] = (0.015, 0.03)  # a robot tick is 20-22 ms of race time
    min_regular_fraction: float = 0.99  # warning below this share of regular ticks
    range_critical_fraction: float = 0.001  # more values than this out of range: critical
    max_speed_kmh: float = 400.0
    max_rpm: float = 20000.0  # SCR rpm = engine rad/s x 10
    n_examples: int = 5


@dataclass(frozen=True)
class CleanConfig:
    start_transient_s: float = 1.0  # drop ticks before this race time (held grid + launch)
    offtrack_trackpos: float = 1.0  # |trackPos| above this, or finders at -1: off the track
    min_speed_kmh: float = 5.0  # stuck or reversing: speedX below this (after the start)
    max_abs_angle_rad: float = 1.5707963  # facing more than 90 deg away from the track axis
    damage_points: float = 50.0  # drop the rest of an episode once damage exceeds this


@dataclass(frozen=True)
class SplitConfig:
    """Splits by track (never by row), the feature set and the label definition."""

    features: tuple[str, ...]  # sensor groups or canonical columns (columns.expand_features)
    test_categories: tuple[str, ...]  # every track of these categories is a test track
    test_tracks: tuple[str, ...]  # ... and these
    val_tracks: tuple[str, ...]
    train_sets: dict[str, tuple[str, ...] | Literal["all"]]  # "all" = every other track
    label_tie_m: float = 1e-6  # finders within this of the maximum count as the maximum
    categories: dict[str, str] = field(default_factory=dict)  # the paper's A, B, C (features)


@dataclass(frozen=True)
class PurePursuitConfig:
    """``delta = atan(2 L sin(theta) / l)``; ``wheelbase_m`` / ``steer_lock_rad`` ``auto`` =
    read from the TORCS car definition of ``torcs.car`` (:mod:`pernn.steering.car`)."""

    kind: Literal["pure_pursuit"] = "pure_pursuit"
    wheelbase_m: float | Literal["auto"] = "auto"
    steer_lock_rad: float | Literal["auto"] = "auto"
    sign: float = -1.0  # finders are + clockwise (right), a + command steers left
    saturation: Literal["clip", "tanh", "none"] = "clip"
    min_lookahead_m: float = 1.0


@dataclass(frozen=True)
class SteeringEntry:
    """One model of ``steering_models``."""

    net: NeuralModelConfig
    schedule: str  # key into train_steering.schedules
    train_set: str  # key into split_steering.train_sets
    kind: Literal["neural"] = "neural"
    description: str = ""


Phase2Data = Literal["d2", "d1+d2"]


@dataclass(frozen=True)
class TrainSteeringConfig(TrainSettings):
    """Section ``train_steering``: the shared training keys (:class:`TrainSettings`) plus the
    steering ones."""

    NOT_TUNABLE: ClassVar[tuple[str, ...]] = (*TrainSettings.NOT_TUNABLE, "export_numpy")

    batch_size: int = 512
    threads: int = 2
    zero_init_residual: bool = True  # residual output layer starts at 0: PERNN = PENN at start
    phase2_data: Phase2Data = "d1+d2"  # rows of the steering loss: D2 only, or D1 and D2
    stride: int = 1  # every stride-th tick of each training / validation episode
    export_numpy: bool = True  # also write policy.npz (the live evaluation's fast policy)

    def train_config(self, schedule: str, section: str = "train_steering") -> TrainConfig:
        return super().train_config(schedule, section)


@dataclass(frozen=True)
class SteeringDataConfig:
    """Where the split_steering outputs are, for the code that finds them through params (the
    tune stage's trials, in worker processes too); the train and evaluate stages get the same
    paths on their command lines."""

    processed_dir: Path = Path("data/processed/steering")  # train/val/test.parquet
    split_report: Path = Path("metrics/steering/data/split.json")  # tracks of each train set


@dataclass(frozen=True)
class ControllerConfig:
    """The one speed controller and gear logic every driver shares (only steering differs):
    a PI controller on speedX towards ``clip(kmh_per_m * front, min_kmh, max_kmh)``, ``front``
    the longest of the finders at ``front_finders_deg``; gears from speed thresholds."""

    min_kmh: float = 40.0
    max_kmh: float = 130.0
    kmh_per_m: float = 1.0
    front_finders_deg: tuple[float, ...] = (-10.0, 0.0, 10.0)
    kp: float = 0.1  # accel (brake when negative) per km/h of speed error
    ki: float = 0.02  # per km/h s of integrated error
    integral_limit: float = 50.0  # km/h s (anti-windup)
    upshift_kmh: tuple[float, ...] = (50.0, 80.0, 110.0, 140.0, 170.0)  # gear g -> g + 1
    downshift_margin_kmh: float = 10.0  # shift down this far below the upshift speed


@dataclass(frozen=True)
class LiveScenarioConfig:
    """A live-evaluation scenario (laps follow from the distance cap)."""

    opponents: tuple[int, int] = (0, 0)
    opponent_module: str = "berniw"
    opponent_indices: tuple[int, ...] = ()


@dataclass(frozen=True)
class EvaluateConfig:
    scenarios: dict[str, LiveScenarioConfig]
    max_distance_m: float = 3000.0  # an episode ends here at the latest ...
    max_time_s: float = 400.0  # ... or after this much race time
    traffic_seed: int = 0  # every driver meets the same traffic on a track
    workers: int = 2  # simulators in parallel (one core each)
    backend: Literal["numpy", "torch"] = "numpy"  # policy inference per tick
    test_stride: int = 1  # every k-th held-out test row for the offline MAE
    keep_traces: bool = True  # per-tick steering traces of every live episode (parquet)
    controller: ControllerConfig = field(default_factory=ControllerConfig)


@dataclass(frozen=True)
class MetricsConfig:
    """Definitions shared by the feature, evaluation and report stages (docs/steering.md)."""

    tick_s: float = 0.02  # nominal robot tick; jerk uses the measured mean tick (see metrics)
    jerk_dt: Literal["measured", "nominal"] = "measured"
    offtrack_trackpos: float = 1.0  # "left the track": |trackPos| above this
    entropy_step_ticks: int = 7  # steering entropy on every 7th tick (~0.15 s, Nakayama 1999)
    entropy_alpha_quantile: float = 0.9  # alpha = this quantile of the expert's |error|


@dataclass(frozen=True)
class ReportSteeringConfig:
    intermediate_models: tuple[str, ...] = ("penn", "pernn")
    trace_track: str = "dirt-3"
    trace_seed: int = 0
    display: dict[str, str] = field(default_factory=dict)


def load_models(params: Mapping[str, Any] | None = None) -> dict[str, SteeringEntry]:
    """Every entry of ``steering_models`` with its variants resolved."""
    params = params or load_params()
    raw = expand_variants(get_section(params, "steering_models"), where="steering_models")
    return {name: build_entry(entry, f"steering_models.{name}") for name, entry in raw.items()}


def build_entry(raw: Mapping[str, Any], where: str) -> SteeringEntry:
    return from_dict(SteeringEntry, raw, where=where)


def config_tree(params: Mapping[str, Any], model: str) -> dict[str, Any]:
    """What tuning may change for ``model`` (:func:`pernn.train.runs.config_tree` on
    ``steering_models`` and ``train_steering``)."""
    return runs.config_tree(
        params, "steering_models", "train_steering", model, TrainSteeringConfig.NOT_TUNABLE
    )


def configured(
    params: Mapping[str, Any], model: str, overrides: Mapping[str, Any]
) -> tuple[SteeringEntry, TrainSteeringConfig]:
    """``model``'s entry and training configuration with ``overrides`` applied."""
    return runs.configured(
        params,
        "steering_models",
        "train_steering",
        TrainSteeringConfig,
        model,
        overrides,
        build_entry,
    )


def resolved(params: Mapping[str, Any], model: str) -> dict[str, Any]:
    """What ``model``'s stages run with (``params/resolved/steering/<model>.yaml``): its
    entry, the train keys, its phases, the seeds, the feature set, the physics constants (the
    car's are read from ``torcs.car`` when ``auto``)."""
    split = get_section(params, "split_steering")
    return runs.resolved_model(
        params,
        "steering_models",
        "train_steering",
        model,
        TrainSteeringConfig.NOT_TUNABLE,
        features=list(split["features"]),
        physics=dict(get_section(params, "steering_physics")),
        car=get_section(params, "torcs.car"),
    )


def load_data_config(params: Mapping[str, Any]) -> SteeringDataConfig:
    """Section ``steering_data`` (the defaults when absent)."""
    raw = params.get("steering_data") or {}
    return from_dict(SteeringDataConfig, raw, where="steering_data")


def load(name: str, cls: type[Any], params: Mapping[str, Any] | None = None) -> Any:
    params = params or load_params()
    return from_dict(cls, get_section(params, name), where=name)


def physics_section(params: Mapping[str, Any]) -> dict[str, PurePursuitConfig]:
    raw = get_section(params, "steering_physics")
    return {
        k: from_dict(PurePursuitConfig, v, where=f"steering_physics.{k}") for k, v in raw.items()
    }
