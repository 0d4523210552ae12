"""Race files for ``torcs-bin -r``: one track, our robot plus stock-robot opponents, a grid that
never spawns cars into each other or into walls.

Grid facts (TORCS 1.3.7 ``raceinit.cpp``, checked in ~2,300 runs, see docs/torcs.md): car ``i``
starts ``distance to start + (i // rows) * (distance between columns)`` behind the line, in lane
``i % rows + 1`` of ``rows + 1`` equal divisions of the width. Cars sharing a lane less than
6 m apart segfault or hang the simulator; a distance to start of 0 loses the pole car's first
lap. So: ``rows = 1`` (single file, on the centre line), ``distance to start >= 5 m`` and a gap
of ``>= 10 m`` (50 m by default: it also avoids most first-lap collisions). Four tracks
(alpine-1, corkscrew, spring, wheel-2) define their own grid, which overrides the race file.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

from pernn.errors import ConfigError
from pernn.torcs.config import GridConfig, ScenarioConfig
from pernn.torcs.tracks import TrackInfo

ROBOT_MODULE = "pernnbot"
ROBOT_INDEX = 0


@dataclass(frozen=True)
class Driver:
    """One car: a robot module and the index of the driver inside it."""

    module: str
    index: int

    def __str__(self) -> str:
        return f"{self.module} {self.index}"


OUR_CAR = Driver(ROBOT_MODULE, ROBOT_INDEX)


@dataclass(frozen=True)
class Scenario:
    """How an episode is raced: laps and traffic."""

    name: str
    laps: int = 2
    opponents: tuple[int, int] = (0, 0)  # min, max number of opponents (drawn per seed)
    opponent_module: str = "berniw"
    opponent_indices: tuple[int, ...] = ()
    clean_episodes: int = 1
    steer_noise_std: float = 0.0
    steer_noise_tau_s: float = 0.5

    def __post_init__(self) -> None:
        lo, hi = self.opponents
        if self.laps < 1:
            raise ConfigError(f"scenario {self.name}: laps must be >= 1")
        if not 0 <= lo <= hi:
            raise ConfigError(
                f"scenario {self.name}: opponents must be [min, max], 0 <= min <= max"
            )
        if hi > len(self.opponent_indices):
            raise ConfigError(
                f"scenario {self.name}: up to {hi} opponents but only "
                f"{len(self.opponent_indices)} opponent_indices to draw from"
            )

    @classmethod
    def from_config(cls, name: str, cfg: ScenarioConfig) -> Scenario:
        return cls(
            name=name,
            laps=cfg.laps,
            opponents=cfg.opponents,
            opponent_module=cfg.opponent_module,
            opponent_indices=cfg.opponent_indices,
            clean_episodes=cfg.clean_episodes,
            steer_noise_std=cfg.steer_noise_std,
            steer_noise_tau_s=cfg.steer_noise_tau_s,
        )

    def noise_std(self, episode: int) -> float:
        """Steering noise of episode ``episode``: none for the first ``clean_episodes``."""
        return 0.0 if episode < self.clean_episodes else self.steer_noise_std


EMPTY_ROAD = Scenario("empty")


@dataclass(frozen=True)
class Race:
    """A concrete race: who starts where on which track."""

    name: str  # unique per run: TORCS names its results folder after the file
    track: TrackInfo
    laps: int
    drivers: tuple[Driver, ...]  # grid order, pole first
    grid: GridConfig = field(default_factory=GridConfig)

    @property
    def opponents(self) -> tuple[Driver, ...]:
        return tuple(d for d in self.drivers if d != OUR_CAR)

    @property
    def grid_slot(self) -> int:
        return self.drivers.index(OUR_CAR)


def draw_field(scenario: Scenario, seed: int) -> tuple[Driver, ...]:
    """Grid order for ``seed``: how many opponents, which ones, and our slot, all drawn with a
    private RNG so that the same seed always gives the same race."""
    rng = random.Random(f"{scenario.name}:{seed}")
    lo, hi = scenario.opponents
    n = rng.randint(lo, hi)
    chosen = rng.sample(list(scenario.opponent_indices), n)
    field_ = [Driver(scenario.opponent_module, i) for i in chosen]
    field_.insert(rng.randint(0, n), OUR_CAR)
    return tuple(field_)


def make_race(
    name: str, track: TrackInfo, scenario: Scenario, seed: int, grid: GridConfig
) -> Race:
    return Race(name, track, scenario.laps, draw_field(scenario, seed), grid)


def race_xml(race: Race) -> str:
    """The race file: a "race" (not "practice") event, results only, single-file grid."""
    if not race.drivers:
        raise ConfigError("a race needs at least one driver")
    if len(set(race.drivers)) != len(race.drivers):
        raise ConfigError(f"race {race.name}: a driver appears twice: {race.drivers}")
    q = quoteattr
    drivers = "\n".join(
        f'    <section name="{i}"> <attnum name="idx" val="{d.index}"/>'
        f' <attstr name="module" val={q(d.module)}/> </section>'
        for i, d in enumerate(race.drivers, start=1)
    )
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE params SYSTEM "params.dtd">
<params name={q(race.name)} type="param" mode="mw">
  <section name="Header">
    <attstr name="name" val={q(race.name)}/>
    <attnum name="priority" val="100"/>
  </section>
  <section name="Tracks">
    <attnum name="maximum number" val="1"/>
    <section name="1">
      <attstr name="name" val={q(race.track.name)}/>
      <attstr name="category" val={q(race.track.category)}/>
    </section>
  </section>
  <section name="Races">
    <section name="1"> <attstr name="name" val="Quick Race"/> </section>
  </section>
  <section name="Quick Race">
    <attnum name="laps" val="{race.laps}"/>
    <attnum name="distance" val="0"/>
    <attstr name="type" val="race"/>
    <attstr name="starting order" val="drivers list"/>
    <attstr name="restart" val="yes"/>
    <attstr name="display mode" val="results only"/>
    <attstr name="display results" val="yes"/>
    <attnum name="fuel consumption factor" val="1.0"/>
    <attnum name="damage factor" val="1.0"/>
    <section name="Starting Grid">
      <attnum name="rows" val="1"/>
      <attnum name="distance to start" unit="m" val="{race.grid.distance_to_start_m:g}"/>
      <attnum name="distance between columns" unit="m" val="{race.grid.spacing_m:g}"/>
      <attnum name="offset within a column" unit="m" val="0"/>
      <attnum name="initial speed" unit="km/h" val="0"/>
      <attnum name="initial height" unit="m" val="0.2"/>
    </section>
  </section>
  <section name="Drivers">
    <attnum name="maximum number" val="{len(race.drivers)}"/>
    <attstr name="focused module" val={q(ROBOT_MODULE)}/>
    <attnum name="focused idx" val="{ROBOT_INDEX}"/>
{drivers}
  </section>
</params>
"""


def robot_xml(car: str) -> str:
    """``drivers/pernnbot/pernnbot.xml`` for the episode's user dir: our one driver's car."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE params SYSTEM "params.dtd">
<params name="{ROBOT_MODULE}" type="robotdef">
  <section name="Robots">
    <section name="index">
      <section name="{ROBOT_INDEX}">
        <attstr name="name" val="{ROBOT_MODULE}"/>
        <attstr name="desc" val="pernn SCR bridge / expert recorder"/>
        <attstr name="team" val="pernn"/>
        <attstr name="author" val="pernn"/>
        <attstr name="car name" val={quoteattr(car)}/>
        <attnum name="race number" val="1"/>
        <attnum name="red" val="1.0"/>
        <attnum name="green" val="0.8"/>
        <attnum name="blue" val="0.0"/>
      </section>
    </section>
  </section>
</params>
"""


def format_drivers(drivers: Sequence[Driver]) -> str:
    return ";".join(str(d) for d in drivers)
