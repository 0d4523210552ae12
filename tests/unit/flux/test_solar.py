"""Potential radiation as REddyProc's fCalcPotRadiation."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pernn.flux import solar

LAT, LON, TZ = 38.1159, -121.6467, -8.0  # US-Tw3, local standard time UTC-8


def test_zero_at_local_midnight_all_year() -> None:
    doy = np.arange(1, 366)
    for hour in (0.0, 0.25, 23.75):
        assert np.all(solar.potential_radiation(doy, hour, LAT, LON, TZ) == 0.0)


def test_polar_night_is_zero_all_day() -> None:
    hours = np.arange(0, 24, 0.25)
    assert np.all(solar.potential_radiation(172, hours, -75.0, 0.0, 0.0) == 0.0)
    assert np.all(solar.potential_radiation(172, hours, 80.0, 0.0, 0.0) > 0.0)  # midnight sun


@pytest.mark.parametrize(
    ("doy", "eot_minutes"),
    [(45, -14.2), (307, 16.4)],  # textbook equation of time: mid-February and early November
)
def test_equation_of_time_and_solar_noon(doy: int, eot_minutes: float) -> None:
    assert solar.equation_of_time_hours(doy) * 60 == pytest.approx(eot_minutes, abs=0.6)
    noon = float(solar.solar_noon_local_hour(doy, LON, TZ))
    # longitude -121.6467 is 6.6 min west of the UTC-8 meridian (-120)
    assert noon == pytest.approx(12.0 + 6.588 / 60 - eot_minutes / 60, abs=0.6 / 60)
    hours = np.arange(10.0, 14.0, 1.0 / 600)
    peak = hours[np.argmax(solar.potential_radiation(doy, hours, LAT, LON, TZ))]
    assert peak == pytest.approx(noon, abs=1.0 / 60)


def test_daily_maximum_vs_textbook() -> None:
    # Duffie & Beckman: G_on = 1367 (1 + 0.033 cos(360 n / 365)); at solar noon on 21 June the
    # zenith angle is lat - 23.45 deg -> about 1279.5 W m-2 at 38.1159 N
    n = 172
    g_on = 1367.0 * (1 + 0.033 * np.cos(np.deg2rad(360 * n / 365)))
    textbook = g_on * np.cos(np.deg2rad(LAT - 23.45))
    hours = np.arange(0, 24, 1.0 / 60)
    assert solar.potential_radiation(n, hours, LAT, LON, TZ).max() == pytest.approx(
        textbook, rel=0.005
    )
    # equator at the March equinox: sun near the zenith, about the solar constant
    equator = solar.potential_radiation(80, hours, 0.0, 0.0, 0.0).max()
    assert equator == pytest.approx(1366.1 * 1.0, rel=0.01)


def test_local_time_without_solar_correction() -> None:
    hours = np.arange(10.0, 14.0, 1.0 / 600)
    rad = solar.potential_radiation(172, hours, LAT, LON, TZ, use_solar_time=False)
    assert hours[np.argmax(rad)] == pytest.approx(12.0, abs=1.0 / 60)


def test_intervals_are_evaluated_at_their_midpoint_and_tz_is_respected() -> None:
    start = pd.Series(pd.date_range("2015-06-21 03:00", periods=42, freq="30min", tz="Etc/GMT+8"))
    end = start + pd.Timedelta(minutes=30)
    got = solar.potential_radiation_for_intervals(start, end, LAT, LON, TZ)
    hours = 3.0 + 0.5 * np.arange(42) + 0.25
    np.testing.assert_allclose(got, solar.potential_radiation(172, hours, LAT, LON, TZ))
    # the same instants given in UTC give the same radiation
    got_utc = solar.potential_radiation_for_intervals(
        start.dt.tz_convert("UTC"), end.dt.tz_convert("UTC"), LAT, LON, TZ
    )
    np.testing.assert_allclose(got_utc, got)
    assert got[0] == 0.0 and got[18] > 1200.0  # 03:00-03:30 dark; 12:00-12:30 near the peak
