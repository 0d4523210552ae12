"""Steering policy speed: per-tick inference (torch vs the exported numpy twin) and live ticks/s.

1. Per tick, batch of one, one BLAS/torch thread: every configured model (``steering_models``)
   in torch ``inference_mode`` and as its numpy twin (trained weights from models/steering when
   present, else random weights; the cost does not depend on the values).
2. Live in real TORCS: the shared harness drives a full-length episode with the expert's
   steering while each policy is evaluated every tick (so every episode has the same length,
   whatever the model's driving), one episode in-process and ``--parallel`` episodes in two
   worker processes (the evaluation stages' set-up).

    .venv/bin/python benchmarks/steering_policy.py [--track ruudskogen] [--distance 3000]
"""

from __future__ import annotations

import pernn  # noqa: F401 - first: numpy and torch load with the pinned numerics

# isort: split
import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from tabulate import tabulate
from threadpoolctl import threadpool_limits  # scikit-learn's dependency, pinned

from pernn.config import load_params
from pernn.nn.checkpoint import load_model
from pernn.nn.registry import ProblemSpec, Stats, build_model
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering.config import MetricsConfig
from pernn.steering.control import expert_steer
from pernn.steering.live import Harness, LiveJob, run_jobs
from pernn.steering.policy import NetSteer, TorchSteer, export
from pernn.steering.stages import resolve_physics, torcs_config
from pernn.torcs.policies import Observation


class Shadow:
    """Steer like the expert, but run ``policy`` every tick (its cost, not its driving)."""

    def __init__(self, policy: NetSteer | None) -> None:
        self.policy = policy

    def __call__(self, obs: Observation) -> float:
        if self.policy is not None:
            self.policy(obs)
        return expert_steer(obs)


def models(params: dict) -> dict[str, torch.nn.Module]:
    physics, _ = resolve_physics(params)
    feats = sc.expand_features(scfg.load("split_steering", scfg.SplitConfig, params).features)
    spec = ProblemSpec(
        {"x": Stats((0.0,) * len(feats), (1.0,) * len(feats))},
        {k: Stats((0.0,), (1.0,)) for k in ("steer", "theta", "lookahead", "steer_pp")},
        "steer",
    )
    out = {}
    for name, entry in scfg.load_models(params).items():
        trained = Path("models/steering") / name / "seed_0" / "model.pt"
        if trained.exists():
            out[name] = load_model(trained)[0]
        else:
            out[name] = build_model(entry.net, spec, physics).eval()
    return out


def per_tick(policy: object, obs: Observation, n: int = 3000) -> float:
    for _ in range(300):
        policy(obs)  # type: ignore[operator]
    t0 = time.perf_counter()
    for _ in range(n):
        policy(obs)  # type: ignore[operator]
    return (time.perf_counter() - t0) / n * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--track", default="ruudskogen")
    ap.add_argument("--distance", type=float, default=3000.0)
    ap.add_argument("--parallel", type=int, default=4, help="episodes for the 2-worker run")
    args = ap.parse_args()
    torch.set_num_threads(1)
    params = load_params()
    feats = sc.expand_features(scfg.load("split_steering", scfg.SplitConfig, params).features)
    obs = Observation(np.random.default_rng(0).uniform(0, 200, 89))
    nets = models(params)
    rows = []
    for name, model in nets.items():
        torch_ms = per_tick(TorchSteer(model, feats), obs)
        with threadpool_limits(1):  # as in the live workers (single-threaded BLAS)
            numpy_ms = per_tick(NetSteer(export(model), feats), obs)
        rows.append([name, f"{torch_ms:.3f}", f"{numpy_ms:.3f}", f"{torch_ms / numpy_ms:.1f}x"])
    print(tabulate(rows, ["model", "torch ms/tick", "numpy ms/tick", "speed-up"]))

    cfg = scfg.load("evaluate_steering", scfg.EvaluateConfig, params)
    tcfg = torcs_config(params)
    live = []
    for name in [None, *nets]:
        policy = None if name is None else NetSteer(export(nets[name]), feats)
        for workers, n in ((1, 1), (2, args.parallel)):
            c = dataclasses.replace(cfg, workers=workers, max_distance_m=args.distance)
            h = Harness(c, tcfg, MetricsConfig(), 0.05, 0.366519, tcfg.sensors.track_angles_deg)
            jobs = [LiveJob(name or "expert", i, args.track, "empty") for i in range(n)]
            t0 = time.perf_counter()
            _, _, speed = run_jobs(jobs, lambda _j, p=policy: Shadow(p), h, False)
            wall = time.perf_counter() - t0
            live.append([name or "(expert only)", workers, n, int(speed["ticks"]),
                         f"{wall:.2f}", f"{speed['ticks'] / wall:.0f}",
                         f"{speed['ticks_per_s_per_episode']:.0f}"])  # fmt: skip
    print()
    print(tabulate(live, ["policy in the loop", "workers", "episodes", "ticks", "wall s",
                          "ticks/s", "ticks/s per episode"]))  # fmt: skip


if __name__ == "__main__":
    main()
