"""Tuning throughput: trials per minute with 1 and 2 workers, on sqlite and on PostgreSQL.

A fixed small search: the FCNN of params.yaml on generated NEE data (``pernn.nee.synthetic``),
a fixed number of epochs (no early stopping, no pruning) and only the learning rate searched,
so every trial does the same work; MLflow logging on (one nested run per trial, as in the
stages). Each configuration gets fresh databases (PostgreSQL: a throwaway server on 127.0.0.1,
``pernn.tune.postgres``). Prints, per storage and worker count:

- wall: trials / wall time of the whole ``tune()`` call (worker start-up included: a worker
  process imports torch and MLflow, about 3 s);
- steady: trials / (last trial end - first trial start), from Optuna's timestamps;

and the scaling ratio (2 workers / 1 worker) of each. Measured on the 2-core development VM
(2026-12-14, a light editing session beside it), 24 trials of ~0.8 s, 30 epochs:

    storage       workers  trials  wall s  trial s (mean)  trials/min (wall)  trials/min (steady)
    sqlite              1      24   22.09            0.75              65.18                75.09
    sqlite              2      24   16.90            0.84              85.19               134.11
    postgresql          1      24   22.75            0.83              63.31                67.24
    postgresql          2      24   20.69            1.02              69.60               105.44

    scaling 2 / 1 workers: sqlite 1.31 (wall), 1.79 (steady); postgresql 1.10 (wall), 1.57
    (steady). Wall time includes ~3 s of worker start-up per process, which dominates studies
    this short; two workers on two cores cannot exceed 2x.

    .venv/bin/python benchmarks/tune_scaling.py [--trials 24] [--epochs 30] [--no-postgres]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import logging
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import optuna
from tabulate import tabulate

from pernn.config import load_params
from pernn.nee import synthetic
from pernn.tune.casestudy import load_case_study
from pernn.tune.postgres import TempPostgres, find_bin_dir
from pernn.tune.study import tune


def bench_params(root: Path, trials: int, epochs: int) -> dict[str, Any]:
    params = copy.deepcopy(load_params())
    params["nee_data"] = {
        "site": "SYN",
        "processed_dir": str(root),
        "features": list(synthetic.FEATURES),
    }
    params["train_nee"]["seeds"] = [0]
    params["train_nee"]["log_model"] = False
    params["train_nee"]["schedules"]["fcnn"] = [
        {"name": "fit", "epochs": epochs, "trainable": ["all"], "losses": {"nee_next": 1.0}}
    ]
    params["tracking"] = {"uri": "sqlite:///unused.db", "enabled": True}
    params["tune"].update(heartbeat_s=5, grace_s=30, poll_s=0.2)
    params["tune_nee"].update(
        n_trials=trials,
        enqueue_default=False,
        sampler={"kind": "random"},
        pruner={"kind": "none"},
        spaces={
            "fcnn": {
                "lr": {
                    "type": "float",
                    "low": 1e-4,
                    "high": 1e-2,
                    "log": True,
                    "targets": ["train.lr"],
                }
            }
        },
    )
    return params


@contextlib.contextmanager
def storages(kind: str, tmp: Path, tag: str) -> Iterator[tuple[str, str]]:
    if kind == "sqlite":
        yield f"sqlite:///{tmp / f'optuna_{tag}.db'}", f"sqlite:///{tmp / f'mlflow_{tag}.db'}"
        return
    with TempPostgres(databases=("optuna", "mlflow")) as pg:
        yield pg.url("optuna"), pg.url("mlflow")


def run_one(params: dict[str, Any], kind: str, workers: int, tmp: Path) -> dict[str, Any]:
    with storages(kind, tmp, f"{kind}{workers}") as (optuna_url, mlflow_url):
        os.environ["MLFLOW_TRACKING_URI"] = mlflow_url  # workers inherit it
        case = load_case_study("nee", params)
        t0 = time.perf_counter()
        tune(
            case, "fcnn", tmp / f"tuned_{kind}{workers}.yaml", storage=optuna_url, workers=workers
        )
        wall = time.perf_counter() - t0
        study = optuna.load_study(study_name=case.study_name("fcnn"), storage=optuna_url)
        done = [t for t in study.trials if t.state.name == "COMPLETE"]
        start = min(t.datetime_start for t in done if t.datetime_start)
        end = max(t.datetime_complete for t in done if t.datetime_complete)
        steady = (end - start).total_seconds()
        mean = sum(
            (t.datetime_complete - t.datetime_start).total_seconds()
            for t in done
            if t.datetime_complete and t.datetime_start
        ) / len(done)
    return {
        "storage": kind,
        "workers": workers,
        "trials": len(done),
        "wall s": wall,
        "trial s (mean)": mean,
        "trials/min (wall)": 60 * len(done) / wall,
        "trials/min (steady)": 60 * len(done) / steady,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    ap.add_argument("--trials", type=int, default=24)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--no-postgres", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    kinds = ["sqlite"]
    if not args.no_postgres:
        if find_bin_dir() is None:
            print("no PostgreSQL binaries: sqlite only")
        else:
            kinds.append("postgresql")
    rows = []
    with tempfile.TemporaryDirectory(prefix="pernn-bench-tune-") as d:
        tmp = Path(d)
        synthetic.write_processed(tmp / "data", site="SYN", days=200, seed=3)
        params = bench_params(tmp / "data", args.trials, args.epochs)
        for kind in kinds:
            for workers in (1, 2):
                rows.append(run_one(params, kind, workers, tmp))
                print(f"  {kind} x{workers}: {rows[-1]['trials/min (wall)']:.1f} trials/min")
    print(tabulate(rows, headers="keys", floatfmt=".2f"))
    for kind in kinds:
        one, two = (
            next(r for r in rows if r["storage"] == kind and r["workers"] == w) for w in (1, 2)
        )
        wall = two["trials/min (wall)"] / one["trials/min (wall)"]
        steady = two["trials/min (steady)"] / one["trials/min (steady)"]
        print(f"{kind}: 2-worker scaling ratio {wall:.2f} (wall), {steady:.2f} (steady)")


if __name__ == "__main__":
    main()
