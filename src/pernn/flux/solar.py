"""Potential (extraterrestrial, on a horizontal plane) radiation, as REddyProc computes it.

Formulas of REddyProc's ``fCalcSunPosition`` / ``fCalcExtRadiation`` / ``fCalcPotRadiation``
(after A. Cescatti's code and Lanini 2010):

- fractional year ``g = 2 pi (DoY - 1) / 365.24``;
- equation of time (hours) and solar declination (degrees) as Fourier series in ``g``;
- solar time = local standard time + (longitude / 15 - UTC offset) + equation of time;
- elevation ``asin(sin(decl) sin(lat) + cos(decl) cos(lat) cos(hour angle))``;
- extraterrestrial irradiance ``1366.1 W m-2`` times an eccentricity correction;
- potential radiation = irradiance * sin(elevation) when the sun is above the horizon, else 0.

REddyProc evaluates it at the middle of each half-hour (it shifts its time stamps by half a step
internally); :func:`potential_radiation_for_intervals` does the same from interval starts/ends.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

SOLAR_CONSTANT_W_M2 = 1366.1  # total solar irradiance used by REddyProc


def fractional_year_rad(doy: ArrayLike) -> FloatArray:
    return np.asarray(2.0 * np.pi * (np.asarray(doy, dtype=np.float64) - 1.0) / 365.24)


def equation_of_time_hours(doy: ArrayLike) -> FloatArray:
    """Equation of time (solar minus mean time) in hours."""
    g = fractional_year_rad(doy)
    return np.asarray(
        0.0072 * np.cos(g)
        - 0.0528 * np.cos(2 * g)
        - 0.0012 * np.cos(3 * g)
        - 0.1229 * np.sin(g)
        - 0.1565 * np.sin(2 * g)
        - 0.0041 * np.sin(3 * g)
    )


def solar_declination_rad(doy: ArrayLike) -> FloatArray:
    g = fractional_year_rad(doy)
    deg = (
        0.33281
        - 22.984 * np.cos(g)
        - 0.34990 * np.cos(2 * g)
        - 0.13980 * np.cos(3 * g)
        + 3.7872 * np.sin(g)
        + 0.03205 * np.sin(2 * g)
        + 0.07187 * np.sin(3 * g)
    )
    return np.asarray(np.deg2rad(deg))


def extraterrestrial_radiation(doy: ArrayLike) -> FloatArray:
    """Solar irradiance at the top of the atmosphere, normal to the beam (W m-2)."""
    g = fractional_year_rad(doy)
    return np.asarray(
        SOLAR_CONSTANT_W_M2
        * (
            1.00011
            + 0.034221 * np.cos(g)
            + 0.00128 * np.sin(g)
            + 0.000719 * np.cos(2 * g)
            + 0.000077 * np.sin(2 * g)
        )
    )


def solar_time_hours(
    doy: ArrayLike, hour: ArrayLike, lon_deg: float, utc_offset_hours: float
) -> FloatArray:
    """Local standard time (decimal hour) -> apparent solar time (decimal hour)."""
    return np.asarray(
        np.asarray(hour, dtype=np.float64)
        + (lon_deg / 15.0 - utc_offset_hours)
        + equation_of_time_hours(doy)
    )


def solar_elevation_rad(
    doy: ArrayLike,
    hour: ArrayLike,
    lat_deg: float,
    lon_deg: float,
    utc_offset_hours: float,
    use_solar_time: bool = True,
) -> FloatArray:
    """Solar elevation above the horizon (radians) at local standard time ``hour`` of ``doy``.

    ``use_solar_time=False`` skips the longitude and equation-of-time correction (REddyProc's
    ``useSolartime = FALSE``)."""
    sol_time = (
        solar_time_hours(doy, hour, lon_deg, utc_offset_hours)
        if use_solar_time
        else np.asarray(hour, dtype=np.float64)
    )
    hour_angle = (sol_time - 12.0) * np.pi / 12.0
    decl = solar_declination_rad(doy)
    lat = np.deg2rad(lat_deg)
    arg = np.sin(decl) * np.sin(lat) + np.cos(decl) * np.cos(lat) * np.cos(hour_angle)
    return np.asarray(np.arcsin(np.clip(arg, -1.0, 1.0)))


def potential_radiation(
    doy: ArrayLike,
    hour: ArrayLike,
    lat_deg: float,
    lon_deg: float,
    utc_offset_hours: float,
    use_solar_time: bool = True,
) -> FloatArray:
    """Potential radiation (W m-2) on a horizontal plane: 0 when the sun is below the horizon."""
    elev = solar_elevation_rad(doy, hour, lat_deg, lon_deg, utc_offset_hours, use_solar_time)
    return np.asarray(np.where(elev <= 0.0, 0.0, extraterrestrial_radiation(doy) * np.sin(elev)))


def solar_noon_local_hour(doy: ArrayLike, lon_deg: float, utc_offset_hours: float) -> FloatArray:
    """Local standard time (decimal hour) at which solar time is 12:00."""
    return np.asarray(12.0 - (lon_deg / 15.0 - utc_offset_hours) - equation_of_time_hours(doy))


def local_standard_time(timestamps: pd.Series, utc_offset_hours: float) -> pd.Series:
    """tz-aware timestamps -> naive local standard time (UTC + offset, no daylight saving).

    Naive input is taken to be in local standard time already."""
    ts = pd.Series(pd.to_datetime(timestamps))
    if ts.dt.tz is not None:
        ts = ts.dt.tz_convert("UTC").dt.tz_localize(None) + pd.Timedelta(hours=utc_offset_hours)
    return ts


def potential_radiation_for_intervals(
    timestamp_start: pd.Series,
    timestamp_end: pd.Series,
    lat_deg: float,
    lon_deg: float,
    utc_offset_hours: float,
    use_solar_time: bool = True,
) -> FloatArray:
    """Potential radiation at the middle of each interval (as REddyProc), W m-2."""
    start = local_standard_time(timestamp_start, utc_offset_hours)
    end = local_standard_time(timestamp_end, utc_offset_hours)
    mid = start + (end - start) / 2
    doy = mid.dt.day_of_year.to_numpy(dtype=np.float64)
    hour = (mid.dt.hour + mid.dt.minute / 60.0 + mid.dt.second / 3600.0).to_numpy(dtype=np.float64)
    return potential_radiation(doy, hour, lat_deg, lon_deg, utc_offset_hours, use_solar_time)
