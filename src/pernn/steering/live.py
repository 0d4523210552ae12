"""Live evaluation in real TORCS: drivers on the test tracks, empty road and traffic.

Every driver (each model seed, and the expert as the upper reference) runs through the same
harness: :class:`~pernn.steering.control.Driver` with the one shared speed controller and gear
logic, so only steering differs. Every episode hosts the expert (berniw 3) on the car, which
gives all drivers the same car set-up as the demonstrations and the expert's steering at every
visited state (the on-policy MAE); the car does what the driver says. An episode ends when the
car leaves the track (the robot's check, ``|trackPos| > 1``), at the distance or time cap, or
when it is damaged or stuck.

Per episode (never across episodes) the trace of applied steering, position and the expert's
label gives the metrics of :mod:`pernn.steering.metrics`. Episodes run ``workers`` at a time,
one simulator process each (:func:`run_in_workers`; DAgger's collection,
:mod:`pernn.steering.dagger`, drives its episodes through the same :func:`live_episode`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from functools import cache
from typing import Any, TypeVar

import numpy as np
import pandas as pd
from tqdm import tqdm

from pernn.errors import SimulatorError
from pernn.steering import columns as sc
from pernn.steering import metrics as dm
from pernn.steering.config import EvaluateConfig, LiveScenarioConfig, MetricsConfig
from pernn.steering.control import Driver, SpeedController, SteerFn
from pernn.torcs.bridge import V_LAPS, V_PREV_APPLIED, V_TIME
from pernn.torcs.config import TorcsConfig
from pernn.torcs.episode import EpisodeLog, run_episode
from pernn.torcs.policies import STOP, Action, Observation
from pernn.torcs.race import Scenario
from pernn.torcs.tracks import get_track, track_geometry

log = logging.getLogger(__name__)

V_APPLIED_STEER = V_PREV_APPLIED + 4  # accel, brake, clutch, gear, steer
_I = sc.INDEX


@dataclass(frozen=True)
class LiveJob:
    driver: str  # model name or "expert"
    seed: int  # model seed (-1 for the expert)
    track: str
    scenario: str  # key of evaluate_steering.scenarios
    traffic_seed: int | None = None  # the traffic draw; None: evaluate_steering.traffic_seed


@cache
def track_length(track: str, data_dir: str) -> float:
    from pathlib import Path

    return float(track_geometry(get_track(track, Path(data_dir)).xml).total_length)


def live_scenario(
    name: str, cfg: LiveScenarioConfig, track: str, max_distance_m: float, data_dir: str
) -> Scenario:
    """A race long enough that the distance cap, not the lap count, ends a good episode."""
    laps = math.ceil(max_distance_m / track_length(track, data_dir)) + 1
    return Scenario(
        name,
        laps=laps,
        opponents=cfg.opponents,
        opponent_module=cfg.opponent_module,
        opponent_indices=cfg.opponent_indices,
    )


class Recorder:
    """Wraps a steering function and keeps its per-tick intermediate variables."""

    def __init__(self, steer: SteerFn, keys: Sequence[str] = ("theta", "lookahead")) -> None:
        self.steer = steer
        self.keys = tuple(keys)
        self.rows: list[tuple[float, ...]] = []

    def __call__(self, obs: Any) -> float:
        value = self.steer(obs)
        last = getattr(self.steer, "last", {})
        self.rows.append(tuple(last.get(k, math.nan) for k in self.keys))
        return value


def trace_frame(ep: EpisodeLog, rec: Recorder | None) -> pd.DataFrame:
    """One row per tick: time, distance, position, applied and expert steering (+ theta, l)."""
    v = ep.values if ep.values is not None else np.zeros((0, V_PREV_APPLIED + 5))
    n = len(v)
    frame = pd.DataFrame(
        {
            "tick": np.arange(n, dtype=np.int32),
            "time_s": v[:, V_TIME],
            "dist_raced": v[:, _I[sc.DIST_RACED]],
            "track_pos": v[:, _I[sc.TRACK_POS]],
            "speed_x": v[:, _I[sc.SPEED_X]],
            "damage": v[:, _I[sc.DAMAGE]],
            "laps": v[:, V_LAPS],
            "steer": v[:, V_APPLIED_STEER],
            "expert_steer": v[:, _I[sc.STEER]],
        }
    )
    if rec is not None and rec.rows:
        inter = np.asarray(rec.rows[:n], dtype=np.float64).reshape(-1, len(rec.keys))
        inter = np.vstack([inter, np.full((n - len(inter), len(rec.keys)), np.nan)])
        for i, k in enumerate(rec.keys):
            frame[k] = inter[:, i]
    return frame


def episode_metrics(
    trace: pd.DataFrame, mcfg: MetricsConfig, alpha: float, steer_lock_rad: float
) -> dict[str, float]:
    """Metrics of one episode from its trace (race time >= 0, up to leaving the track)."""
    dist, off = dm.distance_before_offtrack(
        trace["dist_raced"], trace["track_pos"], mcfg.offtrack_trackpos
    )
    end = len(trace) if off is None else off
    driven = trace.iloc[:end]
    driven = driven[driven["time_s"] >= 0.0]
    cmd = driven["steer"].to_numpy(dtype=np.float64)
    t = driven["time_s"].to_numpy(dtype=np.float64)
    nominal = mcfg.tick_s if mcfg.jerk_dt == "nominal" else None
    expert = driven["expert_steer"].to_numpy(dtype=np.float64)
    ok = np.isfinite(expert) & np.isfinite(cmd)
    laps_col = trace["laps"].to_numpy()
    laps = float(laps_col[min(end, len(trace)) - 1]) if len(trace) else math.nan
    return {
        "distance_m": dist,
        "left_track": float(off is not None),
        "laps": laps,
        "jerk_rad_s3": dm.episode_jerk(cmd * steer_lock_rad, t, nominal),
        "entropy": dm.steering_entropy(cmd, alpha, mcfg.entropy_step_ticks),
        "tick_s": dm.mean_tick(t),
        "on_policy_mae": float(np.mean(np.abs(cmd[ok] - expert[ok]))) if ok.any() else math.nan,
        "mean_speed_kmh": float(driven["speed_x"].mean()) if len(driven) else math.nan,
        "mean_abs_steer": float(np.mean(np.abs(cmd))) if cmd.size else math.nan,
    }


SteerFactory = Callable[[LiveJob], SteerFn]
"""Builds a job's steering function in the parent process; it must pickle (a
:class:`~pernn.steering.policy.NetSteer`, a module-level function such as
:func:`~pernn.steering.control.expert_steer`), as episodes run in worker processes."""


@dataclass(frozen=True)
class Harness:
    """Everything an episode needs besides the job and its steering (picklable)."""

    cfg: EvaluateConfig
    tcfg: TorcsConfig
    mcfg: MetricsConfig
    alpha: float
    steer_lock_rad: float
    angles_deg: tuple[float, ...]
    protocol: str = "binary"  # how the driver talks to the robot: binary bridge or SCR text


class TickLimit:
    """Wraps a driver: after ``max_ticks`` answered ticks the next observation gets
    :data:`~pernn.torcs.policies.STOP` (the robot ends the episode as ``stopped``)."""

    def __init__(self, driver: Callable[[Observation], Action], max_ticks: int) -> None:
        self.driver, self.max_ticks, self.ticks = driver, max_ticks, 0

    def __call__(self, obs: Observation) -> Action:
        if self.ticks >= self.max_ticks:
            return STOP
        self.ticks += 1
        return self.driver(obs)


def live_episode(
    job: LiveJob, steer: SteerFn, h: Harness, max_ticks: int | None = None
) -> tuple[EpisodeLog, Recorder]:
    """One episode of the harness: ``steer`` with the shared controller and gear logic, the
    expert hosted on the car, the caps of ``h.cfg``; with ``max_ticks`` the driver stops the
    episode after that many ticks. Returns the log (every tick's values) and the recorder of
    the steering function's intermediate variables."""
    cfg = h.cfg
    rec = Recorder(steer)
    driver = Driver(rec, SpeedController(cfg.controller, h.angles_deg, h.mcfg.tick_s))
    data_dir = str(h.tcfg.system.data_dir)
    scen = live_scenario(
        job.scenario, cfg.scenarios[job.scenario], job.track, cfg.max_distance_m, data_dir
    )
    ep = run_episode(
        job.track,
        driver if max_ticks is None else TickLimit(driver, max_ticks),
        scen,
        seed=cfg.traffic_seed if job.traffic_seed is None else job.traffic_seed,
        max_distance=cfg.max_distance_m,
        max_time=cfg.max_time_s,
        expert=True,
        cfg=h.tcfg,
        protocol=h.protocol,
    )
    return ep, rec


def drive(job: LiveJob, steer: SteerFn, h: Harness) -> tuple[dict[str, Any], pd.DataFrame]:
    """One live episode: the job's driver with the shared controller; (metrics row, trace)."""
    ep, rec = live_episode(job, steer, h)
    trace = trace_frame(ep, rec)
    row: dict[str, Any] = {
        "driver": job.driver,
        "seed": job.seed,
        "track": job.track,
        "category": ep.category,
        "scenario": job.scenario,
        "status": ep.status.label,
        "reason": ep.reason,
        "ticks": ep.ticks,
        "race_time_s": ep.time_s,
        "wall_s": ep.wall_s,
        "damage": ep.damage,
        "drivers": ep.drivers,
        **episode_metrics(trace, h.mcfg, h.alpha, h.steer_lock_rad),
    }
    for name, value in (("scenario", job.scenario), ("track", job.track), ("seed", job.seed)):
        trace.insert(0, name, value)
    trace.insert(0, "driver", job.driver)
    return row, trace


_SINGLE_THREAD_BLAS = dict.fromkeys(
    ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"), "1"
)


@contextlib.contextmanager
def _pool(workers: int) -> Iterator[Executor]:
    """Worker processes (spawned, with single-threaded BLAS: a batch of one gains nothing from
    threads and two simulators already occupy both cores)."""
    import multiprocessing as mp

    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD_BLAS}
    os.environ.update(_SINGLE_THREAD_BLAS)
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            yield pool
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


J = TypeVar("J")
R = TypeVar("R")


def run_in_workers(
    fn: Callable[[J, SteerFn, Harness], R],
    jobs: Sequence[J],
    make_steer: Callable[[J], SteerFn],
    harness: Harness,
    progress: bool = True,
    desc: str = "live",
    describe: Callable[[R], str] | None = None,
) -> list[R]:
    """``fn(job, make_steer(job), h)`` for every job, ``evaluate_steering.workers`` at a time,
    each in a worker process with its own simulator (``fn`` and the steering functions must
    pickle); results in job order. ``h`` is ``harness`` with the robot ending an episode at
    the first off-track tick."""
    h = dataclasses.replace(
        harness,
        tcfg=dataclasses.replace(
            harness.tcfg,
            termination=dataclasses.replace(harness.tcfg.termination, offtrack_ticks=1),
        ),
    )
    results: list[R] = []
    bar = tqdm(total=len(jobs), desc=desc, unit="ep", disable=not progress, mininterval=2)
    if jobs:  # always in worker processes: single-threaded BLAS, the parent's GIL is free
        with _pool(max(1, min(h.cfg.workers, len(jobs)))) as pool:
            futures = [pool.submit(fn, job, make_steer(job), h) for job in jobs]
            for fut in futures:
                results.append(fut.result())
                bar.update(1)
                if describe is not None:
                    bar.set_postfix_str(describe(results[-1]))
    bar.close()
    return results


def run_jobs(
    jobs: Sequence[LiveJob],
    make_steer: SteerFactory,
    harness: Harness,
    progress: bool = True,
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, float]]:
    """Drive every job (``evaluate_steering.workers`` episodes at a time, each in a worker
    process with its own simulator); (per-episode table, per-tick traces, throughput)."""
    t0 = time.monotonic()

    def describe(result: tuple[dict[str, Any], pd.DataFrame]) -> str:
        row = result[0]
        return f"{row['driver']} {row['track']} {row['distance_m']:.0f} m"

    results = run_in_workers(drive, jobs, make_steer, harness, progress, describe=describe)
    rows = [row for row, _ in results]
    traces = [trace for _, trace in results]
    wall = time.monotonic() - t0
    episodes = pd.DataFrame(rows)
    failed = episodes[episodes["status"] == "failed"] if len(episodes) else episodes
    if len(failed):
        raise SimulatorError(
            f"{len(failed)} live episodes failed, e.g. "
            + "; ".join(f"{r.track}: {r.reason}" for r in failed.head(3).itertuples())
        )
    ticks = int(episodes["ticks"].sum()) if len(episodes) else 0
    sim_wall = float(episodes["wall_s"].sum()) if len(episodes) else math.nan
    speed = {
        "episodes": len(episodes),
        "ticks": ticks,
        "wall_s": wall,
        "ticks_per_s": ticks / wall if wall > 0 else math.nan,
        "ticks_per_s_per_episode": ticks / sim_wall if sim_wall > 0 else math.nan,
    }
    log.info(
        "live: %d episodes, %d ticks in %.1f s (%.0f ticks/s)",
        len(jobs),
        ticks,
        wall,
        speed["ticks_per_s"],
    )
    all_traces = pd.concat(traces, ignore_index=True) if traces else pd.DataFrame()
    for c in all_traces.select_dtypes("float64").columns:
        if c != "time_s":
            all_traces[c] = all_traces[c].astype(np.float32)
    return episodes, all_traces, speed
