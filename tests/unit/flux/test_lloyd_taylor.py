"""Lloyd-Taylor model and its REddyProc-style fits (Kelvin inside)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import curve_fit

from pernn.flux import lloyd_taylor as lt
from pernn.schema import LLOYD_TAYLOR_T0_K, LLOYD_TAYLOR_TREF_K, ZERO_CELSIUS_K


def test_constants_are_reddyproc_kelvin() -> None:
    # Lloyd & Taylor (1994) as REddyProc's fLloydTaylor (and the paper): Tref 15 degC,
    # T0 -46.02 degC (docs/partitioning.md; notes/authors-code.md §3 item 12)
    tref_c = LLOYD_TAYLOR_TREF_K - ZERO_CELSIUS_K
    t0_c = LLOYD_TAYLOR_T0_K - ZERO_CELSIUS_K
    assert tref_c == pytest.approx(15.0, abs=1e-12)
    assert t0_c == pytest.approx(-46.02, abs=1e-12)


def test_respiration_at_tref_is_rb_exactly() -> None:
    rb = np.array([0.5, 2.0, 7.3])
    e0 = np.array([50.0, 150.0, 400.0])
    t_k = 15.0 + ZERO_CELSIUS_K  # Celsius input converted once, as the partitioning does
    np.testing.assert_array_equal(lt.respiration(rb, e0, t_k), rb)


def test_respiration_value_by_hand() -> None:
    # 2 * exp(200 * (1/(288.15-227.13) - 1/(298.15-227.13))) = 2 * exp(200 * (1/61.02 - 1/71.02))
    expected = 2.0 * math.exp(200.0 * (1.0 / 61.02 - 1.0 / 71.02))
    assert lt.respiration(2.0, 200.0, 25.0 + ZERO_CELSIUS_K) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(3.17290, rel=1e-5)
    # the authors' code used T0 = +46.02 and Tref = 10 with T in degC (notes/authors-code.md
    # §2.2): a very different (and singular) curve
    authors = 2.0 * math.exp(200.0 * (1.0 / (10 - 46.02) - 1.0 / (25.0 - 46.02)))
    assert abs(authors - expected) > 1.0


def test_respiration_broadcasts_and_increases_with_temperature() -> None:
    t_k = np.linspace(263.15, 313.15, 11)
    r = lt.respiration(3.0, 120.0, t_k)
    assert r.shape == (11,)
    assert np.all(np.diff(r) > 0)


def _synthetic(n: int = 300, e0: float = 160.0, rb: float = 3.0, sd: float = 0.25, seed: int = 1):
    rng = np.random.default_rng(seed)
    t_k = ZERO_CELSIUS_K + rng.uniform(2.0, 24.0, n)
    y = lt.respiration(rb, e0, t_k) + rng.normal(0.0, sd, n)
    return t_k, y


def test_fit_rb_e0_matches_scipy_curve_fit() -> None:
    """Agreement within what the stopping rule promises, not within one CPU's last bits.

    R nls stops when the relative offset |Q1'r| / |Q2'r| <= tol. The Gauss-Newton step still
    to go then has |R delta| <= tol |Q2'r| = tol * s * sqrt(n - 2), so each estimate is within
    tol * sqrt(n - 2) of its standard errors of the least-squares optimum (to first order).
    scipy's Levenberg-Marquardt converges to the same optimum (xtol 1.5e-8, far tighter), so
    the bound below (a factor 2 for the linearisation) holds on any IEEE float64 machine."""
    t_k, y = _synthetic()
    fit = lt.fit_rb_e0(t_k, y)  # R nls's stopping rule (relative offset <= 1e-5)
    assert fit.converged, fit.message
    p, cov = curve_fit(
        lambda t, rb, e0: lt.respiration(rb, e0, t), t_k, y, p0=[2.0, 200.0], method="lm"
    )
    se = np.sqrt(np.diag(cov))
    bound = 2.0 * lt.NLS_TOL * math.sqrt(t_k.size - 2)
    assert abs(fit.rb - p[0]) <= bound * se[0]
    assert abs(fit.e0_k - p[1]) <= bound * se[1]
    # standard errors: both from (J'J)^-1 RSS / (n - 2), at points within `bound` se apart
    assert fit.rb_se == pytest.approx(se[0], rel=1e-3)
    assert fit.e0_se == pytest.approx(se[1], rel=1e-3)
    assert fit.e0_k == pytest.approx(160.0, rel=0.05)
    assert fit.rb == pytest.approx(3.0, rel=0.05)


def test_fit_reports_a_tolerance_it_cannot_reach() -> None:
    """tol = 0 asks for an exact zero gradient, which rounding never gives: the fit must stop
    and say why (as R nls does), with NaN estimates, never loop or return a half-converged
    value as converged. (A tolerance like 1e-10 sits at the edge of float64 and converges on
    some CPUs and not on others: the test suite does not depend on which.)"""
    t_k, y = _synthetic()
    fit = lt.fit_rb_e0(t_k, y, tol=0.0)
    assert not fit.converged
    assert fit.message in {
        "step factor reduced below minFactor",
        f"no convergence in {lt.NLS_MAX_ITER} iterations",
    }
    assert math.isnan(fit.rb) and math.isnan(fit.e0_k)
    assert fit.iterations <= lt.NLS_MAX_ITER


def test_fit_fails_like_nls_on_constant_temperature() -> None:
    t_k = np.full(20, 288.15)
    y = np.linspace(2.0, 3.0, 20)
    fit = lt.fit_rb_e0(t_k, y)
    assert not fit.converged
    assert "singular" in fit.message
    assert math.isnan(fit.e0_k)


def test_fit_needs_three_points() -> None:
    fit = lt.fit_rb_e0([280.0, 290.0], [1.0, 2.0])
    assert not fit.converged and fit.n == 2


def test_trimming_drops_points_outside_5th_95th_percentiles() -> None:
    t_k, y = _synthetic(n=100, sd=0.1, seed=3)
    y = y.copy()
    y[[5, 50, 90]] += np.array([15.0, -12.0, 20.0])  # gross outliers
    first, trimmed = lt.fit_rb_e0_trimmed(t_k, y, trim_percent=5.0)
    assert trimmed is not None and trimmed.converged
    # R quantile type 7 on 100 residuals: keep order statistics 6..95 -> 90 points
    assert trimmed.n == 90
    assert trimmed.e0_se < first.e0_se / 5  # the outliers dominated the untrimmed fit
    assert trimmed.e0_k == pytest.approx(160.0, rel=0.05)


def test_fit_rb_fixed_e0_is_regression_through_origin() -> None:
    t_k = ZERO_CELSIUS_K + np.array([3.0, 8.0, 12.0, 20.0])
    y = 2.5 * lt.respiration(1.0, 140.0, t_k)
    fit = lt.fit_rb_fixed_e0(t_k, y, 140.0)
    assert fit.rb == pytest.approx(2.5, rel=1e-12)
    assert fit.rb_se == pytest.approx(0.0, abs=1e-12)
    noisy = y + np.array([0.1, -0.1, 0.05, -0.05])
    x = lt.respiration(1.0, 140.0, t_k)
    assert lt.fit_rb_fixed_e0(t_k, noisy, 140.0).rb == pytest.approx((x @ noisy) / (x @ x))
