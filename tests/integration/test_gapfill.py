"""``pernn gapfill`` end to end on the project's two real files (slow: the whole US-Tw3 record
with the daytime partitioning takes about a minute).

Parity bar: REddyProc 1.3.3's own MDS fill of US-Tw3 2016
(``../shared/fixtures/reddyproc_US-Tw3_2016_NEE_f.csv.gz``, README beside it), compared on the
gap points when the input is prepared as there (:mod:`tests.integration.reference_prep`: NEE =
FC without flag-2 values, negative Rg set to 0, no range filter, no despiking, no u* filter;
each year alone; NEE's look-up tables on the original drivers). ``pernn gapfill`` runs the
whole chain (read, validate, clean, driver MDS, NEE MDS, both partitionings) on the raw file
with that cleaning; its 2016 ``NEE_f`` must match REddyProc's as the library's MDS does in
``test_mds_parity.py``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from tests import flux_files as ff

from pernn import schema
from pernn.config import PROJECT_ROOT
from pernn.flux.config import CleanConfig, IngestConfig, site_config
from pernn.flux.readers import read_flux_file
from pernn.nee import gapfill as gf

pytestmark = pytest.mark.slow

FIXTURE = PROJECT_ROOT.parent / "shared" / "fixtures" / "reddyproc_US-Tw3_2016_NEE_f.csv.gz"
REFERENCE_CLEAN = CleanConfig(
    qc_drop={schema.NEE_QC: (2,)}, negative_rg_to_zero=True, range_filter=False
)


@pytest.fixture(scope="module")
def tw3() -> tuple[gf.GapfillResult, float]:
    settings = gf.dataclasses.replace(gf.GapfillSettings.from_params(), clean=REFERENCE_CLEAN)
    spec = gf.load_site(None, format="ameriflux_base", **ff.US_TW3)
    t0 = time.perf_counter()
    result = gf.run_gapfill(ff.real_raw("US-Tw3"), spec, settings, progress_mode="log")
    return result, time.perf_counter() - t0


def test_every_half_hour_of_the_record_is_filled_and_partitioned(
    tw3: tuple[gf.GapfillResult, float],
) -> None:
    result, seconds = tw3
    t = result.table
    raw = ff.ameriflux_frame(ff.real_raw("US-Tw3"))
    assert len(t) == len(raw) == 95088
    obs = ff.expected_nee(raw).to_numpy()
    ok = np.isfinite(obs)
    for col in ("NEE_f", "NEE_fsd", "RECO_NT", "GPP_NT", "TA_f", "VPD_f", "SW_IN_f"):
        assert np.isfinite(t[col]).all(), col
    np.testing.assert_array_equal(t["NEE_f"].to_numpy()[ok], obs[ok])
    qc = t["NEE_fqc"].to_numpy(dtype=float, na_value=np.nan)
    assert (qc[ok] == 0).all() and np.isin(qc[~ok], [1, 2, 3]).all()
    np.testing.assert_allclose(t["GPP_NT"], t["RECO_NT"] - t["NEE_f"], atol=1e-12, rtol=0)
    # the daytime method leaves a half hour out only where no window could be fitted near it
    assert np.isfinite(t["RECO_DT"]).mean() > 0.99
    print(f"US-Tw3, 95088 half hours, pernn gapfill in process: {seconds:.1f} s")


def test_annual_sums_recomputed_independently(tw3: tuple[gf.GapfillResult, float]) -> None:
    result, _ = tw3
    t = result.table
    year = t["TIMESTAMP_START"] // 10**8
    assert result.annual["year"].tolist() == [str(y) for y in range(2013, 2019)]
    for _, row in result.annual.iterrows():
        part = t[year == int(row["year"])]
        assert row["half_hours"] == len(part)
        for col in ("NEE_f", "RECO_NT", "GPP_NT"):
            expected = float(part[col].sum()) * 1800 * 12.011e-6
            assert math.isclose(row[f"{col}_gC"], expected, rel_tol=1e-9), (row["year"], col)
        assert 0 < row["NEE_f_sd_gC"] < 0.2 * abs(row["NEE_f_gC"]) + 100
    print(result.annual[["year", "NEE_f_gC", "NEE_f_sd_gC", "n_eff", "GPP_NT_gC"]])


def test_nee_f_2016_matches_reddyproc_on_the_gap_points(
    tw3: tuple[gf.GapfillResult, float],
) -> None:
    result, _ = tw3
    assert FIXTURE.is_file(), f"reference fixture missing: {FIXTURE}"
    text = pd.read_csv(FIXTURE, dtype=str)
    ref = text["NEE_f"].astype(float).to_numpy()
    half_unit = 0.5 * 10.0 ** -text["NEE_f"].str.partition(".")[2].str.len().to_numpy(float)
    t = result.table
    in_2016 = (t["TIMESTAMP_START"] // 10**8 == 2016).to_numpy()
    part = t[in_2016]
    assert (part["TIMESTAMP_START"].to_numpy() == text["TIMESTAMP_START"].astype("int64")).all()
    gap = part["NEE_orig"].isna().to_numpy()
    dev = np.abs(part["NEE_f"].to_numpy()[gap] - ref[gap])
    within = dev <= 1e-3
    print(
        f"{gap.sum()} gap points of 2016; within 1e-3: {within.sum()} ({within.mean():.4%}); "
        f"max |pernn gapfill - REddyProc| = {dev.max():.2g}; within the fixture's rounding: "
        f"{(dev <= half_unit[gap] + 1e-9).sum()}"
    )
    assert gap.sum() == 10961
    assert within.all(), dev.max()
    assert (dev <= half_unit[gap] + 1e-9).all()
    measured = ~gap
    assert np.abs(part["NEE_f"].to_numpy()[measured] - ref[measured]).max() <= 1e-3


def test_fr_hes_whole_year(tmp_path: Path) -> None:
    spec = gf.load_site(None, format="europe_fluxdata", **ff.FR_HES)
    result = gf.run_gapfill(
        ff.real_raw("FR-Hes"), spec, gf.GapfillSettings.from_params(), progress_mode="off"
    )
    t = result.table
    assert len(t) == 17568 and result.annual["year"].tolist() == ["2016"]
    assert np.isfinite(t[["NEE_f", "RECO_NT", "GPP_NT", "RECO_DT", "GPP_DT"]]).all().all()
    row = result.annual.iloc[0]
    # a beech forest: a net sink with GPP of the order of 1000-2000 g C m-2 yr-1
    assert row["NEE_f_gC"] < -100 and 800 < row["GPP_NT_gC"] < 2500 and row["GPP_DT_gC"] > 800
    written = gf.write_outputs(result, tmp_path / "FR-Hes.csv", 30)
    csv = pd.read_csv(written["csv"], na_values=[-9999])
    assert csv["NEE_f"].notna().all() and len(csv) == 17568


@pytest.mark.parametrize("site_id", ["US-Tw3", "FR-Hes"])
def test_gz_and_zip_of_the_real_files_read_to_the_same_table(site_id: str, tmp_path: Path) -> None:
    site = site_config(site_id)
    raw = ff.real_raw(site_id)
    plain = read_flux_file(raw, site_id, site, IngestConfig())
    gz = ff.gzip_copy(raw, tmp_path / f"{raw.name}.gz")
    packed = tmp_path / f"{site_id}.zip"
    if site_id == "US-Tw3":
        ff.zip_as_ameriflux(raw, packed)
    else:
        import zipfile

        with zipfile.ZipFile(packed, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.write(raw, raw.name)
            zf.writestr("README.md", "hesseflux example data\n")
    for path in (gz, packed):
        table = read_flux_file(path, site_id, site, IngestConfig())
        pd.testing.assert_frame_equal(table, plain, check_exact=True)
