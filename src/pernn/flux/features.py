"""features_flux: calendar features of each interval, in the site's local standard time.

Computed at ``time_reference`` of the interval (its middle by default, so the 00:00-00:30 row
has hour 0.25): ``hour_sin``/``hour_cos`` (24 h period), ``doy_sin``/``doy_cos`` (one year,
365 or 366 days), ``month`` (1..12), ``season`` (1 winter, 2 spring, 3 summer, 4 autumn by
meteorological season, shifted by six months south of the equator: the authors'
``(month % 12 + 3) // 3`` in the north) and, only if asked, ``day_of_week`` (0 = Monday).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pernn import schema
from pernn.flux.config import FeaturesConfig

_FRACTION = {"start": 0.0, "middle": 0.5, "end": 1.0}


def season_of_month(month: np.ndarray, latitude: float) -> np.ndarray:
    """1 winter (DJF in the north, JJA in the south), 2 spring, 3 summer, 4 autumn."""
    m = np.asarray(month, dtype=np.int64)
    if latitude < 0:
        m = (m + 5) % 12 + 1  # six months on: July in the south is January in the north
    return np.asarray((m % 12 + 3) // 3, dtype=np.int64)


def add_time_features(
    df: pd.DataFrame, latitude: float, cfg: FeaturesConfig | None = None
) -> pd.DataFrame:
    cfg = cfg or FeaturesConfig()
    out = df.copy()
    start, end = df[schema.TIMESTAMP_START], df[schema.TIMESTAMP_END]
    ref = start + (end - start) * _FRACTION[cfg.time_reference]
    hour = (ref.dt.hour + ref.dt.minute / 60.0 + ref.dt.second / 3600.0).to_numpy(dtype=float)
    days = np.where(ref.dt.is_leap_year, 366.0, 365.0)
    doy = (ref.dt.day_of_year.to_numpy(dtype=float) - 1.0 + hour / 24.0) / days
    out[schema.HOUR_SIN] = np.sin(2 * np.pi * hour / 24.0)
    out[schema.HOUR_COS] = np.cos(2 * np.pi * hour / 24.0)
    out[schema.DOY_SIN] = np.sin(2 * np.pi * doy)
    out[schema.DOY_COS] = np.cos(2 * np.pi * doy)
    month = ref.dt.month.to_numpy(dtype=np.int64)
    out[schema.MONTH] = month
    out[schema.SEASON] = season_of_month(month, latitude)
    if cfg.day_of_week:
        out[schema.DAY_OF_WEEK] = ref.dt.day_of_week.to_numpy(dtype=np.int64)
    out.attrs = dict(df.attrs)
    return out
