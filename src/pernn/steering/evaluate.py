"""Offline test metrics (held-out rows of the test tracks) and the aggregation of live episodes.

Test MAE: the steering command each network outputs on every ``test_stride``-th cleaned row of
the test tracks (both scenarios), clipped to [-1, 1] as the car would receive it, against the
expert's command. The intermediate variables (theta, l) of the physics models are kept with the
rows' scenario category for the report's distribution plots.

Aggregation: for one seed, a live metric is the mean over that seed's episodes of one
scenario (every test track once); the table then shows the mean ± sd over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from pernn import metrics
from pernn.report import seeds_stats
from pernn.steering import columns as sc
from pernn.steering.policy import NumpyNet

LIVE_METRICS = (
    "distance_m",
    "left_track",
    "laps",
    "jerk_rad_s3",
    "entropy",
    "on_policy_mae",
    "mean_speed_kmh",
)


def predict_rows(net: NumpyNet, test: pd.DataFrame, features: Sequence[str]) -> pd.DataFrame:
    """Per test row: the clipped command and (physics models) theta and l; chunked."""
    x = test[list(features)].to_numpy(np.float32)
    outs: dict[str, list[np.ndarray]] = {}
    for i in range(0, len(x), 65536):
        for k, v in net.forward(x[i : i + 65536]).items():
            outs.setdefault(k, []).append(v.reshape(-1))
    cat = {k: np.concatenate(v) for k, v in outs.items()}
    pred = pd.DataFrame(
        {
            sc.TRACK: test[sc.TRACK].astype(str).to_numpy(),
            sc.SCENARIO: test[sc.SCENARIO].astype(str).to_numpy(),
            sc.SCENARIO_CATEGORY: test[sc.SCENARIO_CATEGORY].astype(str).to_numpy(),
            "steer": test[sc.STEER].to_numpy(np.float32),
            "pred": np.clip(cat[net.output], -1.0, 1.0),
        }
    )
    if "theta" in cat:
        pred["theta_pred"] = cat["theta"]
        pred["lookahead_pred"] = cat["lookahead"]
        pred["theta_label"] = test[sc.THETA_LABEL].to_numpy(np.float32)
        pred["lookahead_label"] = test[sc.LOOKAHEAD_LABEL].to_numpy(np.float32)
    return pred


def test_metrics(pred: pd.DataFrame) -> tuple[dict[str, float], dict[str, float]]:
    """(``test/...`` metrics, MAE per test track)."""
    out = {
        "test/mae": metrics.mae(pred["steer"], pred["pred"]),
        "test/rmse": metrics.rmse(pred["steer"], pred["pred"]),
        "test/n_rows": float(len(pred)),
    }
    for scen, part in pred.groupby(sc.SCENARIO):
        out[f"test/mae_{str(scen).lower()}"] = metrics.mae(part["steer"], part["pred"])
    if "theta_pred" in pred:
        out["test/theta_mae_deg"] = math.degrees(
            metrics.mae(pred["theta_label"], pred["theta_pred"])
        )
        out["test/lookahead_mae_m"] = metrics.mae(pred["lookahead_label"], pred["lookahead_pred"])
    per_track = {str(t): metrics.mae(g["steer"], g["pred"]) for t, g in pred.groupby(sc.TRACK)}
    return out, per_track


def seed_live_summary(episodes: pd.DataFrame) -> dict[str, float]:
    """``<scenario>/<metric>`` = mean over one seed's episodes of that scenario."""
    out: dict[str, float] = {}
    for scen, part in episodes.groupby("scenario"):
        for m in LIVE_METRICS:
            if m in part:
                vals = part[m].to_numpy(dtype=np.float64)
                vals = vals[np.isfinite(vals)]
                out[f"{scen}/{m}"] = float(vals.mean()) if vals.size else math.nan
        out[f"{scen}/episodes"] = float(len(part))
    return out


def aggregate(per_seed: Mapping[int, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    stats = seeds_stats(list(per_seed.values()))
    for v in stats.values():
        v["n"] = float(len(per_seed))
    return stats


def per_track_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (driver, scenario, track): mean and sd over seeds of the live metrics."""
    keys = ["driver", "scenario", "track", "category"]
    g = episodes.groupby(keys)
    mean = g[list(LIVE_METRICS)].mean().add_suffix("_mean")
    sd = g[list(LIVE_METRICS)].std(ddof=1).add_suffix("_sd")
    n = g.size().rename("n_seeds")
    return pd.concat([mean, sd, n], axis=1).reset_index()


def flat(summary: Mapping[str, Mapping[str, float]]) -> dict[str, Any]:
    return {f"{k}_mean": v["mean"] for k, v in summary.items()} | {
        f"{k}_sd": v["sd"] for k, v in summary.items()
    }
