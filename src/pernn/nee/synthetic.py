"""Generated flux tables in the processed-data layout, with known respiration physics.

Used by tests and benchmarks of the NEE stages: a regular half-hourly grid with a diurnal and
seasonal air-temperature cycle, radiation by day, and night NEE that follows Lloyd-Taylor with
known E0 and rb (plus noise and gaps). Columns follow ``pernn.schema`` and ``docs/flux.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pernn import io, schema

FEATURES = (
    schema.TA,
    schema.SW_IN,
    schema.VPD,
    schema.RH,
    schema.TS1,
    schema.HOUR_SIN,
    schema.HOUR_COS,
)


def lloyd_taylor(e0: np.ndarray, rb: np.ndarray, t_k: np.ndarray) -> np.ndarray:
    t0, tref = schema.LLOYD_TAYLOR_T0_K, schema.LLOYD_TAYLOR_TREF_K
    return rb * np.exp(e0 * (1.0 / (tref - t0) - 1.0 / (t_k - t0)))


def model_table(
    start: str = "2015-01-01",
    days: int = 360,
    seed: int = 0,
    e0: float = 140.0,
    rb: float = 4.0,
    noise: float = 0.3,
    missing: float = 0.15,
) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    n = days * 48
    ts = pd.date_range(start, periods=n, freq="30min", tz="Etc/GMT+8")
    hours = ts.hour.to_numpy() + ts.minute.to_numpy() / 60.0
    doy = ts.day_of_year.to_numpy()
    season = 10 * np.sin(2 * np.pi * (doy - 110) / 365.0)
    diurnal = -np.cos(2 * np.pi * (hours - 3) / 24.0)
    ta = 12 + season + 5 * diurnal + np.cumsum(rng.normal(0, 0.05, n))
    sw = np.clip(900 * np.sin(np.pi * (hours - 6) / 12.0), 0, None)
    is_night = sw < 1.0
    vpd = np.clip(3 + 0.6 * (ta - 10) + rng.normal(0, 0.5, n), 0, None)
    rh = np.clip(90 - 2 * vpd + rng.normal(0, 2, n), 5, 100)
    ts1 = 12 + 0.8 * season + 1.5 * np.roll(diurnal, 4)
    rb_t = rb * (1 + 0.2 * np.sin(2 * np.pi * doy / 365.0))
    reco = lloyd_taylor(np.full(n, e0), rb_t, ta + schema.ZERO_CELSIUS_K)
    nee = reco - 0.02 * sw * (1 + 0.3 * np.sin(2 * np.pi * doy / 365.0))
    nee = nee + rng.normal(0, noise, n)
    nee[rng.random(n) < missing] = np.nan
    df = pd.DataFrame(
        {
            schema.TIMESTAMP_START: ts,
            schema.TIMESTAMP_END: ts + pd.Timedelta(minutes=30),
            schema.SITE_ID: "SYN",
            schema.NEE: nee,
            schema.TA: ta,
            schema.SW_IN: sw,
            schema.VPD: vpd,
            schema.RH: rh,
            schema.TS1: ts1,
            schema.IS_NIGHT: is_night,
            schema.E0: e0 + rng.normal(0, 5, n),
            schema.RB: rb_t,
            schema.RECO: reco,
            schema.HOUR_SIN: np.sin(2 * np.pi * hours / 24),
            schema.HOUR_COS: np.cos(2 * np.pi * hours / 24),
        }
    )
    nxt = df[schema.NEE].shift(-1)
    ta_next = df[schema.TA].shift(-1)
    df[schema.NEE_NEXT] = nxt
    df[schema.TA_NEXT] = ta_next
    df[schema.DNEE_DT] = (nxt - df[schema.NEE]) / schema.STEP_HOURS
    df[schema.DTA_DT] = (ta_next - df[schema.TA]) / schema.STEP_HOURS
    df[schema.TARGET_VALID] = df[[schema.NEE, schema.NEE_NEXT]].notna().all(axis=1)
    frac = np.arange(n) / n
    df[schema.SPLIT] = np.select([frac < 0.6, frac < 0.8], ["train", "val"], "test")
    df["in_model_subset"] = df[schema.IS_NIGHT] & df[schema.TARGET_VALID]
    return df


def write_processed(root: Path, site: str = "SYN", **kwargs: float | int | str) -> Path:
    """Write model_table/train/val/test parquet files under ``root/site``; return that folder."""
    df = model_table(**kwargs)  # type: ignore[arg-type]
    out = root / site
    io.write_parquet(df, out / "model_table.parquet")
    for split in ("train", "val", "test"):
        part = df[(df[schema.SPLIT] == split) & df["in_model_subset"]].reset_index(drop=True)
        io.write_parquet(part, out / f"{split}.parquet")
    return out
