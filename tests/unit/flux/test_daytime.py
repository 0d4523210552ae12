"""Daytime partitioning (Lasslop et al. 2010 as REddyProc ``sGLFluxPartition``) on synthetic
data: known light-response parameters are recovered, the VPD limitation, the fallbacks, the
errors and the GPP/Reco bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from pernn import schema
from pernn.errors import DataError
from pernn.flux import daytime as dt

SITE = schema.SiteMeta("XX-Syn", 38.1, -121.6, -8.0)
TRUE = np.array([0.03, 30.0, 0.06, 4.0, 150.0])  # k, beta0, alpha, rb, E0


def _window(theta: np.ndarray, noise: float = 0.0, seed: int = 0, n: int = 200) -> dt.WindowData:
    rng = np.random.default_rng(seed)
    rg = rng.uniform(5.0, 1000.0, n)
    vpd = rng.uniform(0.0, 40.0, n)
    t_k = rng.uniform(283.0, 303.0, n)
    nee = dt.nee_lrc(theta, rg, vpd, t_k) + noise * rng.standard_normal(n)
    return dt.WindowData(nee, np.full(n, max(noise, 0.5)), rg, vpd, t_k)


def test_model_values_and_vpd_switch() -> None:
    th = np.array([0.05, 20.0, 0.1, 2.0, 100.0])
    # at Tref the respiration is rb; below VPD0 no limitation, above exp(-k (VPD - 10))
    assert dt.nee_lrc(th, 0.0, 5.0, 288.15)[()] == pytest.approx(2.0)
    gpp_low = dt.gpp_lrc(th, 500.0, np.array([0.0, 10.0]))
    assert gpp_low[0] == gpp_low[1] == pytest.approx(20.0 * 0.1 * 500 / (0.1 * 500 + 20.0))
    amax = 20.0 * math.exp(-0.05 * 10.0)
    assert dt.gpp_lrc(th, 500.0, 20.0)[()] == pytest.approx(amax * 50.0 / (50.0 + amax))
    assert dt.vpd_factor(0.0, np.array([np.nan]))[0] == 1.0  # k = 0: VPD not needed
    assert np.isnan(dt.vpd_factor(0.05, np.array([np.nan]))[0])


def test_fit_recovers_parameters_noise_free() -> None:
    w = _window(TRUE)
    fit = dt.fit_lrc_window(w, e0_k=150.0, rb_night=3.0, last_alpha=math.nan)
    assert fit.ok and fit.fallback == "none"
    # BFGS stops at R's reltol 1e-3; the priors are weak (sd 50, 600, 10, 80)
    assert fit.theta[dt.K] == pytest.approx(0.03, rel=0.05)
    assert fit.theta[dt.BETA] == pytest.approx(30.0, rel=0.03)
    assert fit.theta[dt.ALPHA] == pytest.approx(0.06, rel=0.03)
    assert fit.theta[dt.RB] == pytest.approx(4.0, rel=0.03)
    assert fit.theta[dt.E0] == 150.0  # fixed


def test_fit_recovers_parameters_with_noise() -> None:
    w = _window(TRUE, noise=1.0, seed=3, n=400)
    fit = dt.fit_lrc_window(w, e0_k=150.0, rb_night=3.0, last_alpha=math.nan)
    assert fit.ok
    assert fit.theta[dt.K] == pytest.approx(0.03, abs=0.01)
    assert fit.theta[dt.BETA] == pytest.approx(30.0, rel=0.1)
    assert fit.theta[dt.ALPHA] == pytest.approx(0.06, rel=0.15)
    assert fit.theta[dt.RB] == pytest.approx(4.0, rel=0.1)
    assert np.all(np.isfinite(fit.se[:4])) and np.all(fit.se[:4] > 0)


def test_no_vpd_above_vpd0_means_k_not_fitted() -> None:
    w = _window(TRUE)
    low = dt.WindowData(w.nee, w.sd, w.rg, np.minimum(w.vpd, 9.0), w.t_k)
    fit = dt.fit_lrc_window(low, 150.0, 3.0, math.nan)
    assert fit.ok and fit.vpd_fixed
    # 0.05 hPa-1: REddyProc 1.3.3's prior k (partGLControl defaults, DaytimeConfig.prior_k);
    # REddyProc keeps the prior k when it is not fitted
    assert fit.theta[dt.K] == 0.05


def test_negative_k_falls_back_to_k_zero() -> None:
    th = TRUE.copy()
    th[dt.K] = -0.05  # GPP rising with VPD: the fit gives k < 0 -> refit with k = 0
    fit = dt.fit_lrc_window(_window(th), 150.0, 3.0, math.nan)
    assert fit.ok and fit.vpd_fixed and fit.fallback == "k_fixed"
    assert fit.theta[dt.K] == 0.0


def test_large_alpha_falls_back_to_previous_alpha() -> None:
    th = TRUE.copy()
    th[dt.ALPHA] = 0.3  # above REddyProc 1.3.3's 0.22 (DaytimeConfig.alpha_max): refit with the
    # previous window's alpha
    fit = dt.fit_lrc_window(_window(th), 150.0, 3.0, last_alpha=0.2)
    assert fit.ok and fit.alpha_fixed and fit.fallback == "alpha_fixed"
    assert fit.theta[dt.ALPHA] == 0.2
    first = dt.fit_lrc_window(_window(th), 150.0, 3.0, last_alpha=math.nan)
    assert first.alpha_fixed and first.theta[dt.ALPHA] == 0.22  # no previous window: 0.22


def test_failures_are_reported_not_raised() -> None:
    w = _window(TRUE)
    assert dt.fit_lrc_window(w, math.nan, 3.0, math.nan).status == "no_e0"
    assert dt.fit_lrc_window(w, 150.0, math.nan, math.nan).status == "no_rref_night"
    # beta0 = 30 fitted, beyond a bound of 20 (REddyProc: 250): rejected, not raised
    fit = dt.fit_lrc_window(w, 150.0, 3.0, math.nan, dt.DaytimeConfig(beta_max=20.0))
    assert not fit.ok and fit.status == "out_of_bounds"
    assert np.all(np.isnan(fit.theta))


def test_bfgs_matches_a_quadratic_minimum() -> None:
    def cost(p: np.ndarray) -> np.ndarray:
        return np.asarray(((p - np.array([1.0, -2.0])) ** 2 * np.array([1.0, 10.0])).sum(axis=1))

    x, f, ok, _ = dt.bfgs_vmmin(cost, np.zeros(2), reltol=1e-10)
    assert ok and f < 1e-8
    np.testing.assert_allclose(x, [1.0, -2.0], atol=1e-4)


def _synthetic_table(days: int = 40, seed: int = 1) -> tuple[pd.DataFrame, np.ndarray]:
    """Half-hourly table with a known model: alpha, beta0, k, rb constant, E0 = 120 K."""
    rng = np.random.default_rng(seed)
    n = days * 48
    ts = pd.date_range("2016-06-01", periods=n, freq="30min", tz="Etc/GMT+8")
    hour = np.arange(n) % 48 / 2.0
    rg = np.clip(900.0 * np.sin(np.pi * (hour - 6.0) / 12.0), 0.0, None)
    ta = 18.0 + 8.0 * np.sin(np.pi * (hour - 9.0) / 12.0) + rng.normal(0, 1.0, n)
    vpd = np.clip(5.0 + 25.0 * np.sin(np.pi * (hour - 9.0) / 12.0), 0.0, None)
    theta = np.array([0.03, 30.0, 0.06, 4.0, 120.0])
    model = dt.nee_lrc(theta, rg, vpd, ta + schema.ZERO_CELSIUS_K)
    table = pd.DataFrame(
        {
            schema.TIMESTAMP_START: ts,
            schema.NEE: model + rng.normal(0.0, 0.5, n),
            schema.TA: ta,
            schema.SW_IN: rg,
            schema.VPD: vpd,
        }
    )
    return table, model


def test_partition_recovers_synthetic_fluxes_and_is_consistent() -> None:
    table, model = _synthetic_table()
    res = dt.partition_daytime(table, SITE)
    out = res.table
    gpp, reco = out[dt.GPP_DT].to_numpy(), out[dt.RECO_DT].to_numpy()
    assert np.isfinite(gpp).all() and np.isfinite(reco).all()
    # the model NEE of each window, interpolated: GPP + NEE_model = Reco
    assert np.corrcoef(reco - gpp, model)[0, 1] > 0.99
    assert np.mean(reco - gpp) == pytest.approx(np.mean(model), abs=0.3)
    assert (gpp[table[schema.SW_IN].to_numpy() == 0.0] == 0.0).all()  # no light, no GPP
    wins = res.windows[res.windows["converged"]]
    assert len(wins) >= 15
    assert wins["alpha"].median() == pytest.approx(0.06, rel=0.2)
    assert wins["beta0_umol_m2_s"].median() == pytest.approx(30.0, rel=0.2)
    assert wins["e0_k"].median() == pytest.approx(120.0, rel=0.25)  # from night data
    assert set(out[dt.DT_QC].dropna().unique()) <= {0, 1, 2}
    summary = res.summary["blocks"]["2016"]
    assert summary["gpp_dt_sum_gc_m2"] == pytest.approx(gpp.sum() * 1800 * 12.011e-6)


def test_deterministic() -> None:
    table, _ = _synthetic_table(days=12)
    a = dt.partition_daytime(table, SITE).table[dt.GPP_DT].to_numpy()
    b = dt.partition_daytime(table, SITE).table[dt.GPP_DT].to_numpy()
    assert np.array_equal(a, b, equal_nan=True)


def test_bad_input_is_a_clear_error() -> None:
    table, _ = _synthetic_table(days=6)
    with pytest.raises(DataError, match=r"missing required column\(s\) \['vpd_hpa'\]"):
        dt.partition_daytime(table.drop(columns=[schema.VPD]), SITE, source="x.parquet")
    dark = table.assign(**{schema.SW_IN: 0.0})
    with pytest.raises(DataError, match="no daytime NEE"):
        dt.partition_daytime(dark, SITE)


def test_window_without_enough_day_data_is_reported() -> None:
    table, _ = _synthetic_table(days=20)
    day = table[schema.SW_IN] > 4.0
    gap = day & (
        table[schema.TIMESTAMP_START]
        < table[schema.TIMESTAMP_START].iloc[0] + pd.Timedelta(days=8)
    )
    table.loc[gap, schema.NEE] = np.nan
    res = dt.partition_daytime(table, SITE)
    status = res.windows.loc[res.windows["fit_set"] == dt.FIT_VPD, "status"]
    assert (status == "too_few_points").sum() >= 2
    assert (status == dt.OK).sum() >= 3
    assert np.isfinite(res.table[dt.GPP_DT]).all()  # held from the first good window


def test_stage_on_the_real_us_tw3_fortnight_writes_every_output(tmp_path) -> None:
    """The file-level stage on the real US-Tw3 slice (14 days, missing NEE and drivers):
    drivers and NEE_fsd by MDS, a GPP_DT and Reco_DT at every half hour, sums in the report."""
    from flux_helpers import US_SLICE, site

    from pernn import io
    from pernn.flux import clean
    from pernn.flux.config import CleanConfig, IngestConfig
    from pernn.flux.readers import read_flux_file

    raw = read_flux_file(US_SLICE, "US-Tw3", site(), IngestConfig())
    table, _ = clean.clean_table(raw, CleanConfig(), 30, US_SLICE)
    inp = io.write_parquet(table, tmp_path / "clean.parquet")
    out, win, rep = tmp_path / "day.parquet", tmp_path / "w.csv", tmp_path / "day.json"
    result = dt.run_partition_daytime(inp, out, win, rep)
    day = io.read_parquet(out)
    assert list(day.columns) == list(dt.OUTPUT_COLUMNS)
    assert len(day) == len(table)
    assert day[dt.GPP_DT].notna().all() and day[dt.RECO_DT].notna().all()
    assert (day[dt.NEE_SD].dropna() >= 0).all() and day[dt.NEE_SD].notna().mean() > 0.9
    summary = io.read_json(rep)
    (year,) = summary["annual_sums"]
    sums = summary["annual_sums"][year]
    # the sums are the half-hourly values x 1800 s x 12.011e-6 g C per µmol
    measured = np.flatnonzero(table[schema.NEE].notna().to_numpy())[0]
    gpp = result.table[dt.GPP_DT].to_numpy()[measured:].sum() * 1800 * 12.011e-6
    assert sums["gpp_dt_gc_m2"] == pytest.approx(gpp, rel=1e-6)
    assert sums["gpp_dt_gc_m2"] > 0 and sums["reco_dt_gc_m2"] > 0
    assert len(pd.read_csv(win)) == len(result.windows)
