import numpy as np
import pandas as pd
import pytest
from flux_helpers import table

from pernn import schema
from pernn.flux.config import FeaturesConfig
from pernn.flux.features import add_time_features, season_of_month


def test_hour_features_at_the_interval_middle_in_local_time():
    df = table(n=48, start="2017-02-20 00:00")  # UTC-8
    out = add_time_features(df, latitude=38.1)
    # 00:00-00:30 local: middle 00:15 = 0.25 h (in UTC it would be 08:15)
    assert out[schema.HOUR_SIN].iloc[0] == pytest.approx(np.sin(2 * np.pi * 0.25 / 24))
    assert out[schema.HOUR_COS].iloc[0] == pytest.approx(np.cos(2 * np.pi * 0.25 / 24))
    # 12:00-12:30 -> 12.25 h
    assert out[schema.HOUR_SIN].iloc[24] == pytest.approx(np.sin(2 * np.pi * 12.25 / 24))
    assert schema.DAY_OF_WEEK not in out.columns


def test_time_reference_start():
    out = add_time_features(table(n=2), 38.1, FeaturesConfig(time_reference="start"))
    assert out[schema.HOUR_SIN].iloc[0] == pytest.approx(0.0)
    assert out[schema.HOUR_COS].iloc[0] == pytest.approx(1.0)


def test_day_of_year_in_leap_and_normal_years():
    df = table(n=1, start="2016-07-01 00:00")  # 2016: leap year, 1 July = day 183
    out = add_time_features(df, 38.1)
    frac = (182 + 0.25 / 24) / 366
    assert out[schema.DOY_SIN].iloc[0] == pytest.approx(np.sin(2 * np.pi * frac))
    assert out[schema.DOY_COS].iloc[0] == pytest.approx(np.cos(2 * np.pi * frac))
    out = add_time_features(table(n=1, start="2017-07-01 00:00"), 38.1)
    frac = (181 + 0.25 / 24) / 365
    assert out[schema.DOY_SIN].iloc[0] == pytest.approx(np.sin(2 * np.pi * frac))


def test_month_season_and_hemispheres():
    months = np.arange(1, 13)
    north = season_of_month(months, 38.1)
    assert north.tolist() == [1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 1]
    assert (north == (months % 12 + 3) // 3).all()  # the authors' formula, in the north
    south = season_of_month(months, -33.0)
    assert south.tolist() == [3, 3, 4, 4, 4, 1, 1, 1, 2, 2, 2, 3]  # July is winter
    df = table(n=1, start="2016-07-15 10:00")
    assert add_time_features(df, -33.0)[schema.SEASON].iloc[0] == 1
    assert add_time_features(df, 48.7)[schema.MONTH].iloc[0] == 7


def test_day_of_week_only_when_asked():
    df = table(n=96, start="2017-02-20 00:00")  # a Monday
    out = add_time_features(df, 38.1, FeaturesConfig(day_of_week=True))
    assert out[schema.DAY_OF_WEEK].iloc[0] == 0 and out[schema.DAY_OF_WEEK].iloc[60] == 1


def test_rows_and_columns_are_kept():
    df = table(n=10)
    out = add_time_features(df, 38.1)
    pd.testing.assert_frame_equal(out[df.columns], df)
    assert out.attrs == df.attrs
