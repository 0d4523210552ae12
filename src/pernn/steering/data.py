"""From the split tables to model tensors, and the problem description the networks need.

Batch keys (``float32``, one row per robot tick of the selected episodes):

===============  ============================================================  ==============
key              meaning                                                       unit
===============  ============================================================  ==============
``x``            the configured features (default: the paper's 65)             raw
``steer``        target: the expert's steering command                          [-1, 1]
``theta``        heuristic heading of the look-ahead point (Phase I label)      rad, + right
``lookahead``    heuristic look-ahead distance (Phase I label)                  m
``steer_pp``     pure pursuit on the heuristic labels (the PINN's physics       [-1, 1]
                 target; the same physics block as the models)
``is_d1``        1 on empty-road episodes (D1), the Phase I rows               0/1
``phase2_rows``  1 on the rows of the steering loss (D2, or D1 and D2)          0/1
``empty_road``   1 when no opponent is within 200 m (per row)                  0/1
===============  ============================================================  ==============

Scalers are the models' :class:`~pernn.nn.pernn.Normalizer` buffers, fitted here on the
training rows of the model's own training set only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from pernn import io
from pernn.errors import DataError
from pernn.nn.physics import build_physics
from pernn.nn.registry import ProblemSpec, Stats
from pernn.steering import columns as sc
from pernn.steering.config import Phase2Data
from pernn.steering.features import IS_D1, IS_D2

OUTPUT = "steer"
VARIABLES = ("steer", "theta", "lookahead", "steer_pp")
PHASE2 = "phase2_rows"


@dataclass
class SteeringSplit:
    frame: pd.DataFrame  # ids and labels of the rows (no features)
    tensors: dict[str, Tensor]

    def __len__(self) -> int:
        return len(self.frame)


def read_split(
    processed_dir: Path, split: str, features: Sequence[str], tracks: Sequence[str] | None = None
) -> pd.DataFrame:
    path = Path(processed_dir) / f"{split}.parquet"
    cols = [*sc.ID_COLUMNS, sc.TIME, sc.NOISE, *features, sc.STEER, sc.THETA_LABEL]
    cols += [sc.LOOKAHEAD_LABEL, sc.EMPTY_ROAD, IS_D1, IS_D2, sc.SCENARIO_CATEGORY]
    cols += [c for c in sc.TRACK_FINDERS + sc.OPPONENTS if c not in cols]
    cols = list(dict.fromkeys(cols))
    import pyarrow.parquet as pq

    if path.exists():
        have = set(pq.read_schema(path).names)
        missing = [c for c in cols if c not in have]
        if missing:
            raise DataError(
                path, f"missing columns {missing[:5]}", expected="the split_steering output"
            )
    df = io.read_parquet(path, columns=cols)
    if tracks is not None:
        df = df[df[sc.TRACK].isin(list(tracks))]
        absent = sorted(set(tracks) - set(df[sc.TRACK].astype(str)))
        if absent:
            raise DataError(
                path, f"no rows for tracks {absent}", expected=f"rows in split {split}"
            )
    return df.reset_index(drop=True)


def stride_rows(df: pd.DataFrame, stride: int) -> pd.DataFrame:
    """Every ``stride``-th tick of each episode (by the original tick number)."""
    if stride <= 1:
        return df
    return df[df[sc.TICK].to_numpy() % stride == 0].reset_index(drop=True)


def physics_label(
    theta: Tensor, lookahead: Tensor, physics_params: Mapping[str, Mapping[str, Any]]
) -> Tensor:
    """Pure pursuit of the heuristic labels, through the same block the models use."""
    (entry,) = physics_params.values()
    params = dict(entry)
    block = build_physics(str(params.pop("kind")), params)
    with torch.no_grad():
        out: Tensor = block({"theta": theta, "lookahead": lookahead})
    return out.to(torch.float32)


def to_split(
    df: pd.DataFrame,
    features: Sequence[str],
    physics_params: Mapping[str, Mapping[str, Any]],
    phase2_data: Phase2Data = "d1+d2",
) -> SteeringSplit:
    def col(name: str) -> Tensor:
        return torch.from_numpy(df[name].to_numpy(np.float32, copy=True)).reshape(-1, 1)

    x = torch.from_numpy(df[list(features)].to_numpy(np.float32, copy=True))
    bad = ~torch.isfinite(x).all(dim=1)
    if bool(bad.any()):
        raise DataError(None, "non-finite features", n_rows=int(bad.sum()))
    theta, lookahead = col(sc.THETA_LABEL), col(sc.LOOKAHEAD_LABEL)
    is_d1, is_d2 = col(IS_D1), col(IS_D2)
    tensors = {
        "x": x,
        "steer": col(sc.STEER),
        "theta": theta,
        "lookahead": lookahead,
        "steer_pp": physics_label(theta, lookahead, physics_params),
        "is_d1": is_d1,
        "empty_road": col(sc.EMPTY_ROAD),
        PHASE2: is_d2 if phase2_data == "d2" else torch.ones_like(is_d1),
    }
    keep = [c for c in df.columns if c not in set(features)]
    return SteeringSplit(df[keep], tensors)


def _stats(t: Tensor) -> Stats:
    arr = t.numpy().astype(np.float64)
    arr = arr[:, None] if arr.ndim == 1 else arr
    mean, std = arr.mean(axis=0), arr.std(axis=0)
    std = np.where(np.isfinite(std) & (std > 0), std, 1.0)
    return Stats(tuple(float(v) for v in mean), tuple(float(v) for v in std))


def problem_spec(train: SteeringSplit) -> ProblemSpec:
    t = train.tensors
    return ProblemSpec(
        inputs={"x": _stats(t["x"])},
        variables={k: _stats(t[k]) for k in VARIABLES},
        output=OUTPUT,
    )


def target_std(problem: ProblemSpec) -> dict[str, float]:
    return {k: v.std[0] for k, v in problem.variables.items()}
