"""The MDS reports its donors' sd and count as REddyProc (``VAR_fsd``: R's ``sd``, ddof = 1;
``VAR_fnum``), without changing any filled value."""

import numpy as np
import pandas as pd
import pytest

from pernn import schema
from pernn.baselines.mds import (
    STEPS_PER_DAY,
    mds_fill_all,
    mds_fill_missing,
    mds_fill_points,
    mds_fill_points_stats,
)
from pernn.nee import synthetic


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    t = synthetic.model_table(days=21, seed=3, missing=0.15)
    # a day with no meteorology: only the mean diurnal course can fill it
    day = slice(10 * STEPS_PER_DAY, 11 * STEPS_PER_DAY)
    for col in (schema.SW_IN, schema.TA, schema.VPD):
        t.loc[t.index[day], col] = np.nan
    return t


def _donors_lut3_7d(t: pd.DataFrame, i: int, exclude: tuple[int, int]) -> np.ndarray:
    """Written out from REddyProc's sFillLUT: observed NEE within +-7 days (inclusive), outside
    ``exclude``, with Rg, Tair, VPD within the tolerances of row ``i``'s."""
    nee = t[schema.NEE].to_numpy()
    rg, ta, vpd = (t[c].to_numpy() for c in (schema.SW_IN, schema.TA, schema.VPD))
    pos = np.arange(len(t))
    tol_rg = max(min(50.0, rg[i]), 20.0)
    with np.errstate(invalid="ignore"):
        ok = (
            np.isfinite(nee)
            & (np.abs(pos - i) <= 7 * STEPS_PER_DAY)
            & ~((pos >= exclude[0]) & (pos < exclude[1]))
            & (np.abs(rg - rg[i]) < tol_rg)
            & (np.abs(ta - ta[i]) < 2.5)
            & (np.abs(vpd - vpd[i]) < 5.0)
        )
    return np.asarray(nee[ok])


def _donors_mdc_0d(t: pd.DataFrame, i: int) -> np.ndarray:
    """REddyProc's sFillMDC with a window of 0 days: observed NEE at rows i-2 .. i+2."""
    nee = t[schema.NEE].to_numpy()
    near = nee[max(i - 2, 0) : i + 3]
    return np.asarray(near[np.isfinite(near)])


def test_sd_and_count_are_those_of_the_donors(table: pd.DataFrame) -> None:
    targets = np.arange(len(table), dtype=np.int64)
    res = mds_fill_points_stats(table, targets, (0, 0))
    n_lut = n_mdc = 0
    for k, i in enumerate(targets):
        if res.source[k] == "lut3±7d":
            donors = _donors_lut3_7d(table, int(i), (0, 0))
            n_lut += 1
        elif res.source[k] == "mdc±0d":
            donors = _donors_mdc_0d(table, int(i))
            n_mdc += 1
        else:
            continue
        assert res.n[k] == donors.size >= 2
        assert res.values[k] == pytest.approx(donors.mean(), rel=1e-12, abs=1e-12)
        assert res.sd[k] == pytest.approx(np.std(donors, ddof=1), rel=1e-12, abs=1e-12)
    assert n_lut > 500 and n_mdc > 20, (n_lut, n_mdc)  # both kinds were checked
    filled = res.source != "none"
    assert filled.all()
    assert np.isfinite(res.sd[filled]).all() and (res.n[filled] >= 2).all()


def test_an_excluded_gap_gives_no_donors_to_sd_or_count(table: pd.DataFrame) -> None:
    i = 15 * STEPS_PER_DAY + 24  # midday, meteorology available
    gap = (i - 30, i + 30)
    res = mds_fill_points_stats(table, np.array([i]), gap)
    assert res.source[0] == "lut3±7d"
    donors = _donors_lut3_7d(table, i, gap)
    assert res.n[0] == donors.size
    assert res.sd[0] == pytest.approx(np.std(donors, ddof=1), rel=1e-12)


def test_values_are_unchanged_with_and_without_the_sd(table: pd.DataFrame) -> None:
    targets = np.arange(0, len(table), 7, dtype=np.int64)
    for exclude in ((0, 0), (200, 500)):
        values, source = mds_fill_points(table, targets, exclude)
        res = mds_fill_points_stats(table, targets, exclude)
        assert values.tobytes() == res.values.tobytes()
        assert (source == res.source).all()
    filled, how = mds_fill_missing(table)
    every = mds_fill_all(table)
    assert filled.tobytes() == every.nee_f.tobytes()
    gap = how != "observed"
    assert (how[gap] == every.source[gap]).all()


def test_fill_all_fills_observed_rows_with_themselves_among_the_donors(
    table: pd.DataFrame,
) -> None:
    every = mds_fill_all(table)
    nee = table[schema.NEE].to_numpy()
    obs = np.flatnonzero(np.isfinite(nee))
    assert np.isfinite(every.nee_fsd[obs]).all()
    assert (every.nee_f[obs] == nee[obs]).all()
    i = int(obs[obs > 12 * STEPS_PER_DAY][0])
    assert every.source[i] == "lut3±7d"
    donors = _donors_lut3_7d(table, i, (0, 0))
    assert nee[i] in donors  # the record is its own donor (REddyProc's FillAll)
    assert every.nee_fnum[i] == donors.size
    assert every.nee_fall[i] == pytest.approx(donors.mean(), rel=1e-12)
    assert every.nee_fsd[i] == pytest.approx(np.std(donors, ddof=1), rel=1e-12)
