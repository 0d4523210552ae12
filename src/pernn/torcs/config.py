"""Typed configuration for the TORCS simulator (params ``torcs:``) and the collection stage
(params ``collect_torcs:``), built strictly from params.yaml by
:func:`pernn.config.load_section`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pernn.config import load_section, params_path
from pernn.errors import ConfigError

SCR_TRACK_ANGLES_DEG: tuple[float, ...] = tuple(float(a) for a in range(-90, 91, 10))
"""The paper's (and SCR's uniform) range-finder layout: -90 (left) .. +90 (right) every 10 deg."""


@dataclass(frozen=True)
class SystemPaths:
    """Where Debian's ``torcs`` package installs the simulator (read only)."""

    torcs_bin: Path = Path("/usr/lib/x86_64-linux-gnu/torcs/torcs-bin")
    lib_dir: Path = Path("/usr/lib/x86_64-linux-gnu/torcs")
    data_dir: Path = Path("/usr/share/games/torcs")


@dataclass(frozen=True)
class SensorConfig:
    """SCR range finders: angles in degrees, positive = clockwise (right), index 0 leftmost."""

    track_angles_deg: tuple[float, ...] = SCR_TRACK_ANGLES_DEG
    range_m: float = 200.0

    def __post_init__(self) -> None:
        if len(self.track_angles_deg) != 19:
            raise ConfigError(
                f"params.yaml: torcs.sensors.track_angles_deg: need 19 angles (SCR layout), "
                f"got {len(self.track_angles_deg)}"
            )
        if any(abs(a) > 180 for a in self.track_angles_deg):
            raise ConfigError("params.yaml: torcs.sensors.track_angles_deg: angles in [-180, 180]")


@dataclass(frozen=True)
class TerminationConfig:
    """When the bridge robot ends an episode (checked every tick once the race has started)."""

    offtrack_trackpos: float = 1.0  # |trackPos| above this is off the main track
    offtrack_ticks: int = 1  # ... for this many consecutive ticks ends the episode: "left track"
    max_damage: float = 5000.0  # damage above this ends the episode: "damaged"
    stuck_seconds: float = 20.0  # < 1 m of progress in this much simulated time: "stuck" (0 = off)


@dataclass(frozen=True)
class TimeoutConfig:
    """Wall-clock limits; a simulator that exceeds them is killed with its process group."""

    startup_s: float = 30.0  # launch -> first observation (track loading, robot set-up)
    tick_s: float = 10.0  # longest silence between two observations (bridge mode)
    episode_s: float = 900.0  # whole episode, any mode
    controller_s: float = 10.0  # the robot waits this long for an action, then ends the race


@dataclass(frozen=True)
class GridConfig:
    """Starting grid: single file (rows = 1) with a same-lane gap that never spawns cars inside
    each other (>= 6 m crashes or hangs TORCS, see docs/torcs.md); the five tracks that define
    their own grid (alpine-1, corkscrew, e-track-2, spring, wheel-2) override it."""

    distance_to_start_m: float = 100.0
    spacing_m: float = 50.0

    def __post_init__(self) -> None:
        if self.distance_to_start_m < 5.0:
            raise ConfigError("params.yaml: torcs.grid.distance_to_start_m must be >= 5 m")
        if self.spacing_m < 10.0:
            raise ConfigError("params.yaml: torcs.grid.spacing_m must be >= 10 m")


@dataclass(frozen=True)
class ExpertConfig:
    """The stock robot hosted (and recorded) by the bridge robot."""

    module: str = "berniw"
    index: int = 3  # berniw 3 drives car1-trb1, damage-free on 34/38 tracks


@dataclass(frozen=True)
class TorcsConfig:
    """Params section ``torcs:``: everything shared by every use of the simulator."""

    local_dir: Path = Path(".torcs")  # project-local install (gitignored), relative to the repo
    system: SystemPaths = field(default_factory=SystemPaths)
    car: str = "car1-trb1"  # the car of the bridge robot (the expert's car, see expert)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    timeouts: TimeoutConfig = field(default_factory=TimeoutConfig)
    grid: GridConfig = field(default_factory=GridConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    keep_failed_runs: bool = True  # keep the run folder (race XML, simulator output) on failure

    def resolve(self, root: Path | None = None) -> TorcsConfig:
        """This config with ``local_dir`` made absolute (relative to ``root``, by default the
        folder of params.yaml)."""
        if self.local_dir.is_absolute():
            return self
        base = root if root is not None else params_path().resolve().parent
        return _replace(self, local_dir=(base / self.local_dir).resolve())


@dataclass(frozen=True)
class ScenarioConfig:
    """One data set of the collection: D1 (empty road) or D2 (traffic)."""

    episodes: int  # episodes per track; episode k uses seed ``seed + k``
    laps: int
    opponents: tuple[int, int] = (0, 0)  # min, max number of stock-robot opponents
    opponent_module: str = "berniw"  # one robot family (mixed families collide constantly)
    opponent_indices: tuple[int, ...] = ()  # indices drawn from (per seed, without repetition)
    clean_episodes: int = 1  # the first episodes run the expert unperturbed
    steer_noise_std: float = 0.0  # later ones add AR(1) steering noise (DART), labels stay clean
    steer_noise_tau_s: float = 0.5


@dataclass(frozen=True)
class CollectConfig:
    """Params section ``collect_torcs:``."""

    out_dir: Path
    tracks: tuple[str, ...] | Literal["all"]
    seed: int
    workers: int
    max_time_s: float  # simulated seconds per episode (a safety net: races end after ``laps``)
    scenarios: dict[str, ScenarioConfig]
    offtrack_ticks: int = 25  # end after this many ticks off the track (manifest counts all)
    max_failed: int = 0  # more failed (crashed/hung) episodes than this fail the stage


def _replace(cfg: TorcsConfig, **changes: object) -> TorcsConfig:
    import dataclasses

    return dataclasses.replace(cfg, **changes)  # type: ignore[arg-type]


def load_torcs_config(path: Path | None = None) -> TorcsConfig:
    """Params ``torcs:`` with paths resolved."""
    cfg = load_section("torcs", TorcsConfig, path)
    root = (path or params_path()).resolve().parent
    return cfg.resolve(root)


def load_collect_config(path: Path | None = None) -> CollectConfig:
    return load_section("collect_torcs", CollectConfig, path)
