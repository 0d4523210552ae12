"""Nighttime partitioning on generated data with known E0 and rb."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from pernn import schema
from pernn.errors import DataError
from pernn.flux import lloyd_taylor as lt
from pernn.flux import partition as part
from pernn.flux.partition_config import PartitionConfig
from pernn.flux.solar import potential_radiation_for_intervals

SITE = schema.SiteMeta("XX-Syn", 38.1159, -121.6467, -8.0)
TZ = "Etc/GMT+8"  # UTC-8, local standard time
E0_TRUE = 150.0
NOISE = 0.06  # relative noise (1 sd) of the half-hourly fluxes


def rb_true(doy: np.ndarray) -> np.ndarray:
    return 3.5 + 1.0 * np.sin(2 * np.pi * (doy - 80) / 365)


def make_table(years: tuple[int, ...] = (2015,), seed: int = 0) -> pd.DataFrame:
    """Half-hourly table in the canonical schema: Lloyd-Taylor respiration with known E0 and a
    seasonal rb, seasonal + diurnal + synoptic temperature, 6 % noise (1 sd), random and
    block gaps."""
    rng = np.random.default_rng(seed)
    start = pd.date_range(f"{years[0]}-01-01", f"{years[-1]}-12-31 23:30", freq="30min", tz=TZ)
    n = len(start)
    doy = start.day_of_year.to_numpy(dtype=float)
    hour = (start.hour + start.minute / 60).to_numpy(dtype=float)
    weather = np.zeros(n)
    steps = rng.normal(0.0, 0.12, n)
    for i in range(1, n):  # AR(1), decorrelates over ~3 days
        weather[i] = 0.986 * weather[i - 1] + steps[i]
    ta = (
        14.0
        + 9.0 * np.sin(2 * np.pi * (doy - 110) / 365)
        + 5.0 * np.sin(2 * np.pi * (hour - 9) / 24)
        + weather
    )
    s_start = pd.Series(start)
    s_end = s_start + pd.Timedelta(minutes=30)
    potrad = potential_radiation_for_intervals(s_start, s_end, *_coords())
    rg = np.clip(0.75 * potrad + rng.normal(0, 3, n), 0, None)
    reco = lt.respiration(rb_true(doy), E0_TRUE, ta + schema.ZERO_CELSIUS_K)
    gpp = 18.0 * potrad / 1000.0
    nee = reco - gpp + rng.normal(0.0, 1.0, n) * NOISE * reco
    nee[rng.random(n) < 0.4] = np.nan  # random gaps
    nee[(doy >= 200) & (doy < 212)] = np.nan  # a 12-day gap
    df = pd.DataFrame(
        {
            schema.TIMESTAMP_START: s_start,
            schema.TIMESTAMP_END: s_end,
            schema.NEE: nee,
            schema.TA: ta,
            schema.SW_IN: rg,
            "reco_true": reco,
            "rb_true": rb_true(doy),
        }
    )
    df.attrs["site"] = dataclasses.asdict(SITE)
    return df


def _coords() -> tuple[float, float, float]:
    return SITE.latitude, SITE.longitude, SITE.utc_offset_hours


@pytest.fixture(scope="module")
def one_year() -> pd.DataFrame:
    return make_table((2015,))


@pytest.fixture(scope="module")
def result(one_year: pd.DataFrame) -> part.PartitionResult:
    return part.partition_nee(one_year, SITE, PartitionConfig(), "synthetic.parquet")


def test_recovers_known_e0_and_rb(result: part.PartitionResult) -> None:
    out = result.table
    block = result.summary["blocks"]["2015"]
    assert block["e0_k"] == pytest.approx(E0_TRUE, rel=0.05)
    assert block["e0_source"] == "fit_year"
    rel_err = np.abs(out[schema.RB] / out["rb_true"] - 1)
    assert np.nanmedian(rel_err) < 0.05
    assert block["rb_median_umol_m2_s"] == pytest.approx(np.median(out["rb_true"]), rel=0.05)
    ok = out[schema.RECO].notna()
    assert np.corrcoef(out.loc[ok, schema.RECO], out.loc[ok, "reco_true"])[0, 1] > 0.95
    gpp = out[schema.RECO] - out[schema.NEE]
    np.testing.assert_allclose(out[schema.GPP], gpp, equal_nan=True)


def test_output_columns_flags_and_window_table(result: part.PartitionResult) -> None:
    out = result.table
    for col in (schema.E0, schema.RB, schema.RECO, schema.GPP, schema.IS_NIGHT, schema.SW_IN_POT):
        assert col in out.columns
    assert set(out[schema.E0_SOURCE].unique()) == {"fit_year"}
    assert set(out[schema.RB_SOURCE].unique()) <= {
        "window_fit",
        "interpolated",
        "extrapolated_nearest",
    }
    # the first rows lie before the first rb window's anchor, the last after the last one
    assert out[schema.RB_SOURCE].iloc[0] == "extrapolated_nearest"
    assert out[schema.RB_SOURCE].iloc[-1] == "extrapolated_nearest"
    n_anchor = int((out[schema.RB_SOURCE] == "window_fit").sum())
    rb_windows = result.windows[result.windows["kind"] == "rb"]
    assert n_anchor == int((rb_windows["status"] == "ok").sum())
    e0_windows = result.windows[result.windows["kind"] == "e0"]
    # REddyProc 1.3.3 sMRFluxPartition's window grid (docs/partitioning.md): window middles
    # 8, 13, ..., <= 365 -> 72 windows; rb: 4, 8, ..., 364 -> 91
    assert len(e0_windows) == 72 and len(rb_windows) == 91
    assert int(e0_windows["used"].sum()) == 3
    used = e0_windows[e0_windows["used"]]
    accepted = e0_windows[e0_windows["status"] == "accepted"]
    assert used["e0_se_k"].max() <= accepted["e0_se_k"].nsmallest(3).max()
    assert result.summary["blocks"]["2015"]["e0_k"] == pytest.approx(
        round(used["e0_k"].mean(), 2), abs=1e-9
    )
    # rb windows inside the 12-day gap (day of year 200-211) have no points
    in_gap = rb_windows[(rb_windows["day_start"] >= 200) & (rb_windows["day_end"] <= 210)]
    assert len(in_gap) >= 1 and (in_gap["status"] == "too_few_points").all()
    assert (in_gap["n_points"] == 0).all()


def test_kelvin_celsius_consistency_reco_equals_rb_at_15_degc(one_year: pd.DataFrame) -> None:
    df = one_year.copy()
    df.attrs = one_year.attrs
    rows = np.arange(100, 17000, 997)
    df.loc[rows, schema.TA] = 15.0
    out = part.partition_nee(df, SITE, PartitionConfig(), "x").table
    np.testing.assert_array_equal(out.loc[rows, schema.RECO], out.loc[rows, schema.RB])


def test_night_rules(result: part.PartitionResult, one_year: pd.DataFrame) -> None:
    out = result.table
    night = out[schema.IS_NIGHT]
    assert (out.loc[night, schema.SW_IN_POT] == 0).all()
    assert (out.loc[night, schema.SW_IN] <= 10).all()
    paper = part.partition_nee(one_year, SITE, PartitionConfig(night_rule="paper"), "x").table
    paper_night = paper[schema.IS_NIGHT]
    assert (paper.loc[paper_night, schema.SW_IN] < 20).all()
    assert paper_night.sum() > night.sum()  # dawn/dusk with Rg < 20 count as night too
    rg = np.array([np.nan, 5.0, 10.0, 10.5, 15.0])
    pot = np.array([0.0, 0.0, 0.0, 0.0, 3.0])
    assert part.night_mask(rg, pot, "reddyproc").tolist() == [False, True, True, False, False]
    assert part.night_mask(rg, pot, "paper").tolist() == [False, True, True, True, True]


def test_windows_that_cannot_be_fitted_are_reported(one_year: pd.DataFrame) -> None:
    df = one_year.copy()
    df.attrs = one_year.attrs
    doy = df[schema.TIMESTAMP_START].dt.day_of_year
    # REddyProc days 40-70 (day of year 41-71): almost no night data; days 100-140:
    # temperature held within 2 K
    sparse = (doy >= 35) & (doy <= 80)
    keep = df.index[sparse & df[schema.NEE].notna()][::200]
    df.loc[sparse & ~df.index.isin(keep), schema.NEE] = np.nan
    flat = (doy >= 95) & (doy <= 150)
    df.loc[flat, schema.TA] = 12.0 + np.resize([0.0, 1.5], int(flat.sum()))
    res = part.partition_nee(df, SITE, PartitionConfig(), "x")
    w = res.windows[res.windows["kind"] == "e0"]
    inside = w[(w["day_start"] >= 40) & (w["day_end"] <= 70)]
    assert len(inside) > 0 and (inside["status"] == "too_few_points").all()
    assert inside["n_points"].max() < 7
    flat_w = w[(w["day_start"] >= 100) & (w["day_end"] <= 140)]
    assert len(flat_w) > 0 and (flat_w["status"] == "temp_range_too_small").all()
    counts = res.summary["blocks"]["2015"]["e0_windows"]["rejected"]
    assert counts["too_few_points"] >= len(inside)
    assert counts["temp_range_too_small"] >= len(flat_w)
    assert res.summary["blocks"]["2015"]["e0_k"] == pytest.approx(E0_TRUE, rel=0.05)


def test_year_without_night_data_is_a_clear_error() -> None:
    df = make_table((2015, 2016), seed=2)
    df.loc[df[schema.TIMESTAMP_START].dt.year == 2016, schema.NEE] = np.nan
    msg = r"clean\.parquet: column nee_umol_m2_s: year 2016: no valid night-time data"
    with pytest.raises(DataError, match=msg):
        part.partition_nee(df, SITE, PartitionConfig(), "data/clean.parquet")


def test_year_without_night_data_with_record_fallback_is_flagged() -> None:
    df = make_table((2015, 2016), seed=2)
    y2016 = df[schema.TIMESTAMP_START].dt.year == 2016
    df.loc[y2016, schema.NEE] = np.nan
    cfg = PartitionConfig(e0_fallback="record")
    res = part.partition_nee(df, SITE, cfg, "x")
    out = res.table
    assert set(out.loc[y2016, schema.E0_SOURCE]) == {"fallback_record"}
    assert set(out.loc[y2016, schema.RB_SOURCE]) == {"none"}
    assert out.loc[y2016, schema.RECO].isna().all()
    assert set(out.loc[~y2016, schema.E0_SOURCE]) == {"fit_year"}
    assert res.summary["blocks"]["2016"]["e0_k"] == res.summary["record_e0_k"]
    assert res.summary["record_e0_k"] == pytest.approx(E0_TRUE, rel=0.05)


def test_too_few_accepted_e0_windows_stops_like_reddyproc(one_year: pd.DataFrame) -> None:
    df = one_year.copy()
    df.attrs = one_year.attrs
    df[schema.TA] = 12.0 + np.resize([0.0, 1.0, 2.0], len(df))  # 2 K range everywhere
    with pytest.raises(DataError, match=r"year 2015: E0 regression failed: only 0 E0 window"):
        part.partition_nee(df, SITE, PartitionConfig(), "x.parquet")
    # REddyProc's advice: relax the temperature range; then the (flat) year is fitted
    relaxed = part.partition_nee(df, SITE, PartitionConfig(e0_min_temp_range_k=1.5), "x")
    assert relaxed.summary["blocks"]["2015"]["e0_windows"]["accepted"] >= 3


def test_whole_record_scope_gives_one_e0() -> None:
    df = make_table((2015, 2016), seed=4)
    res = part.partition_nee(df, SITE, PartitionConfig(e0_scope="record"), "x")
    assert list(res.summary["blocks"]) == ["record"]
    assert set(res.table[schema.E0_SOURCE]) == {"fit_record"}
    assert res.table[schema.E0].nunique() == 1
    assert res.summary["blocks"]["record"]["e0_k"] == pytest.approx(E0_TRUE, rel=0.05)


def test_bad_input_gives_data_errors(one_year: pd.DataFrame) -> None:
    no_ta = one_year.drop(columns=[schema.TA])
    with pytest.raises(DataError, match=r"f\.parquet: missing required column\(s\) \['ta_degc'\]"):
        part.partition_nee(no_ta, SITE, PartitionConfig(), "f.parquet")
    naive = one_year.copy()
    naive[schema.TIMESTAMP_START] = naive[schema.TIMESTAMP_START].dt.tz_localize(None)
    with pytest.raises(DataError, match="not tz-aware"):
        part.partition_nee(naive, SITE, PartitionConfig(), "f")
    shuffled = one_year.iloc[::-1]
    with pytest.raises(DataError, match="not strictly increasing"):
        part.partition_nee(shuffled, SITE, PartitionConfig(), "f")
    with pytest.raises(DataError, match="empty table"):
        part.partition_nee(one_year.iloc[:0], SITE, PartitionConfig(), "f")


def test_stub_year_at_the_end_is_partitioned_with_its_neighbour(one_year: pd.DataFrame) -> None:
    # an end-stamped file read as starts spills one interval into the next year
    last = one_year.iloc[[-1]].copy()
    for col in (schema.TIMESTAMP_START, schema.TIMESTAMP_END):
        last[col] = last[col] + pd.Timedelta(minutes=30)
    df = pd.concat([one_year, last], ignore_index=True)
    df.attrs = one_year.attrs
    res = part.partition_nee(df, SITE, PartitionConfig(), "x")
    assert list(res.summary["blocks"]) == ["2015"]
    assert res.summary["blocks"]["2015"]["includes_years"] == ["2016"]
    assert res.table[schema.E0].iloc[-1] == res.summary["blocks"]["2015"]["e0_k"]
    assert res.table[schema.RB_SOURCE].iloc[-1] == "extrapolated_nearest"
