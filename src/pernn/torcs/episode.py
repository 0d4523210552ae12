"""One episode in real TORCS: a fresh ``torcs-bin -r`` process, our robot, and either a Python
policy over the UDP bridge (:func:`run_episode`) or the hosted stock-robot expert
(:func:`run_expert`, which never leaves C++ and writes its SCR-style log itself).

A policy talks to the robot through the binary bridge protocol (``protocol="binary"``, the
default) or as an SCR client through the SCR text protocol (``protocol="scr"``,
:mod:`pernn.torcs.scrproto`); both give the policy the same values and the car the same
commands.

Every episode ends with a status (:class:`pernn.torcs.bridge.Status`) and a reason: the robot
ends it when the car leaves the track (``|trackPos| > limit`` for N ticks), is damaged beyond
the limit, is stuck, reaches the distance or time limit, completes the laps, or when the policy
asks to stop. A simulator that crashes or stays silent past the timeouts is killed with its
process group and the episode is recorded as ``failed``.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn.config import load_params
from pernn.errors import ConfigError, SimulatorError
from pernn.torcs import scr
from pernn.torcs.bridge import (
    EVENT_END,
    GEAR_AUTO,
    N_VALUES,
    V_PREV_APPLIED,
    BridgeSocket,
    Message,
    RunDir,
    SimulatorFailedError,
    Status,
    TorcsProcess,
    expert_from_config,
    prepare,
    read_summary,
    robot_car,
    run_dir,
    settings_from_config,
    unique_race_name,
)
from pernn.torcs.config import ScenarioConfig, TorcsConfig, load_torcs_config
from pernn.torcs.install import check_installed
from pernn.torcs.policies import STOP, Observation, as_action
from pernn.torcs.race import EMPTY_ROAD, Race, Scenario, format_drivers, make_race
from pernn.torcs.scrproto import ScrClientSocket, free_udp_port
from pernn.torcs.tracks import get_track

log = logging.getLogger(__name__)

TRAFFIC = Scenario("traffic", laps=2, opponents=(3, 5), opponent_indices=(4, 5, 6, 7, 8, 9))
BUILTIN_SCENARIOS = {"empty": EMPTY_ROAD, "traffic": TRAFFIC}


@dataclass
class EpisodeLog:
    """What happened in one episode. ``values`` (bridge mode) holds one row per tick: the 79 SCR
    columns (sensors, then the logged action: the expert's when one is hosted, else the applied
    one), then time, laps, x, y, yaw and the action applied to the car."""

    track: str
    category: str
    scenario: str
    seed: int
    episode: int
    laps_target: int
    drivers: str
    grid_slot: int
    status: Status
    reason: str
    ticks: int = 0
    laps: int = 0
    damage: float = math.nan
    distance_m: float = math.nan
    time_s: float = math.nan
    wall_s: float = math.nan
    max_abs_track_pos: float = math.nan
    offtrack_ticks: int = 0
    steer_noise_std: float = 0.0
    track_length_m: float = math.nan  # as TORCS built it
    values: NDArray[np.float64] | None = None
    csv: Path | None = None
    kept_run_dir: Path | None = None
    profile: dict[str, float] = field(default_factory=dict)  # the robot's robot_*_s timings

    @property
    def status_label(self) -> str:
        return self.status.label

    @property
    def failed(self) -> bool:
        return self.status in (Status.FAILED, Status.CONFIG_ERROR)

    @property
    def ticks_per_s(self) -> float:
        return self.ticks / self.wall_s if self.wall_s and self.wall_s > 0 else math.nan

    def scr_frame(self) -> pd.DataFrame:
        """The ticks as an SCR-style frame (the 79 CSV columns)."""
        if self.values is None:
            if self.csv is None:
                raise ValueError("this episode kept no ticks")
            return scr.read_csv(self.csv)
        return pd.DataFrame(self.values[:, : scr.N_COLUMNS], columns=scr.COLUMNS)

    def write_csv(self, path: str | Path) -> Path:
        if self.values is None:
            raise ValueError("this episode kept no ticks (host mode writes its own CSV)")
        return scr.write_csv(self.values, path)

    def manifest_row(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "track": self.track,
            "category": self.category,
            "episode": self.episode,
            "seed": self.seed,
            "file": "" if self.csv is None else self.csv.name,
            "laps_target": self.laps_target,
            "laps": self.laps,
            "ticks": self.ticks,
            "status": self.status.label,
            "reason": self.reason,
            "damage": self.damage,
            "distance_m": round(self.distance_m, 3),
            "time_s": round(self.time_s, 3),
            "wall_s": round(self.wall_s, 4),
            "max_abs_track_pos": round(self.max_abs_track_pos, 4),
            "offtrack_ticks": self.offtrack_ticks,
            "steer_noise_std": self.steer_noise_std,
            "track_length_m": round(self.track_length_m, 3),
            "drivers": self.drivers,
            "grid_slot": self.grid_slot,
        }


def resolve_scenario(scenario: str | Scenario) -> Scenario:
    """A Scenario; names are looked up in params ``collect_torcs.scenarios`` (D1, D2, ...),
    then among the built-ins ``empty`` and ``traffic``."""
    if isinstance(scenario, Scenario):
        return scenario
    try:
        section = load_params().get("collect_torcs", {}).get("scenarios", {})
    except ConfigError:
        section = {}
    if scenario in section:
        from pernn.config import from_dict

        return Scenario.from_config(
            scenario, from_dict(ScenarioConfig, section[scenario], f"collect_torcs.{scenario}")
        )
    if scenario in BUILTIN_SCENARIOS:
        return BUILTIN_SCENARIOS[scenario]
    known = sorted({*section, *BUILTIN_SCENARIOS})
    raise ConfigError(f"unknown scenario {scenario!r}; known: {', '.join(known)}")


def _log_from(
    race: Race,
    scenario: Scenario,
    seed: int,
    episode: int,
    status: Status,
    reason: str,
    summary: dict[str, str],
    noise: float,
) -> EpisodeLog:
    def num(key: str, default: float = math.nan) -> float:
        try:
            return float(summary[key])
        except (KeyError, ValueError):
            return default

    return EpisodeLog(
        track=race.track.name,
        category=race.track.category,
        scenario=scenario.name,
        seed=seed,
        episode=episode,
        laps_target=race.laps,
        drivers=format_drivers(race.drivers),
        grid_slot=race.grid_slot,
        status=status,
        reason=reason,
        ticks=int(num("ticks", 0)),
        laps=int(num("laps", 0)),
        damage=num("damage"),
        distance_m=num("dist_raced"),
        time_s=num("time"),
        wall_s=num("wall_s"),
        max_abs_track_pos=num("max_abs_track_pos"),
        offtrack_ticks=int(num("offtrack_ticks", 0)),
        steer_noise_std=noise,
        track_length_m=num("track_length"),
        profile={k: num(k) for k in summary if k.startswith("robot_")},
    )


def episode_status(
    proc: TorcsProcess, rd_summary: Path, end_status: int | None
) -> tuple[Status, str]:
    """Status and reason once the robot said the episode is over (or the process exited)."""
    summary = read_summary(rd_summary)
    if summary:
        return Status(int(summary.get("status", Status.FAILED))), summary.get("reason", "")
    if end_status is not None:
        return Status(end_status), "the robot wrote no summary"
    raise SimulatorFailedError(
        f"simulator ended ({proc.exit_reason()}) without a robot summary; "
        f"console: {proc.console_tail()}"
    )


def run_expert(
    track: str,
    scenario: str | Scenario = "empty",
    seed: int = 0,
    *,
    episode: int = 0,
    log_csv: Path | None = None,
    max_distance: float | None = None,
    max_time: float | None = None,
    cfg: TorcsConfig | None = None,
) -> EpisodeLog:
    """The hosted stock robot (params ``torcs.expert``) drives; the robot records sensors and
    the expert's controls to ``log_csv`` in the SCR layout, at full simulator speed."""
    cfg = cfg or load_torcs_config()
    lay = check_installed(cfg)
    info = get_track(track, cfg.system.data_dir)
    scen = resolve_scenario(scenario)
    race = make_race(unique_race_name(scen.name, track, f"s{seed}"), info, scen, seed, cfg.grid)
    noise = scen.noise_std(episode)
    car = robot_car(cfg.system.data_dir, cfg.expert.module, cfg.expert.index)
    expert = expert_from_config(cfg, lay)
    wall0 = time.monotonic()
    with run_dir(cfg, race) as rd:
        settings = settings_from_config(
            cfg,
            rd.summary,
            host=expert,
            log_csv=log_csv,
            max_distance_m=max_distance,
            max_time_s=max_time,
            steer_noise_std=noise,
            steer_noise_tau_s=scen.steer_noise_tau_s,
            seed=seed,
        )
        prepare(rd, lay, race, car, settings)
        with TorcsProcess(cfg, lay, rd) as proc:
            try:
                proc.start()
                proc.wait(cfg.timeouts.episode_s)
                status, reason = episode_status(proc, rd.summary, None)
            except SimulatorFailedError as exc:
                status, reason = Status.FAILED, str(exc)
                rd.keep = True
            summary = read_summary(rd.summary)
        ep = _log_from(race, scen, seed, episode, status, reason, summary, noise)
        if ep.failed:
            ep.kept_run_dir = rd.path if cfg.keep_failed_runs else None
    if not summary:
        ep.wall_s = time.monotonic() - wall0
    ep.csv = log_csv if log_csv is not None and log_csv.exists() else None
    _report(ep)
    return ep


class BridgeEpisode:
    """One episode driven from Python, step by step (what :func:`run_episode` and the Gym
    environment use)::

        with BridgeEpisode("g-track-1") as ep:
            obs = ep.start()
            while obs is not None:
                obs = ep.act(policy(obs))
        log = ep.log

    ``act`` sends the action for the current observation and returns the next one, or None
    once the episode is over (``ep.log`` then holds the result). Leaving the ``with`` block
    early kills the simulator's process group.

    ``protocol="scr"`` drives through the SCR text protocol instead of the binary bridge;
    ``robot_log`` has the robot write its SCR-style CSV of the episode (the applied actions in
    the action columns), as it does for the expert's demonstrations."""

    def __init__(
        self,
        track: str,
        scenario: str | Scenario = "empty",
        seed: int = 0,
        max_distance: float | None = None,
        max_time: float | None = None,
        *,
        expert: bool = False,
        episode: int = 0,
        cfg: TorcsConfig | None = None,
        protocol: str = "binary",
        robot_log: Path | None = None,
    ) -> None:
        if protocol not in ("binary", "scr"):
            raise ConfigError(f"protocol must be 'binary' or 'scr', not {protocol!r}")
        self.protocol, self.robot_log = protocol, robot_log
        self.cfg = cfg or load_torcs_config()
        self.lay = check_installed(self.cfg)
        info = get_track(track, self.cfg.system.data_dir)
        self.scenario = resolve_scenario(scenario)
        name = unique_race_name(self.scenario.name, track, f"s{seed}")
        self.race = make_race(name, info, self.scenario, seed, self.cfg.grid)
        self.seed, self.episode, self.expert = seed, episode, expert
        self.max_distance, self.max_time = max_distance, max_time
        self.values = np.empty((4096, N_VALUES))
        self.n = 0
        self.final: NDArray[np.float64] | None = None  # the state when the episode ended
        self.log: EpisodeLog | None = None
        self._seq = 0
        self._stack = contextlib.ExitStack()
        self._proc: TorcsProcess | None = None
        self._sock: BridgeSocket | ScrClientSocket | None = None
        self._rd: RunDir | None = None
        self._end_status: int | None = None
        self._failure: str | None = None

    def __enter__(self) -> BridgeEpisode:
        cfg, lay = self.cfg, self.lay
        try:
            self._rd = self._stack.enter_context(run_dir(cfg, self.race))
            link: dict[str, Any]
            if self.protocol == "scr":
                port = free_udp_port()
                angles = cfg.sensors.track_angles_deg
                self._sock = self._stack.enter_context(ScrClientSocket(port, angles))
                link = {"scr_port": port, "scr_wait_s": cfg.timeouts.startup_s}
            else:
                self._sock = self._stack.enter_context(BridgeSocket())
                link = {"port": self._sock.port}
            car = (
                robot_car(cfg.system.data_dir, cfg.expert.module, cfg.expert.index)
                if self.expert
                else cfg.car
            )
            settings = settings_from_config(
                cfg,
                self._rd.summary,
                host=expert_from_config(cfg, lay) if self.expert else None,
                max_distance_m=self.max_distance,
                max_time_s=self.max_time,
                seed=self.seed,
                log_csv=self.robot_log,
                **link,
            )
            prepare(self._rd, lay, self.race, car, settings)
            self._proc = self._stack.enter_context(TorcsProcess(cfg, lay, self._rd))
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        started = self._proc is not None and self._proc.proc is not None
        if self.log is None and started:
            if exc[0] is not None:  # an error in the policy or an interrupt: no goodbyes
                if self._failure is None:
                    self._failure = f"aborted by {getattr(exc[0], '__name__', exc[0])}"
                self._finalize()
            else:  # closed early: ask the robot to stop the race
                self.act(STOP)
                while not self.done:
                    self.act(STOP)
        self._stack.close()

    @property
    def done(self) -> bool:
        return self.log is not None

    def start(self) -> Observation | None:
        """Launch the simulator; the first observation (None if it failed to start)."""
        assert self._proc is not None, "use BridgeEpisode as a context manager"
        self._proc.start()
        self._deadline = self._proc.started + self.cfg.timeouts.episode_s
        if isinstance(self._sock, ScrClientSocket):
            proc = self._proc
            try:
                self._sock.identify(self.cfg.timeouts.startup_s, lambda: proc.poll() is None)
            except SimulatorError as exc:
                self._failure = f"{exc}; console: {proc.console_tail()}"
                self._finalize()
                return None
        return self._next(self.cfg.timeouts.startup_s)

    def act(self, action: Any) -> Observation | None:
        """Apply ``action`` at the current tick; the next observation, None when over."""
        if self.done:
            return None
        assert self._sock is not None
        a = as_action(action)
        gear = GEAR_AUTO if a.gear is None else a.gear
        self._sock.send(self._seq, a.steer, a.accel, a.brake, a.clutch, gear, a.meta)
        return self._next(self.cfg.timeouts.tick_s)

    def _next(self, silence_limit: float) -> Observation | None:
        assert self._sock is not None and self._proc is not None
        try:
            msg = _receive(self._sock, self._proc, silence_limit, self._deadline)
        except SimulatorFailedError as exc:
            self._failure = str(exc)
            self._finalize()
            return None
        if self.n > 0:  # the action the car got at the previous tick
            self.values[self.n - 1, V_PREV_APPLIED:] = msg.values[V_PREV_APPLIED:]
        if msg.event == EVENT_END:
            self._end_status = msg.status if msg.status >= 0 else None
            self.final = msg.values.copy()
            self._finalize()
            return None
        if self.n == len(self.values):
            self.values = np.concatenate([self.values, np.empty_like(self.values)])
        row = self.values[self.n]
        row[:] = msg.values
        self.n += 1
        self._seq = msg.seq
        return Observation(row)

    def _finalize(self) -> None:
        """Reap the simulator, read the robot's summary, build the log."""
        assert self._proc is not None and self._rd is not None
        status, reason = Status.FAILED, self._failure or ""
        if self._failure is None:
            try:
                self._proc.wait(10.0)
                status, reason = episode_status(self._proc, self._rd.summary, self._end_status)
            except SimulatorFailedError as exc:
                reason = str(exc)
        else:
            self._proc.kill()
        if status == Status.FAILED:
            self._rd.keep = True
        summary = read_summary(self._rd.summary)
        ep = _log_from(
            self.race, self.scenario, self.seed, self.episode, status, reason, summary, 0.0
        )
        if ep.failed and self.cfg.keep_failed_runs:
            ep.kept_run_dir = self._rd.path
        values = self.values[: self.n]
        if not self.expert:  # the logged action is the applied one
            values[:, scr.ACTIONS["accel"] : scr.N_COLUMNS] = values[:, V_PREV_APPLIED:]
        ep.values = values
        ep.ticks = self.n
        self.log = ep
        _report(ep)


def run_episode(
    track: str,
    policy: Callable[[Observation], Any],
    scenario: str | Scenario = "empty",
    seed: int = 0,
    max_distance: float | None = None,
    max_time: float | None = None,
    *,
    expert: bool = False,
    episode: int = 0,
    log_csv: Path | None = None,
    cfg: TorcsConfig | None = None,
    protocol: str = "binary",
) -> EpisodeLog:
    """Drive ``policy`` (``policy(obs) -> action``, see :mod:`pernn.torcs.policies`) for one
    episode on ``track`` and return its log, with every tick in ``log.values``.

    ``expert=True`` also runs the stock-robot expert on the same car: ``obs.expert`` is then its
    action at each tick and the logged action columns hold it (DAgger-style labelling), while
    the car does what the policy says. ``log_csv`` additionally writes the SCR-style CSV.
    ``protocol="scr"`` drives as an SCR client (:mod:`pernn.torcs.scrproto`)."""
    with BridgeEpisode(
        track,
        scenario,
        seed,
        max_distance,
        max_time,
        expert=expert,
        episode=episode,
        cfg=cfg,
        protocol=protocol,
    ) as ep:
        obs = ep.start()
        while obs is not None:
            obs = ep.act(policy(obs))
    assert ep.log is not None
    if log_csv is not None:
        ep.log.csv = ep.log.write_csv(log_csv)
    return ep.log


def _receive(
    sock: BridgeSocket | ScrClientSocket, proc: TorcsProcess, silence_limit: float, deadline: float
) -> Message:
    """The next message; SimulatorFailedError (after killing the group) on a crash, a hang or
    the episode's wall-time limit."""
    waited = 0.0
    while True:
        slice_s = min(0.5, silence_limit - waited)
        msg = sock.receive(max(slice_s, 0.001))
        now = time.monotonic()
        if msg is not None:
            if now > deadline:
                proc.kill()
                raise SimulatorFailedError(
                    f"episode exceeded {deadline - proc.started:.0f} s of wall time; killed"
                )
            return msg
        waited += slice_s
        if proc.poll() is not None:
            raise SimulatorFailedError(
                f"simulator died mid-episode ({proc.exit_reason()}); console: "
                f"{proc.console_tail()}"
            )
        if waited >= silence_limit:
            proc.kill()
            raise SimulatorFailedError(
                f"simulator hung: no observation for {silence_limit:.0f} s; process group killed"
            )


def _report(ep: EpisodeLog) -> None:
    level = logging.WARNING if ep.failed else logging.DEBUG
    log.log(
        level,
        "%s %s seed %d: %s (%s) ticks=%d laps=%d dist=%.0f m damage=%.0f wall=%.2f s",
        ep.scenario,
        ep.track,
        ep.seed,
        ep.status.label,
        ep.reason,
        ep.ticks,
        ep.laps,
        ep.distance_m,
        ep.damage,
        ep.wall_s,
    )
