"""Parity of the MDS gap filler with REddyProc's own gap filling on the real US-Tw3 file (slow:
fetches it).

Reference numbers: the read-only fixture ``../shared/fixtures/reddyproc_US-Tw3_2016_NEE_f.csv.gz``
(see ``../shared/fixtures/README.md``), REddyProc 1.3.3 ``sMDSGapFill("NEE", FillAll = TRUE)`` of
AmeriFlux US-Tw3, calendar year 2016 processed alone, one row per half hour (``TIMESTAMP_START``,
``NEE_f``). Its input was prepared as here: NEE = FC with FC_SSITC_TEST == 2 missing, Rg = SW_IN
with negatives set to 0, Tair = TA, VPD = VPD_PI, no despiking, no u* filter; NEE's look-up
tables use the original (unfilled) Rg, Tair and VPD. REddyProc's own timestamp is TIMESTAMP_END;
the fixture gives TIMESTAMP_START, the project's convention.

The gap points are the 2016 half hours where the prepared NEE is missing. They are filled with
:func:`pernn.baselines.mds.mds_fill_missing` on the 2016 rows alone, so only 2016 observations
are donors, as in the reference. The fixture's values are rounded (the file holds 5 significant
digits, trailing zeros dropped), so the finest possible agreement is half a unit of the last
written digit of each value.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pandas as pd
import pytest
from numpy.typing import NDArray
from tests.integration.reference_prep import prepared_us_tw3

from pernn import schema
from pernn.baselines.mds import mds_fill_all, mds_fill_missing
from pernn.config import PROJECT_ROOT

pytestmark = pytest.mark.slow

SITE_ID = "US-Tw3"
YEAR = 2016
FIXTURE = PROJECT_ROOT.parent / "shared" / "fixtures" / "reddyproc_US-Tw3_2016_NEE_f.csv.gz"

TOL = 1e-3  # µmol m-2 s-1, the bar per point
MIN_SHARE = 0.99  # share of the gap points that must be within TOL (acceptance)
MAX_OFF = 10  # "few": at most this many gap points beyond TOL (measured: none)


def _prepared_year() -> pd.DataFrame:
    """The reference preparation (:mod:`tests.integration.reference_prep`); the rows of
    ``YEAR`` alone, renumbered from 0."""
    clean, _ = prepared_us_tw3()
    in_year = (clean[schema.TIMESTAMP_START].dt.year == YEAR).to_numpy()
    return clean.loc[in_year].reset_index(drop=True)


def _stamps(table: pd.DataFrame) -> NDArray[np.int64]:
    """TIMESTAMP_START as the AmeriFlux YYYYMMDDHHMM numbers (local standard time)."""
    ts = table[schema.TIMESTAMP_START].dt.strftime("%Y%m%d%H%M").astype("int64")
    return ts.to_numpy(np.int64)


def _half_unit(text: pd.Series) -> NDArray[np.float64]:
    """Half a unit of the last written digit of each number in ``text`` (its rounding bound)."""
    decimals = text.str.partition(".")[2].str.len().to_numpy(np.float64)
    return np.asarray(0.5 * 10.0**-decimals, dtype=np.float64)


@pytest.fixture(scope="module")
def year_table() -> pd.DataFrame:
    return _prepared_year()


@pytest.fixture(scope="module")
def reference() -> pd.DataFrame:
    """The fixture: ``stamp`` (int YYYYMMDDHHMM), ``nee_f`` and ``half_unit`` (its rounding)."""
    assert FIXTURE.is_file(), f"reference fixture missing: {FIXTURE} (see its README.md)"
    text = pd.read_csv(FIXTURE, dtype=str)
    assert list(text.columns) == ["TIMESTAMP_START", "NEE_f"], list(text.columns)
    return pd.DataFrame(
        {
            "stamp": text["TIMESTAMP_START"].astype("int64"),
            "nee_f": text["NEE_f"].astype("float64"),
            "half_unit": _half_unit(text["NEE_f"]),
        }
    )


@pytest.fixture(scope="module")
def filled(year_table: pd.DataFrame) -> tuple[NDArray[np.float64], NDArray[np.object_]]:
    return mds_fill_missing(year_table)


def test_fixture_rows_are_the_prepared_half_hours_of_the_year(
    year_table: pd.DataFrame, reference: pd.DataFrame
) -> None:
    assert len(year_table) == 366 * 48, len(year_table)
    assert len(reference) == len(year_table), (len(reference), len(year_table))
    stamps = _stamps(year_table)
    assert (reference["stamp"].to_numpy() == stamps).all(), "fixture rows are not 2016's grid"
    assert stamps[0] == 201601010000 and stamps[-1] == 201612312330
    assert reference["nee_f"].notna().all(), "REddyProc left points unfilled"
    n_gaps = int(year_table[schema.NEE].isna().sum())
    assert 0.3 * len(year_table) < n_gaps < 0.8 * len(year_table), n_gaps  # measured 10961


def test_reddyproc_nee_f_is_the_observation_where_nee_is_observed(
    year_table: pd.DataFrame, reference: pd.DataFrame
) -> None:
    """Sanity of the alignment (rows, TIMESTAMP_START vs REddyProc's TIMESTAMP_END) and of the
    preparation: wherever our prepared NEE is observed, REddyProc's NEE_f is that observation
    to the fixture's rounding; one half hour off, it is not."""
    nee = year_table[schema.NEE].to_numpy(np.float64)
    ref = reference["nee_f"].to_numpy()
    bound = reference["half_unit"].to_numpy() + 1e-9
    obs = np.isfinite(nee)
    dev = np.abs(ref[obs] - nee[obs])
    off = np.flatnonzero(dev > bound[obs])
    stamps = _stamps(year_table)[obs]
    assert off.size == 0, (
        f"{off.size} of {obs.sum()} observed points differ from REddyProc's NEE_f beyond its "
        f"rounding (max {dev.max():.3g}); first at {stamps[off[:5]].tolist()}"
    )
    assert dev.max() <= TOL, dev.max()
    for shift in (-1, 1):  # the check sees a misalignment by one half hour
        both = obs & np.roll(obs, shift)  # NEE observed at t and at t - shift
        moved = np.abs(ref[both] - np.roll(nee, shift)[both])  # NEE_f(t) vs NEE(t - shift)
        assert np.mean(moved <= TOL) < 0.2, (shift, np.mean(moved <= TOL))


def test_mds_fills_the_gaps_like_reddyproc(
    year_table: pd.DataFrame,
    reference: pd.DataFrame,
    filled: tuple[NDArray[np.float64], NDArray[np.object_]],
) -> None:
    """Every gap point of 2016, filled from 2016's observations only, against REddyProc's NEE_f:
    at least 99 % within 1e-3 µmol m-2 s-1 (acceptance), at most a few beyond, and in fact all
    within the fixture's rounding (measured: 10961 gap points, max deviation 5.0e-4)."""
    values, source = filled
    gap = year_table[schema.NEE].isna().to_numpy()
    n = int(gap.sum())
    ours = values[gap]
    ref = reference["nee_f"].to_numpy()[gap]
    bound = reference["half_unit"].to_numpy()[gap] + 1e-9
    stamps = _stamps(year_table)[gap]
    how = source[gap]
    dev = np.abs(ours - ref)
    dev = np.where(np.isfinite(dev), dev, np.inf)  # an unfilled point counts as off
    within = dev <= TOL
    share = float(within.mean())
    worst = np.argsort(-dev, kind="stable")[:8]
    summary = (
        f"{n} gap points; within {TOL:g}: {within.sum()} ({share:.4%}); "
        f"beyond: {n - within.sum()}; max |ours - REddyProc| = {dev.max():.3g}; "
        f"within the fixture's rounding: {(dev <= bound).sum()}\n"
        f"attempts used: {dict(Counter(how.tolist()).most_common())}\n"
        "worst (TIMESTAMP_START, ours, REddyProc, attempt):\n"
        + "\n".join(f"  {stamps[k]} {ours[k]: .6f} {ref[k]: .6f} {how[k]}" for k in worst)
    )
    print(summary)
    assert np.isfinite(ours).all(), f"{np.isnan(ours).sum()} gap points unfilled\n{summary}"
    assert share >= MIN_SHARE, f"parity below {MIN_SHARE:.0%}\n{summary}"
    assert n - within.sum() <= MAX_OFF, f"more than {MAX_OFF} points beyond {TOL:g}\n{summary}"
    assert (dev <= bound).all(), f"points beyond the fixture's rounding\n{summary}"
    assert (source[~gap] == "observed").all()


def test_fill_all_keeps_nee_f_and_gives_nee_fsd_at_every_observed_point(
    year_table: pd.DataFrame,
    filled: tuple[NDArray[np.float64], NDArray[np.object_]],
) -> None:
    """``sMDSGapFill(FillAll = TRUE)`` as REddyProc (the reference's setting): NEE_f the same
    as above to the bit, and an MDS estimate with NEE_fsd (sample sd of >= 2 donors) and
    NEE_fnum at every half hour, observed ones included (the fixture holds no NEE_fsd to compare
    with; the daytime parity uses it)."""
    every = mds_fill_all(year_table)
    assert every.nee_f.tobytes() == filled[0].tobytes()
    assert (every.source != "none").all()
    assert (every.nee_fnum >= 2).all()
    assert np.isfinite(every.nee_fsd).all() and (every.nee_fsd >= 0.0).all()
    gap = year_table[schema.NEE].isna().to_numpy()
    assert every.nee_fall[gap].tobytes() == filled[0][gap].tobytes()
