import numpy as np
import pandas as pd
import pytest
from flux_helpers import US_SLICE, raw_us_slice, site, table

from pernn import schema
from pernn.errors import DataError
from pernn.flux import clean
from pernn.flux.config import CleanConfig, DespikeConfig, IngestConfig, UstarFilterConfig
from pernn.flux.readers import read_flux_file


def us_slice():
    return read_flux_file(US_SLICE, "US-Tw3", site(), IngestConfig())


def test_grid_inserts_missing_rows_as_all_missing():
    df = table(n=48).drop(index=[10, 11, 30]).reset_index(drop=True)
    out, n = clean.regular_grid(df, 30)
    assert (n, len(out)) == (3, 48)
    assert (out[schema.TIMESTAMP_START].diff().iloc[1:] == pd.Timedelta("30min")).all()
    assert (out[schema.TIMESTAMP_END] - out[schema.TIMESTAMP_START] == pd.Timedelta("30min")).all()
    inserted = out.iloc[[10, 11, 30]]
    assert inserted[list(schema.FLUX_COLUMNS)].isna().all().all()
    assert inserted[schema.NEE_QC].isna().all() and out[schema.NEE_QC].dtype == "Int8"
    assert (out[schema.SITE_ID] == "US-Tw3").all()
    assert out[schema.TIMESTAMP_START].dtype == df[schema.TIMESTAMP_START].dtype
    assert out.attrs == df.attrs


def test_grid_refuses_duplicates_unsorted_and_off_grid():
    df = table(n=20)
    dup = pd.concat([df, df.iloc[[5]]]).sort_values(schema.TIMESTAMP_START, kind="stable")
    with pytest.raises(DataError, match=r"duplicated timestamps \(2 rows, e.g. 2016-06-01 02:30"):
        clean.regular_grid(dup.reset_index(drop=True), 30)
    with pytest.raises(DataError, match="not in increasing order"):
        clean.regular_grid(df.iloc[::-1].reset_index(drop=True), 30)
    off = df.copy()
    off.loc[7, schema.TIMESTAMP_START] += pd.Timedelta("5min")
    with pytest.raises(DataError, match=r"off the 30-minute grid \(1 row, e.g. 2016-06-01 03:35"):
        clean.regular_grid(off, 30)


def test_qc_filter_drops_exactly_the_flag_2_values_of_the_real_slice():
    raw = raw_us_slice()
    out, counts = clean.qc_filter(us_slice(), CleanConfig().qc_drop)
    expected = int((raw["FC"].notna() & (raw["FC_SSITC_TEST"] == 2)).sum())
    assert (
        counts[schema.NEE]
        == expected
        == 321 - int((raw["FC"].isna() & (raw["FC_SSITC_TEST"] == 2)).sum())
    )
    keep = raw["FC"].where(raw["FC_SSITC_TEST"] != 2)
    np.testing.assert_array_equal(out[schema.NEE].to_numpy(), keep.to_numpy())
    assert counts[schema.H] == int((raw["H"].notna() & (raw["H_SSITC_TEST"] == 2)).sum())


def test_qc_filter_keeps_flag_2_when_asked():
    df = us_slice()
    out, counts = clean.qc_filter(df, {schema.NEE_QC: ()})
    assert counts == {}
    pd.testing.assert_series_equal(out[schema.NEE], df[schema.NEE])


def test_negative_rg_and_range_filter():
    raw = raw_us_slice()
    out, n = clean.negative_rg_to_zero(us_slice())
    assert n == int((raw["SW_IN"] < 0).sum()) > 300
    assert out[schema.SW_IN].min() == 0.0
    out, counts = clean.range_filter(out)
    assert counts[schema.VPD] == 5  # the five slightly negative VPD values of 2017-03-03
    assert out[schema.VPD].min() >= 0


def test_double_differences():
    x = np.array([1.0, 2.0, 4.0, 7.0, np.nan, 1.0])
    d = clean.double_differences(x)
    assert np.isnan(d[0]) and np.isnan(d[-1])  # no neighbour on one side
    assert d[1] == (2 - 1) - (4 - 2) == -1.0
    assert d[2] == (4 - 2) - (7 - 4) == -1.0
    assert np.isnan(d[3]) and np.isnan(d[4])  # next to the missing value


def spiky_table(seed=1):
    df = table(n=48 * 13, seed=seed)  # one 13-day block
    rng = np.random.default_rng(seed)
    day = (df[schema.SW_IN] > 20).to_numpy()
    ts = df[schema.TIMESTAMP_START]
    hour = (ts.dt.hour + ts.dt.minute / 60).to_numpy()
    wave = np.clip(np.sin((hour - 6) / 12 * np.pi), 0, None) ** 2  # smooth at dawn and dusk
    noise = rng.normal(0, 1.0, len(df)) * (0.2 + 2.8 * wave)  # noisy days, quiet nights
    df[schema.NEE] = 4.0 - 14.0 * wave + noise
    return df, day


def deep_night_rows(df, picks):
    """Night rows whose neighbours are night too (their double difference is night only)."""
    rg = df[schema.SW_IN].to_numpy()
    dark = (rg == 0) & (np.roll(rg, 1) == 0) & (np.roll(rg, -1) == 0)
    return np.flatnonzero(dark)[picks]


def test_despike_finds_injected_spikes_day_and_night_separately():
    df, day = spiky_table()
    night_rows = deep_night_rows(df, [40, 90, 200])
    day_rows = np.flatnonzero(day)[[30, 120]]
    df.loc[night_rows, schema.NEE] += 1.5  # 7.5 sigma at night, but small against day noise
    df.loc[day_rows, schema.NEE] += 40.0
    cfg = DespikeConfig(enabled=True, z=4.0)
    mask = clean.spike_mask(df, schema.NEE, cfg, 30)
    spikes = set(night_rows) | set(day_rows)
    flagged = set(np.flatnonzero(mask))
    assert spikes <= flagged
    # a spike also shows in its neighbours' double differences (Papale's test flags them too);
    # anything else is a false positive, and there are hardly any on 624 rows
    near = {i + k for i in spikes for k in (-1, 0, 1)}
    assert len(flagged - near) <= 0.02 * len(df)


def test_despike_is_papale_formula_per_block_and_period():
    df, _ = spiky_table(seed=5)
    df = pd.concat([df, spiky_table(seed=6)[0].iloc[:200]], ignore_index=True)  # 2 blocks
    cfg = DespikeConfig(enabled=True, z=5.5, window_days=13)
    mask = clean.spike_mask(df, schema.NEE, cfg, 30)
    x = df[schema.NEE].to_numpy()
    d = np.full(len(x), np.nan)
    d[1:-1] = (x[1:-1] - x[:-2]) - (x[2:] - x[1:-1])
    expected = np.zeros(len(x), dtype=bool)
    block = np.arange(len(x)) // (13 * 48)
    is_day = df[schema.SW_IN].to_numpy() > 20
    for b in np.unique(block):
        for period in (True, False):
            rows = (block == b) & (is_day == period)
            md = np.nanmedian(d[rows])
            mad = np.nanmedian(np.abs(d[rows] - md))
            with np.errstate(invalid="ignore"):
                expected |= rows & ((d < md - 5.5 * mad / 0.6745) | (d > md + 5.5 * mad / 0.6745))
    np.testing.assert_array_equal(mask, expected)
    assert mask.sum() > 0


def test_despike_mixed_day_night_stats_would_miss_the_night_spikes():
    df, _ = spiky_table()
    night_rows = deep_night_rows(df, [40, 90, 200])
    df.loc[night_rows, schema.NEE] += 1.5
    one_period = df.assign(**{schema.SW_IN: 0.0})  # everything "night": pooled statistics
    pooled = clean.spike_mask(one_period, schema.NEE, DespikeConfig(enabled=True), 30)
    split = clean.spike_mask(df, schema.NEE, DespikeConfig(enabled=True), 30)
    assert split[night_rows].all()
    assert pooled[night_rows].sum() < len(night_rows)  # day noise hides night spikes


def test_despike_leaves_a_smooth_series_alone():
    df = table(n=48 * 13)
    df[schema.NEE] = np.sin(np.arange(len(df)) / 10)
    out, counts = clean.despike(df, DespikeConfig(enabled=True), 30)
    assert counts == {schema.NEE: 0}
    assert out[schema.NEE].notna().all()


def test_fixed_ustar_filter_only_at_night():
    df = table(n=96)
    df[schema.USTAR] = np.where(np.arange(96) % 2 == 0, 0.05, 0.4)
    df.loc[0, schema.USTAR] = np.nan
    out, rep = clean.ustar_filter(df, UstarFilterConfig(method="fixed", threshold=0.1))
    night = (df[schema.SW_IN] < 10).to_numpy()
    low = (df[schema.USTAR] < 0.1).to_numpy()
    assert rep["n"] == int((night & low).sum()) > 0
    assert out.loc[night & low, schema.NEE].isna().all()
    assert out.loc[~(night & low), schema.NEE].notna().all()  # day, high u*, missing u* kept
    assert rep["thresholds_m_s"] == {"2016": 0.1}


def test_moving_point_threshold_recovers_the_plateau():
    rng = np.random.default_rng(3)
    n = 48 * 365
    df = table(n=n, start="2015-01-01 00:00", seed=3)
    df[schema.SW_IN] = 0.0  # all night
    df[schema.TA] = rng.uniform(0, 25, n)
    df[schema.USTAR] = rng.uniform(0.02, 0.8, n)
    true_thr = 0.3
    resp = 2.0 * np.exp(0.07 * df[schema.TA])
    df[schema.NEE] = resp * np.minimum(1.0, df[schema.USTAR] / true_thr) + rng.normal(0, 0.2, n)
    thr = clean.moving_point_thresholds(df, UstarFilterConfig(method="moving_point"))
    assert thr[2015] == pytest.approx(true_thr, abs=0.05)
    out, rep = clean.ustar_filter(df, UstarFilterConfig(method="moving_point"))
    assert rep["thresholds_m_s"]["2015"] == pytest.approx(thr[2015])
    assert out[schema.NEE].isna().sum() == int((df[schema.USTAR] < thr[2015]).sum())


def test_moving_point_without_enough_data_falls_back_to_the_fixed_threshold():
    df = table(n=96)
    thr = clean.moving_point_thresholds(df, UstarFilterConfig(method="moving_point"))
    assert thr == {2016: None}
    _, rep = clean.ustar_filter(df, UstarFilterConfig(method="moving_point", threshold=0.15))
    assert rep["thresholds_m_s"] == {"2016": 0.15}


def test_clean_table_counts_each_rule_on_the_real_slice():
    raw = raw_us_slice()
    df = us_slice().drop(index=[100, 101]).reset_index(drop=True)
    out, rep = clean.clean_table(df, CleanConfig(), 30, "x.csv")
    assert rep["rows_in"] == 670 and rep["grid"] == {"rows_inserted": 2, "rows_out": 672}
    assert rep["negative_rg_to_zero"] == int((raw["SW_IN"].drop(index=[100, 101]) < 0).sum())
    assert rep["range"][schema.VPD] == 5
    assert rep["despike"] == {} and rep["ustar"]["method"] == "none"
    nee = raw["FC"].where(raw["FC_SSITC_TEST"] != 2)
    nee[[100, 101]] = np.nan
    np.testing.assert_array_equal(out[schema.NEE].to_numpy(), nee.to_numpy())
    assert rep["coverage"][schema.NEE] == pytest.approx(nee.notna().mean())
    assert out.attrs == df.attrs
