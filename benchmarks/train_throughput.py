"""Training throughput of the phased trainer against a bare torch loop on the same model.

Same network (the params.yaml PERNN and FCNN entries), same data (generated, the NEE batch
layout), same batch size, one thread. The bare loop is the minimum: permute, slice, forward,
MSE, backward, Adam step. Prints samples/s for each and the ratio (target >= 80 %).

    .venv/bin/python benchmarks/train_throughput.py [--rows 20000] [--epochs 5]
"""

from __future__ import annotations

import pernn  # noqa: F401 - first: numpy and torch load with the pinned numerics

# isort: split
import argparse
import time

import torch
from tabulate import tabulate

from pernn.config import get_section, load_params
from pernn.nee import config as nc
from pernn.nee import synthetic
from pernn.nee.data import problem_spec, target_std, to_split
from pernn.nn.registry import build_model
from pernn.train.loop import PhaseConfig, TrainConfig, fit


def bare_loop(model: torch.nn.Module, data: dict, epochs: int, batch: int, lr: float) -> float:
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    n = data["x"].shape[0]
    gen = torch.Generator().manual_seed(0)
    scale = float(data["nee_next"].std())
    model.train()
    t0 = time.perf_counter()
    for _ in range(epochs):
        perm = torch.randperm(n, generator=gen)
        shuffled = {k: v[perm] for k, v in data.items()}
        for i in range(0, n - 1, batch):
            b = {k: v[i : i + batch] for k, v in shuffled.items()}
            out = model(b)["nee_next"]
            loss = (((out - b["nee_next"]) / scale) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    return n * epochs / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rows", type=int, default=20000)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--batch", type=int, default=256)
    args = ap.parse_args()
    torch.set_num_threads(1)
    params = load_params()
    entries = nc.load_models(params)
    days = max(30, args.rows // 20)
    table = synthetic.model_table(days=days, seed=0, missing=0.05)
    night = table[table["in_model_subset"]].reset_index(drop=True)
    train = to_split(night.iloc[: args.rows], synthetic.FEATURES)
    val = to_split(night.iloc[args.rows : args.rows + 2000], synthetic.FEATURES)
    problem = problem_spec(train)
    rows = []
    for name in ("pernn", "fcnn"):
        entry = entries[name]
        assert isinstance(entry, nc.NeuralEntry)
        torch.manual_seed(0)
        model = build_model(entry.net, problem, get_section(params, "physics"))
        bare = bare_loop(model, train.tensors, args.epochs, args.batch, 1e-3)
        torch.manual_seed(0)
        model = build_model(entry.net, problem, get_section(params, "physics"))
        cfg = TrainConfig(
            phases=(PhaseConfig(name="bench", epochs=args.epochs, losses={"nee_next": 1.0}),),
            batch_size=args.batch,
        )
        t0 = time.perf_counter()
        res = fit(model, train.tensors, val.tensors, cfg, target_std(problem), 0, "nee_next")
        wall = len(train) * args.epochs / (time.perf_counter() - t0)
        ours = res.samples_per_second
        n_params = sum(p.numel() for p in model.parameters())
        rows.append(
            [name, n_params, f"{bare:,.0f}", f"{ours:,.0f}", f"{ours / bare:.0%}", f"{wall:,.0f}"]
        )
    print(f"rows={len(train)} epochs={args.epochs} batch={args.batch} threads=1")
    print(
        tabulate(
            rows,
            headers=[
                "model",
                "params",
                "bare samples/s",
                "ours samples/s",
                "ours/bare",
                "ours incl. validation",
            ],
        )
    )


if __name__ == "__main__":
    main()
