"""Parity of the daytime partitioning with REddyProc on the real US-Tw3 file (slow: fetches it).

Reference numbers: ``../shared/notes/flux-data.md``, section "Reference daytime partitioning of
US-Tw3": REddyProc 1.3.3 ``sGLFluxPartition()`` with its defaults, each calendar year alone,
after MDS gap filling and the night-time partitioning, input prepared as
:mod:`tests.integration.reference_prep` (NEE = FC with FC_SSITC_TEST == 2 missing, Rg = SW_IN
with negatives set to 0, no u* filter). Here, as REddyProc was given gap-filled Tair, VPD and Rg
(``../shared/fixtures/README.md``), those three are filled first with the project's MDS
(:func:`pernn.baselines.mds.mds_fill_missing`, the year alone); NEE stays measured (only
measured NEE is fitted). The NEE uncertainty is REddyProc's ``NEE_fsd``: the sample sd of the
MDS donors of each record, every record filled as with ``sMDSGapFill("NEE", FillAll = TRUE)``
(:func:`pernn.baselines.mds.mds_fill_all`, the year alone, look-up tables on the original,
unfilled Rg, Tair and VPD, as REddyProc's), passed as the ``nee_fsd_umol_m2_s`` column.

Annual sums in g C m-2: µmol m-2 s-1 x 1800 s x 12.011e-6 g C per µmol, per half hour, summed
from the first measured NEE of the year (the reference sums 2013 from the tower start on 24 May,
2018 to the end of the file on 4 June).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from tests.integration.reference_prep import prepared_us_tw3

from pernn import schema
from pernn.baselines.mds import mds_fill_all, mds_fill_missing
from pernn.config import PROJECT_ROOT
from pernn.flux import daytime as dt
from pernn.flux.partition_report import REFERENCE_COLUMNS, REFERENCE_FILE, read_reference
from pernn.flux.readers import site_meta_from_attrs

pytestmark = pytest.mark.slow

GC_PER_HALFHOUR = 1800.0 * 12.011e-6  # (µmol m-2 s-1) -> g C m-2 per half hour

# year: GPP_DT sum, Reco_DT sum (g C m-2), windows, median alpha, beta, k, R_ref, E0 (day):
# REddyProc 1.3.3 sGLFluxPartition, references/flux/US-Tw3/reddyproc_daytime.csv (from
# ../shared/notes/flux-data.md, section "Reference daytime partitioning of US-Tw3"; the file
# reports/partitioning.md compares against)
_REF = read_reference(PROJECT_ROOT / "references" / "flux" / "US-Tw3" / REFERENCE_FILE)
REDDYPROC = {
    int(year): tuple(float(r[c]) for c in REFERENCE_COLUMNS[1:]) for year, r in _REF.iterrows()
}

# Measured with the defaults and the MDS NEE_fsd (this code): GPP_DT / Reco_DT sums
# 2013 1610 / 1360 (-0.4 % / -0.8 %), 2014 2416 / 2002 (-0.5 % / -1.0 %),
# 2015 2451 / 1914 (-1.4 % / -2.1 %), 2016 2260 / 1983 (+0.6 % / +0.3 %),
# 2017 1871 / 1700 (-0.1 % / +0.9 %), 2018 987 / 851 (+0.9 % / +1.5 %): within 2.1 % in every
# year. Before, without NEE_fsd (sd = max(0.7, 0.2 |NEE|) everywhere), they were 4-8 % (GPP)
# and 4-11 % (Reco) below REddyProc in every year (see docs/partitioning.md, "Daytime parity").
SUM_REL_TOL = 0.05  # the bar: within 5 %, about the REddyProc night-vs-day GPP difference
SUM_GUARD_REL = 0.03  # regression guard: about 1.3 x the largest measured gap (2.1 %)


def _fill_met(table: pd.DataFrame) -> pd.DataFrame:
    out = table.copy()
    for col in (schema.SW_IN, schema.TA, schema.VPD):
        tmp = table.copy()
        tmp[schema.NEE] = table[col]
        out[col] = mds_fill_missing(tmp)[0]
    return out


@pytest.fixture(scope="module")
def per_year() -> dict[int, dict[str, float]]:
    clean, raw = prepared_us_tw3()
    site = site_meta_from_attrs(clean.attrs, raw)
    years = clean[schema.TIMESTAMP_START].dt.year
    out: dict[int, dict[str, float]] = {}
    for year in REDDYPROC:
        year_rows = clean[years == year].reset_index(drop=True)
        table = _fill_met(year_rows)
        table[dt.NEE_SD] = mds_fill_all(year_rows).nee_fsd  # NEE_fsd, FillAll as REddyProc
        res = dt.partition_daytime(table, site, source=raw)
        first = int(np.flatnonzero(np.isfinite(table[schema.NEE].to_numpy()))[0])
        b = res.summary["blocks"][str(year)]
        out[year] = {
            "gpp": float(np.nansum(res.table[dt.GPP_DT].to_numpy()[first:]) * GC_PER_HALFHOUR),
            "reco": float(np.nansum(res.table[dt.RECO_DT].to_numpy()[first:]) * GC_PER_HALFHOUR),
            "n_gpp": float(np.isfinite(res.table[dt.GPP_DT].to_numpy()[first:]).sum()),
            "n_rows": float(len(table) - first),
            "windows": b["n_windows_fitted"],
            "alpha": b["median_alpha"],
            "beta": b["median_beta0_umol_m2_s"],
            "k": b["median_k_hpa"],
            "rb": b["median_rb_umol_m2_s"],
            "e0": b["median_e0_k"],
        }
    return out


@pytest.mark.parametrize("year", list(REDDYPROC))
def test_window_parameters_near_reddyproc(
    year: int, per_year: dict[int, dict[str, float]]
) -> None:
    m = per_year[year]
    _, _, n_ref, alpha, beta, k, rb, e0 = REDDYPROC[year]
    assert m["n_gpp"] == m["n_rows"]  # a GPP_DT and Reco_DT at every half hour
    # measured: windows 64-159 vs 64-157 (within 1.4 %)
    assert m["windows"] == pytest.approx(n_ref, rel=0.02)
    # measured: E0 equal to the reference's 0.1 K in 2014, 2016, 2017, 2018; 2013 +20 K,
    # 2015 -16 K (the Gaussian-process smoothing found another likelihood optimum)
    assert abs(m["e0"] - e0) <= 25.0
    # measured: alpha -4.3 .. +4.6 %, beta0 -4.3 .. +4.6 %, k -0.0007 .. +0.0023 off,
    # R_ref -5.7 .. +5.2 % (all tolerances about 1.3 x the largest measured gap)
    assert m["alpha"] == pytest.approx(alpha, rel=0.06)
    assert m["beta"] == pytest.approx(beta, rel=0.06)
    assert m["k"] == pytest.approx(k, abs=0.003)
    assert m["rb"] == pytest.approx(rb, rel=0.075)


@pytest.mark.parametrize("year", list(REDDYPROC))
def test_annual_sums_match_reddyproc(year: int, per_year: dict[int, dict[str, float]]) -> None:
    m = per_year[year]
    gpp_ref, reco_ref = REDDYPROC[year][:2]
    assert m["gpp"] == pytest.approx(gpp_ref, rel=SUM_REL_TOL)
    assert m["reco"] == pytest.approx(reco_ref, rel=SUM_REL_TOL)


@pytest.mark.parametrize("year", list(REDDYPROC))
def test_annual_sums_within_the_measured_gap(
    year: int, per_year: dict[int, dict[str, float]]
) -> None:
    """A regression guard on the measured gap (tighter than the parity bar): within 3 %."""
    m = per_year[year]
    gpp_ref, reco_ref = REDDYPROC[year][:2]
    assert m["gpp"] == pytest.approx(gpp_ref, rel=SUM_GUARD_REL)
    assert m["reco"] == pytest.approx(reco_ref, rel=SUM_GUARD_REL)
