"""Benchmark: filling and scoring the artificial NEE gaps (the evaluate and score stages' work).

A generated two-year half-hourly table (``pernn.nee.synthetic``) with the default gap design of
params.yaml (``nee_gaps``: 5 placements per split and length, val and test), then per filler:
the time to fill every gap (a trained-size PERNN network in torch for the network modes, the
reference fillers as they are) and to score all fillers on the same points. Prints a table of
seconds and scored points per second (best of ``REPEATS``).
Run: ``.venv/bin/python benchmarks/nee_gapfill.py``.
"""

from __future__ import annotations

import pernn  # noqa: F401 - first: numpy and torch load with the pinned numerics

# isort: split
import logging
import time
from collections.abc import Callable

import pandas as pd
import torch

from pernn.config import get_section, load_params
from pernn.nee import config as nc
from pernn.nee import gaps as gapfill
from pernn.nee import scoring, synthetic
from pernn.nee.data import problem_spec, to_split
from pernn.nee.predictors import NeuralPredictor
from pernn.nn.registry import build_model

REPEATS = 3
DAYS = 730


def _best(fn: Callable[[], pd.DataFrame]) -> tuple[float, pd.DataFrame]:
    times, out = [], None
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    assert out is not None
    return min(times), out


def main() -> None:
    torch.set_num_threads(1)
    logging.getLogger("pernn.nee.gaps").setLevel(logging.ERROR)  # short splits: fewer long gaps
    params = load_params()
    table = synthetic.model_table(days=DAYS, seed=0)
    cfg = nc.load("nee_gaps", nc.GapsConfig, params)
    gaps = gapfill.index_gaps(table, gapfill.place_all(table, cfg))
    features = synthetic.FEATURES
    train = to_split(table[table["split"] == "train"], features)
    entry = nc.load_models(params)["pernn"]
    assert isinstance(entry, nc.NeuralEntry)
    torch.manual_seed(0)
    model = build_model(entry.net, problem_spec(train), get_section(params, "physics"))
    predictor = NeuralPredictor("pernn", model)
    nee_mean = float(train.tensors["nee_next"].mean())
    fillers: dict[str, Callable[[], pd.DataFrame]] = {
        f"pernn {mode}": (
            lambda mode=mode: gapfill.fill_gaps(predictor, table, gaps, features, nee_mean, mode)
        )
        for mode in ("rollout", "reco", "reco_cal")
    }
    fillers["mds"] = lambda: gapfill.fill_mds(table, gaps)
    fillers["lloyd_taylor"] = lambda: gapfill.fill_lloyd_taylor(table, gaps)
    fillers["lloyd_taylor_cal"] = lambda: gapfill.fill_lloyd_taylor(
        table, gaps, mode="cal", rb_base=4.0
    )
    fillers["persistence"] = lambda: gapfill.fill_persistence(table, gaps)
    n_points = sum(g.scored.size for g in gaps)
    longest = max(g.b - g.a for g in gaps)
    print(
        f"{DAYS} days, {len(gaps)} gaps ({cfg.replicates} placements x {sorted(cfg.splits)}), "
        f"{n_points:,} scored points, longest gap {longest:,} half-hours; best of {REPEATS}"
    )
    print(f"{'filler':<22}{'seconds':>10}{'points/s':>14}")
    fills = {}
    for name, fn in fillers.items():
        seconds, frame = _best(fn)
        key = scoring.FillerKey(name.replace(" ", ":"), 0 if name.startswith("pernn") else -1)
        fills[key] = frame
        print(f"{name:<22}{seconds:>10.2f}{n_points / seconds:>14,.0f}")
    seconds, _ = _best(lambda: scoring.score(fills))
    print(f"{'score (all fillers)':<22}{seconds:>10.2f}{n_points * len(fills) / seconds:>14,.0f}")


if __name__ == "__main__":
    main()
