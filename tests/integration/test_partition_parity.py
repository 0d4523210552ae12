"""Parity of the nighttime partitioning with REddyProc on the real US-Tw3 file (slow: fetches it).

Reference numbers: REddyProc 1.3.3 ``sMRFluxPartition`` per calendar year, from
``../shared/notes/flux-data.md``, section "Reference partitioning of US-Tw3 (for a parity test)",
columns "E0 REddyProc (K)", "median R_ref 15 °C REddyProc" and "mean Reco REddyProc", with the
input prepared as here: NEE =
FC with FC_SSITC_TEST == 2 missing, Rg = SW_IN with negatives set to 0, Tair = TA, no despiking,
no u* filter, each year alone. Half-hourly references: REddyProc's own partitioning functions run
under R (fixture ``partition_us-tw3_reddyproc_rref.csv``, see docs/partitioning.md) and the
tower team's ``RECO_PI_F`` column of the file (a different method, hence the lower bar).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from tests.integration.reference_prep import prepared_us_tw3

from pernn import schema
from pernn.config import PROJECT_ROOT
from pernn.flux import partition as part
from pernn.flux.partition_config import PartitionConfig
from pernn.flux.readers import site_meta_from_attrs

pytestmark = pytest.mark.slow

SITE_ID = "US-Tw3"
FIXTURE = PROJECT_ROOT / "tests" / "fixtures" / "flux" / "partition_us-tw3_reddyproc_rref.csv"

# year: (E0 K, median R_ref at 15 degC, mean Reco), REddyProc 1.3.3 sMRFluxPartition:
# ../shared/notes/flux-data.md, "Reference partitioning of US-Tw3 (for a parity test)"
REDDYPROC = {
    2013: (103.5, 6.33, 5.48),
    2014: (107.4, 5.02, 5.18),
    2015: (116.9, 4.96, 5.21),
    2016: (86.0, 4.89, 5.00),
    2017: (111.2, 4.05, 4.43),
    2018: (157.6, 4.23, 3.96),
}


def _prepared() -> tuple[pd.DataFrame, Path]:
    return prepared_us_tw3()


@pytest.fixture(scope="module")
def partitioned() -> tuple[part.PartitionResult, Path]:
    clean, raw = _prepared()
    site = site_meta_from_attrs(clean.attrs, raw)
    return part.partition_nee(clean, site, PartitionConfig(), raw), raw


def test_yearly_e0_median_rb_and_mean_reco_match_reddyproc(
    partitioned: tuple[part.PartitionResult, Path],
) -> None:
    result, _ = partitioned
    blocks = result.summary["blocks"]
    assert sorted(blocks) == [str(y) for y in REDDYPROC]
    for year, (e0_ref, rb_ref, reco_ref) in REDDYPROC.items():
        b = blocks[str(year)]
        assert b["e0_source"] == "fit_year"
        assert abs(b["e0_k"] - e0_ref) <= 15.0, year  # the criterion
        assert abs(b["e0_k"] - e0_ref) <= 0.06, year  # the reference is given to 0.1 K
        assert b["rb_median_umol_m2_s"] == pytest.approx(rb_ref, rel=0.10), year
        assert abs(b["rb_median_umol_m2_s"] - rb_ref) <= 0.006, year
        # REddyProc averaged Reco over its gap-filled Tair, we over measured TA only
        assert b["reco_mean_umol_m2_s"] == pytest.approx(reco_ref, rel=0.05), year


def _reddyproc_halfhourly_reco(table: pd.DataFrame) -> np.ndarray:
    """REddyProc's half-hourly Reco rebuilt from its R_ref windows (fixture) and the year's E0."""
    anchors = pd.read_csv(FIXTURE, comment="#")
    years = table[schema.TIMESTAMP_START].dt.year.to_numpy()
    ta_k = table[schema.TA].to_numpy(dtype=float) + 273.15
    reco = np.full(len(table), np.nan)
    for year, a in anchors.groupby("year"):
        rows = np.flatnonzero(years == year)
        ok = a["r_ref"].notna()
        r_ref = np.interp(np.arange(rows.size), a.loc[ok, "row"] - 1.0, a.loc[ok, "r_ref"])
        e0 = float(a["e0_k"].iloc[0])
        reco[rows] = r_ref * np.exp(e0 * (1 / (288.15 - 227.13) - 1 / (ta_k[rows] - 227.13)))
    return reco


def test_halfhourly_reco_matches_reddyproc_code(
    partitioned: tuple[part.PartitionResult, Path],
) -> None:
    result, _ = partitioned
    table = result.table
    ours = table[schema.RECO].to_numpy()
    ref = _reddyproc_halfhourly_reco(table)
    years = table[schema.TIMESTAMP_START].dt.year.to_numpy()
    assert (np.isfinite(ours) == np.isfinite(ref)).all()
    for year in REDDYPROC:
        m = (years == year) & np.isfinite(ours)
        assert m.sum() > 5000
        assert np.corrcoef(ours[m], ref[m])[0, 1] >= 0.95
    m = np.isfinite(ours)
    assert np.max(np.abs(ours[m] - ref[m])) < 1e-6


def test_halfhourly_reco_against_the_pi_product(
    partitioned: tuple[part.PartitionResult, Path],
) -> None:
    result, raw = partitioned
    table = result.table
    pi = pd.read_csv(raw, skiprows=2, usecols=["TIMESTAMP_START", "RECO_PI_F"], na_values=[-9999])
    assert len(pi) == len(table)
    stamps = table[schema.TIMESTAMP_START].dt.strftime("%Y%m%d%H%M").astype("int64").to_numpy()
    assert (pi["TIMESTAMP_START"].to_numpy() == stamps).all()
    ours = table[schema.RECO].to_numpy()
    ref = pi["RECO_PI_F"].to_numpy(dtype=float)
    years = table[schema.TIMESTAMP_START].dt.year.to_numpy()
    for year in REDDYPROC:
        m = (years == year) & np.isfinite(ours) & np.isfinite(ref)
        r = np.corrcoef(ours[m], ref[m])[0, 1]
        # measured 0.82-0.92: the PI's product is not a Lloyd-Taylor fit (docs/partitioning.md)
        assert r >= 0.80, (year, r)
        assert np.nanmean(ours[m]) == pytest.approx(np.nanmean(ref[m]), rel=0.06), year
