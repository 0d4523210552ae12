"""From the processed flux tables to model tensors, and the problem description models need.

Batch keys (all ``float32``, one row per night half-hour ``t`` with a valid target):

=============  =========================================  =========================
key            meaning                                    unit
=============  =========================================  =========================
``x``          the configured drivers at ``t``             raw (normalised in model)
``nee_t``      observed NEE at ``t`` (the ODE's state)     µmol m-2 s-1
``ta_k``       air temperature at ``t``                    K
``nee_next``   target: NEE at ``t + 30 min``               µmol m-2 s-1
``dnee_dt``    label: right-sided difference of NEE        µmol m-2 s-1 per hour
``dta_dt``     label: right-sided difference of Tair       K per hour
``e0``/``rb``  labels from nighttime partitioning          K / µmol m-2 s-1 (NaN: none)
=============  =========================================  =========================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from pernn import io, schema
from pernn.errors import DataError
from pernn.nee.config import NeeDataConfig
from pernn.nn.registry import IntegratorSpec, ProblemSpec, Stats

SPLITS = ("train", "val", "test")
OUTPUT = "nee_next"
REQUIRED = (schema.NEE, schema.TA, schema.NEE_NEXT)
LABELS = {
    "nee_next": schema.NEE_NEXT,
    "dnee_dt": schema.DNEE_DT,
    "dta_dt": schema.DTA_DT,
    "e0": schema.E0,
    "rb": schema.RB,
}


def site_dir(cfg: NeeDataConfig) -> Path:
    return cfg.processed_dir / cfg.site


def read_split(
    cfg: NeeDataConfig, split: str, features: tuple[str, ...] | None = None
) -> pd.DataFrame:
    path = site_dir(cfg) / f"{split}.parquet"
    df = io.read_parquet(path)
    features = cfg.features if features is None else features
    missing = [c for c in (*features, *REQUIRED, *LABELS.values()) if c not in df.columns]
    if missing:
        raise DataError(path, f"missing columns {missing}", expected="the split_flux output")
    return df


def read_model_table(cfg: NeeDataConfig) -> pd.DataFrame:
    return io.read_parquet(site_dir(cfg) / "model_table.parquet")


@dataclass
class NeeSplit:
    """The rows of one split that a model can use, as a frame and as tensors."""

    frame: pd.DataFrame
    tensors: dict[str, Tensor]

    def __len__(self) -> int:
        return len(self.frame)


def usable_rows(df: pd.DataFrame, features: tuple[str, ...]) -> pd.Series:
    """Rows with every driver, NEE_t, Tair and the target present."""
    cols = [*features, *REQUIRED]
    return df[cols].notna().all(axis=1)


def to_split(df: pd.DataFrame, features: tuple[str, ...]) -> NeeSplit:
    keep = df.loc[usable_rows(df, features)].reset_index(drop=True)

    def col(name: str) -> Tensor:
        values = keep[name].to_numpy(np.float32, na_value=np.nan, copy=True)
        return torch.from_numpy(values).reshape(-1, 1)

    tensors = {
        "x": torch.from_numpy(
            keep[list(features)].to_numpy(np.float32, na_value=np.nan, copy=True)
        ),
        "nee_t": col(schema.NEE),
        "ta_k": col(schema.TA) + schema.ZERO_CELSIUS_K,
        **{key: col(column) for key, column in LABELS.items()},
    }
    return NeeSplit(keep, tensors)


def load_splits(
    cfg: NeeDataConfig,
    splits: tuple[str, ...] = SPLITS,
    features: tuple[str, ...] | None = None,
) -> dict[str, NeeSplit]:
    """The usable rows of each split for ``features`` (default ``cfg.features``): rows with
    every driver, NEE_t, Tair and the target present (training never opens the test file)."""
    features = cfg.features if features is None else features
    out = {}
    for split in splits:
        s = to_split(read_split(cfg, split, features), features)
        if len(s) == 0:
            raise DataError(
                site_dir(cfg) / f"{split}.parquet",
                "no usable rows (every row lacks a driver, NEE or the target)",
                expected=f"rows with {list(features)} present",
            )
        out[split] = s
    return out


def _stats(t: Tensor) -> Stats:
    arr = t.numpy().astype(np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    mean = np.nanmean(arr, axis=0)
    std = np.nanstd(arr, axis=0)
    mean = np.where(np.isfinite(mean), mean, 0.0)
    std = np.where(np.isfinite(std) & (std > 0), std, 1.0)
    return Stats(tuple(float(v) for v in mean), tuple(float(v) for v in std))


def problem_spec(train: NeeSplit) -> ProblemSpec:
    """Inputs and variables with training statistics; the Euler step is 30 min = 0.5 h."""
    t = train.tensors
    return ProblemSpec(
        inputs={"x": _stats(t["x"]), "nee_t": _stats(t["nee_t"])},
        variables={key: _stats(t[key]) for key in LABELS},
        output=OUTPUT,
        integrator=IntegratorSpec(state="nee_t", dt=schema.STEP_HOURS),
        context=("ta_k", "nee_t"),
    )


def target_std(problem: ProblemSpec) -> dict[str, float]:
    return {k: v.std[0] for k, v in problem.variables.items()}
