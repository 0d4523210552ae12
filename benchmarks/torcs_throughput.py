"""Real-TORCS throughput: robot ticks (20 ms of simulated time each) per second of wall time.

    .venv/bin/python benchmarks/torcs_throughput.py [--full]

Rows:
- the expert in host mode (berniw hosted by the bridge robot, sensors + SCR CSV in C++), one
  simulator process, 2 laps on each of a few tracks; and two processes in parallel;
- a Python policy over the UDP bridge (one datagram each way per tick): a trivial controller,
  and the paper's 65-32-16-8-2 MLP in numpy and in torch (CPU, one thread);
- the default collection (params collect_torcs: D1 + D2 on all 38 tracks, 2 workers). Without
  ``--full`` it is EXTRAPOLATED from one measured episode per scenario on a few tracks, scaled
  by each track's length and the episode count; ``--full`` runs it for real into a temp folder.
Targets (issue 4): expert >= 5,000 ticks/s, Python policy >= 3,000 ticks/s, collection < 10 min.

``--cost`` prints the bridge's own cost instead (issue 15, item 7): the same race (berniw 3,
5 laps) run by stock TORCS alone, hosted by our robot (without and with the CSV log), and a
Python policy over the binary bridge and over the SCR text protocol, in simulated seconds per
wall second, with the robot's own profile of where its per-tick time goes (``robot_*_s`` in
the episode summary: sensors, of which the 19 track finders, the hosted robot, the link to the
controller including the controller's own time, the log).
"""

from __future__ import annotations

import pernn  # noqa: F401 - first: numpy and torch load with the pinned numerics

# isort: split
import argparse
import contextlib
import dataclasses
import itertools
import logging
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from tabulate import tabulate

from pernn.torcs import collect
from pernn.torcs.bridge import RobotSettings, TorcsProcess, prepare, run_dir, unique_race_name
from pernn.torcs.config import load_collect_config, load_torcs_config
from pernn.torcs.episode import run_episode, run_expert
from pernn.torcs.install import check_installed
from pernn.torcs.policies import Action, CentreLine, Observation
from pernn.torcs.race import Driver, Race, Scenario
from pernn.torcs.tracks import get_track

TRACKS = ["g-track-1", "alpine-1", "michigan", "dirt-3", "e-track-4"]


class NumpyMLP:
    """The paper's perception MLP size (65 inputs), random weights: the cost of a real net."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        sizes = [65, 32, 16, 8, 2]
        self.w = [rng.normal(0, 0.1, (a, b)) for a, b in itertools.pairwise(sizes)]
        self.idx = np.r_[8:44, 49:68, 68, 0, 45:49, 69:73]
        self.centre = CentreLine(70)

    def __call__(self, obs: Observation) -> Action:
        x = obs.array[self.idx] / 100.0
        for w in self.w[:-1]:
            x = np.maximum(x @ w, 0.0)
        _ = x @ self.w[-1]
        return self.centre(obs)  # drive with the controller; the net's cost is what counts


class TorchMLP(NumpyMLP):
    def __init__(self) -> None:
        super().__init__()
        import torch

        torch.set_num_threads(1)
        self.torch = torch
        self.net = torch.nn.Sequential(
            torch.nn.Linear(65, 32),
            torch.nn.ReLU(),
            torch.nn.Linear(32, 16),
            torch.nn.ReLU(),
            torch.nn.Linear(16, 8),
            torch.nn.ReLU(),
            torch.nn.Linear(8, 2),
        ).eval()

    def __call__(self, obs: Observation) -> Action:
        with self.torch.inference_mode():
            x = self.torch.from_numpy(obs.array[self.idx].astype(np.float32))
            self.net(x[None])
        return self.centre(obs)


def expert_rows(cfg: Any) -> list[list[Any]]:
    rows = []
    t0 = time.monotonic()
    eps = [run_expert(t, "empty", 0, cfg=cfg) for t in TRACKS]
    wall = time.monotonic() - t0
    ticks = sum(e.ticks for e in eps)
    rows.append(["expert (host mode), 1 process", ticks, wall, ticks / wall, "2 laps x 5 tracks"])
    t0 = time.monotonic()
    with ThreadPoolExecutor(2) as pool:
        eps = list(pool.map(lambda t: run_expert(t, "empty", 0, cfg=cfg), TRACKS * 2))
    wall = time.monotonic() - t0
    ticks = sum(e.ticks for e in eps)
    rows.append(["expert (host mode), 2 processes", ticks, wall, ticks / wall, "same, twice"])
    return rows


def bridge_rows(cfg: Any) -> list[list[Any]]:
    rows = []
    policies: list[tuple[str, Any]] = [
        ("Python policy via bridge: P-controller", CentreLine(70)),
        ("Python policy via bridge: numpy MLP", NumpyMLP()),
    ]
    with contextlib.suppress(ImportError):
        policies.append(("Python policy via bridge: torch MLP", TorchMLP()))
    three_laps = Scenario("bench", laps=3)
    for name, policy in policies:
        t0 = time.monotonic()
        ep = run_episode("g-track-1", policy, three_laps, 0, cfg=cfg)
        wall = time.monotonic() - t0
        rows.append(
            [name, ep.ticks, wall, ep.ticks / wall, f"g-track-1, 3 laps: {ep.status.label}"]
        )
    return rows


def collection_row(cfg: Any, full: bool) -> list[Any]:
    ccfg = load_collect_config()
    if full:
        with tempfile.TemporaryDirectory() as tmp:
            manifest = collect.collect(ccfg, cfg, Path(tmp) / "torcs", progress=False)
            wall = manifest.attrs["wall_s"]
            ticks = int(manifest["ticks"].sum())
        return ["default collection (MEASURED)", ticks, wall, ticks / wall, "D1 + D2, 38 tracks"]
    # every job of the default plan on a few tracks, run as the stage runs them; scaled up by
    # the plan's cost estimate (track length x laps x cars)
    sample = {"g-track-1", "dirt-3", "michigan", "e-track-4"}
    plan = collect.plan(ccfg, cfg)
    jobs = [j for j in plan if j.track.name in sample]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        with ThreadPoolExecutor(ccfg.workers) as pool:
            eps = list(pool.map(lambda j: collect.run_job(j, Path(tmp), ccfg, cfg), jobs))
        wall = time.monotonic() - t0
    scale = sum(j.cost for j in plan) / sum(j.cost for j in jobs)
    ticks = sum(e.ticks for e in eps) * scale
    return [
        f"default collection (EXTRAPOLATED x{scale:.1f}, {ccfg.workers} workers)",
        int(ticks),
        wall * scale,
        ticks / (wall * scale),
        f"measured: all {len(jobs)} episodes on {len(sample)} tracks",
    ]


def stock_race(cfg: Any, track: str, laps: int) -> float:
    """Wall seconds of ``laps`` laps by the expert robot alone (no pernnbot in the race)."""
    lay = check_installed(cfg)
    info = get_track(track, cfg.system.data_dir)
    expert = Driver(cfg.expert.module, cfg.expert.index)
    race = Race(unique_race_name("stock", track), info, laps, (expert,), cfg.grid)
    with run_dir(cfg, race) as rd:
        prepare(rd, lay, race, cfg.car, RobotSettings(summary=rd.summary, port=1))
        with TorcsProcess(cfg, lay, rd) as proc:
            t0 = time.monotonic()
            proc.start()
            proc.wait(cfg.timeouts.episode_s)
            return time.monotonic() - t0


def cost_rows(cfg: Any, tracks: list[str], laps: int = 5) -> list[list[Any]]:
    """The same race through each path; speed = simulated s per wall s (``time_s`` of the
    hosted run for stock TORCS: the same driver, car and physics)."""
    rows = []
    scen = Scenario("bench", laps=laps)
    for track in tracks:
        hosted = run_expert(track, scen, 0, cfg=cfg)
        stock_wall = min(stock_race(cfg, track, laps) for _ in range(3))
        sim = hosted.time_s
        base = sim / stock_wall
        rows.append([track, "stock berniw alone (torcs-bin -r)", sim, stock_wall, base, 1.0, ""])

        def add(name: str, ep: Any, wall: float, track: str = track, base: float = base) -> None:
            p = ep.profile
            prof = (
                f"robot {p.get('robot_drive_s', 0):.2f} s: finders "
                f"{p.get('robot_finders_s', 0):.2f}, host {p.get('robot_host_s', 0):.2f}, "
                f"link {p.get('robot_link_s', 0):.2f}, log {p.get('robot_log_s', 0):.2f}"
            )
            speed = ep.time_s / wall
            rows.append([track, name, ep.time_s, wall, speed, speed / base, prof])

        t0 = time.monotonic()
        ep = run_expert(track, scen, 0, cfg=cfg)
        add("berniw hosted by pernnbot", ep, time.monotonic() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            ep = run_expert(track, scen, 0, cfg=cfg, log_csv=Path(tmp) / "log.csv")
            add("hosted + SCR CSV log", ep, time.monotonic() - t0)
        for protocol in ("binary", "scr"):
            t0 = time.monotonic()
            ep = run_episode(track, CentreLine(70), scen, 0, cfg=cfg, protocol=protocol)
            add(f"Python P-controller, {protocol} protocol", ep, time.monotonic() - t0)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--full", action="store_true", help="run the whole default collection")
    parser.add_argument("--cost", action="store_true", help="the bridge's cost vs stock TORCS")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    cfg = load_torcs_config()
    cfg = dataclasses.replace(cfg, keep_failed_runs=False)
    if args.cost:
        print(
            tabulate(
                cost_rows(cfg, ["g-track-1", "alpine-1"]),
                headers=["track", "path", "sim s", "wall s", "sim s/wall s", "x stock", "profile"],
                floatfmt=("", "", ".1f", ".2f", ".0f", ".2f", ""),
            )
        )
        return
    rows = expert_rows(cfg) + bridge_rows(cfg) + [collection_row(cfg, args.full)]
    print(
        tabulate(
            rows,
            headers=["what", "ticks", "wall s", "ticks/s", "note"],
            floatfmt=("", ".0f", ".2f", ".0f", ""),
            intfmt=",",
        )
    )


if __name__ == "__main__":
    main()
