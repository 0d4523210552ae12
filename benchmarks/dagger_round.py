"""One DAgger round in real TORCS: wall time and ticks collected for one model seed on its
training tracks (the quick profile's), empty road and traffic, at the live distance cap.

    .venv/bin/python benchmarks/dagger_round.py [--model pernn] [--seed 0] [--distance 3000]
                                                [--beta 1 0] [--episodes]

The policy is ``models/steering/<model>/seed_<k>/policy.npz`` when it exists, else the
pure-pursuit heuristic (:class:`pernn.steering.control.PursuitSteer`, which leaves the road
after 0.1-0.6 km, about as soon as the trained models). Each ``--beta`` is one round
(``beta = 1``: the expert alone in the harness, round 0; ``beta = 0``: the policy alone); the
round's wall time includes starting the worker processes. A last row turns the aggregate into
a training table (clean + labels, :func:`pernn.steering.dagger.training_table`).
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any

from tabulate import tabulate

from pernn import io
from pernn.config import load_params
from pernn.steering import config as scfg
from pernn.steering import dagger as dg
from pernn.steering.config import MetricsConfig
from pernn.steering.control import PursuitSteer
from pernn.steering.live import Harness
from pernn.steering.policy import NetSteer, NumpyNet
from pernn.steering.stages import resolve_physics, torcs_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="pernn")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--distance", type=float, default=3000.0)
    ap.add_argument("--beta", type=float, nargs="+", default=[1.0, 0.0])
    ap.add_argument("--models-root", type=Path, default=Path("models/steering"))
    ap.add_argument("--split-report", type=Path, default=Path("metrics/steering/data/split.json"))
    ap.add_argument("--episodes", action="store_true", help="also print every episode")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    params = load_params()
    split = io.read_json(args.split_report)
    entry = scfg.load_models(params)[args.model]
    tracks = dg.training_tracks(split, entry.train_set)
    tcfg = torcs_config(params)
    angles = tcfg.sensors.track_angles_deg
    physics, _ = resolve_physics(params)
    (pp,) = physics.values()
    npz = args.models_root / args.model / f"seed_{args.seed}" / "policy.npz"
    if npz.exists():
        policy: Any = NetSteer(NumpyNet.load(npz), split["features"])
        name = f"{args.model} seed {args.seed}"
    else:
        policy = PursuitSteer.from_physics(pp, angles)
        name = f"pure-pursuit heuristic (no {npz})"
    ev = scfg.load("evaluate_steering", scfg.EvaluateConfig, params)
    h = Harness(ev, tcfg, MetricsConfig(), float(split["entropy_alpha_cmd"]),
                float(pp["steer_lock_rad"]), angles)  # fmt: skip
    cfg = dg.DaggerConfig(
        rounds=len(args.beta),
        beta=tuple(args.beta),
        episodes={"empty": 1, "traffic": 1},
        max_distance_m=args.distance,
    )
    print(f"policy: {name}; {entry.train_set} set, {len(tracks)} tracks: {', '.join(tracks)}")
    print(f"{ev.workers} workers, distance cap {args.distance:.0f} m, max time {ev.max_time_s} s")

    table: list[list[Any]] = []
    agg = None
    for r, beta in enumerate(args.beta):
        data = dg.collect(
            policy, r, cfg, tracks, tracks, h, driver=args.model, model_seed=args.seed
        )
        agg = dg.aggregate(agg, data.rows)
        if args.episodes:
            cols = ["track", dg.LIVE_SCENARIO, "status", "ticks", "distance_m", "wall_s"]
            print(f"round {r}, beta {beta}:")
            print(tabulate(data.episodes[cols], headers="keys", showindex=False, floatfmt=".1f"))
        for scen, g in data.episodes.groupby(dg.LIVE_SCENARIO, sort=True):
            table.append([r, beta, scen, len(g), int(g["ticks"].sum()),
                          g["distance_m"].mean(), int((g["status"] == "left track").sum()),
                          g["wall_s"].sum(), "", g["policy_mae"].mean()])  # fmt: skip
        table.append([r, beta, "round", len(data.episodes), data.ticks,
                      data.episodes["distance_m"].mean(),
                      int((data.episodes["status"] == "left track").sum()),
                      data.episodes["wall_s"].sum(), data.wall_s,
                      data.episodes["policy_mae"].mean()])  # fmt: skip
    assert agg is not None
    split_cfg = scfg.load("split_steering", scfg.SplitConfig, params)
    clean_cfg = scfg.load("clean_torcs", scfg.CleanConfig, params)
    t0 = time.perf_counter()
    train, _ = dg.training_table(agg, split_cfg, clean_cfg, angles, tracks)
    table.append(["all", "", "training table", "", len(train), None, None, None,
                  time.perf_counter() - t0, None])  # fmt: skip
    print(
        tabulate(
            table,
            headers=["round", "beta", "scenario", "episodes", "ticks", "mean dist m",
                     "left track", "sim wall s", "round wall s", "policy MAE"],
            floatfmt=("", "", "", "", "", ".0f", "", ".1f", ".1f", ".3f"),
            intfmt=",",
        )
    )  # fmt: skip


if __name__ == "__main__":
    main()
