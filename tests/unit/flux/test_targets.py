"""Finite differences are per hour and never cross a gap."""

import numpy as np
import pandas as pd
import pytest
from flux_helpers import US_SLICE, site, table, with_partition_stub

from pernn import schema
from pernn.flux import clean
from pernn.flux.config import CleanConfig, IngestConfig, TargetsConfig
from pernn.flux.readers import read_flux_file
from pernn.flux.targets import add_targets


def small(n=6, step=30):
    df = table(n=n, step_minutes=step)
    df[schema.NEE] = [1.0, 2.0, 4.0, 7.0, 11.0, 16.0][:n]
    df[schema.TA] = [10.0, 10.5, 11.5, 11.0, 10.0, 9.0][:n]
    return df


def test_right_sided_differences_per_hour():
    out = add_targets(small())
    np.testing.assert_array_equal(out[schema.NEE_NEXT], [2, 4, 7, 11, 16, np.nan])
    # (NEE[t+1] - NEE[t]) / 0.5 h
    np.testing.assert_array_equal(out[schema.DNEE_DT], [2, 4, 6, 8, 10, np.nan])
    np.testing.assert_array_equal(out[schema.DTA_DT], [1, 2, -1, -2, -2, np.nan])
    np.testing.assert_array_equal(out[schema.TA_NEXT], [10.5, 11.5, 11, 10, 9, np.nan])
    assert out[schema.TARGET_VALID].tolist() == [True] * 5 + [False]


def test_never_across_a_missing_row():
    df = small().drop(index=[3]).reset_index(drop=True)  # 01:30 missing: rows 00:00..02:30
    out = add_targets(df)
    # row 01:00 (index 2) has no next row 30 min later: nothing is computed across the gap
    assert np.isnan(out.loc[2, schema.DNEE_DT]) and np.isnan(out.loc[2, schema.NEE_NEXT])
    assert np.isnan(out.loc[2, schema.DTA_DT]) and not out.loc[2, schema.TARGET_VALID]
    assert out.loc[3, schema.DNEE_DT] == (16 - 11) / 0.5  # 02:00 -> 02:30 is fine
    assert out.loc[1, schema.DNEE_DT] == (4 - 2) / 0.5


def test_never_across_a_missing_value():
    df = small()
    df.loc[2, schema.NEE] = np.nan
    out = add_targets(df)
    assert np.isnan(out.loc[1, schema.DNEE_DT]) and np.isnan(out.loc[2, schema.DNEE_DT])
    assert out.loc[1, schema.DTA_DT] == 2.0  # Ta is fine: its difference is kept
    assert out[schema.TARGET_VALID].tolist() == [True, False, False, True, True, False]


def test_valid_requires_can_be_narrowed():
    df = small()
    df.loc[2, schema.TA] = np.nan
    out = add_targets(df, TargetsConfig(valid_requires=(schema.NEE,)))
    assert out[schema.TARGET_VALID].tolist() == [True] * 5 + [False]


def test_per_hour_whatever_the_step():
    out = add_targets(small(step=60))
    np.testing.assert_array_equal(out[schema.DNEE_DT][:5], [1, 2, 3, 4, 5])


def test_is_night_next_and_not_across_gaps():
    df = with_partition_stub(small(), is_night=[True, True, False, True, True, True])
    out = add_targets(df.drop(index=[4]).reset_index(drop=True))
    assert out[schema.IS_NIGHT_NEXT].tolist() == [True, False, True, pd.NA, pd.NA]


def test_real_slice_after_cleaning_never_crosses_a_gap():
    raw = read_flux_file(US_SLICE, "US-Tw3", site(), IngestConfig())
    df, _ = clean.clean_table(raw, CleanConfig(), 30)
    out = add_targets(df)
    ts = out[schema.TIMESTAMP_START]
    # the slice has Ta missing at 2017-02-21 09:00: no Ta difference into or out of it
    gap = ts == pd.Timestamp("2017-02-21 09:00", tz=ts.dt.tz)
    before = ts == pd.Timestamp("2017-02-21 08:30", tz=ts.dt.tz)
    assert np.isnan(out.loc[gap, schema.TA]).all()
    assert out.loc[before | gap, schema.DTA_DT].isna().all()
    assert not out.loc[before | gap, schema.TARGET_VALID].any()
    # every valid target pairs two present values exactly one step apart
    valid = out[schema.TARGET_VALID].to_numpy()
    nxt = np.flatnonzero(valid) + 1
    assert (out[schema.NEE].to_numpy()[nxt] == out.loc[valid, schema.NEE_NEXT].to_numpy()).all()
    assert (ts.to_numpy()[nxt] - ts[valid].to_numpy() == np.timedelta64(30, "m")).all()
    n_expected = int(
        (
            out[schema.NEE].notna()
            & out[schema.NEE].shift(-1).notna()
            & out[schema.TA].notna()
            & out[schema.TA].shift(-1).notna()
        ).sum()
    )
    assert valid.sum() == n_expected > 100
    expected = (out[schema.NEE].shift(-1) - out[schema.NEE]) / 0.5
    np.testing.assert_allclose(out[schema.DNEE_DT], expected, equal_nan=True)


def test_keeps_attrs_and_rows():
    df = table(n=20)
    out = add_targets(df)
    assert len(out) == 20 and out.attrs == df.attrs
    assert out[schema.DNEE_DT].iloc[:-1].notna().all()
    assert out[schema.DNEE_DT].iloc[0] == pytest.approx(
        (df[schema.NEE].iloc[1] - df[schema.NEE].iloc[0]) * 2
    )
