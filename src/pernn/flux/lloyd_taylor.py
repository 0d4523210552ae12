"""Lloyd & Taylor (1994) respiration model and its fits, in Kelvin throughout.

    R(T) = rb * exp(E0 * (1 / (Tref - T0) - 1 / (T - T0)))

with T, Tref and T0 in Kelvin, E0 in K and rb (the respiration at Tref) in µmol m-2 s-1.
REddyProc's constants: Tref = 15 °C (288.15 K), T0 = -46.02 °C (227.13 K), so ``R(Tref) == rb``
exactly. Callers holding °C convert once with :data:`pernn.schema.ZERO_CELSIUS_K`.

Two fits, both as REddyProc does them (``fOptimSingleE0`` and ``sRegrRref``):

- :func:`fit_rb_e0`: non-linear least squares for (rb, E0) by Gauss-Newton with step halving,
  started at (2, 200), with R ``nls``'s convergence test, iteration limit and failure modes
  (singular gradient, step factor below 1/1024, non-finite model); a failed fit returns
  ``converged=False`` instead of raising.
- :func:`fit_rb_fixed_e0`: rb by linear regression through the origin with E0 fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pernn.schema import LLOYD_TAYLOR_T0_K, LLOYD_TAYLOR_TREF_K

FloatArray = NDArray[np.float64]

# R nls() defaults (nls.control): maxiter 50, tol 1e-5, minFactor 1/1024; LINPACK qr() rank tol.
NLS_MAX_ITER = 50
NLS_TOL = 1e-5
NLS_MIN_FACTOR = 1.0 / 1024.0
QR_RANK_TOL = 1e-7
NLS_START = (2.0, 200.0)  # REddyProc's start values (RRef = 2, E0 = 200)


def respiration(
    rb: ArrayLike,
    e0_k: ArrayLike,
    t_k: ArrayLike,
    tref_k: float = LLOYD_TAYLOR_TREF_K,
    t0_k: float = LLOYD_TAYLOR_T0_K,
) -> FloatArray:
    """Lloyd-Taylor respiration (µmol m-2 s-1) at temperature ``t_k`` (Kelvin); broadcasts.

    >>> float(respiration(3.0, 150.0, 288.15))
    3.0
    """
    rb_a = np.asarray(rb, dtype=np.float64)
    e0_a = np.asarray(e0_k, dtype=np.float64)
    t_a = np.asarray(t_k, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return np.asarray(
            rb_a * np.exp(e0_a * (1.0 / (tref_k - t0_k) - 1.0 / (t_a - t0_k))), dtype=np.float64
        )


def arrhenius_term(
    t_k: ArrayLike, tref_k: float = LLOYD_TAYLOR_TREF_K, t0_k: float = LLOYD_TAYLOR_T0_K
) -> FloatArray:
    """``1/(Tref - T0) - 1/(T - T0)`` (K-1): the exponent of the model per unit E0."""
    t_a = np.asarray(t_k, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(1.0 / (tref_k - t0_k) - 1.0 / (t_a - t0_k), dtype=np.float64)


@dataclass(frozen=True)
class NlsFit:
    """Result of one non-linear (rb, E0) fit; NaN estimates when ``converged`` is False."""

    rb: float
    e0_k: float
    rb_se: float
    e0_se: float
    n: int
    converged: bool
    message: str  # "converged" or why the fit failed (as R nls would stop)
    iterations: int

    @staticmethod
    def failed(n: int, message: str, iterations: int = 0) -> NlsFit:
        nan = math.nan
        return NlsFit(nan, nan, nan, nan, n, False, message, iterations)


def _model(
    rb: float, e0: float, d: FloatArray, y: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """Residuals y - f and the two gradient columns at (rb, e0), or None if not finite."""
    with np.errstate(over="ignore", invalid="ignore"):
        g = np.exp(e0 * d)
        f = rb * g
        j2 = f * d
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(j2))):
        return None
    return y - f, g, j2


def _qr2(j1: FloatArray, j2: FloatArray) -> tuple[FloatArray, FloatArray, float, float, float]:
    """Thin QR of the n x 2 matrix [j1 j2] by (re-orthogonalised) Gram-Schmidt.

    Returns q1, q2, r11, r12, r22; r22 == 0 flags a rank-deficient (singular) gradient."""
    r11 = float(np.sqrt(j1 @ j1))
    if not r11 > 0.0:
        return j1, j2, 0.0, 0.0, 0.0
    q1 = j1 / r11
    r12 = float(q1 @ j2)
    v = j2 - r12 * q1
    c = float(q1 @ v)  # one re-orthogonalisation pass keeps q2 orthogonal to working precision
    v = v - c * q1
    r12 += c
    r22 = float(np.sqrt(v @ v))
    norm2 = float(np.sqrt(j2 @ j2))
    if not r22 > QR_RANK_TOL * norm2:
        return q1, v, r11, r12, 0.0
    return q1, v / r22, r11, r12, r22


def fit_rb_e0(
    t_k: ArrayLike,
    resp: ArrayLike,
    tref_k: float = LLOYD_TAYLOR_TREF_K,
    t0_k: float = LLOYD_TAYLOR_T0_K,
    start: tuple[float, float] = NLS_START,
    max_iter: int = NLS_MAX_ITER,
    tol: float = NLS_TOL,
    min_factor: float = NLS_MIN_FACTOR,
) -> NlsFit:
    """Least-squares (rb, E0) of the Lloyd-Taylor model, as R ``nls`` (Gauss-Newton) fits it.

    Convergence: the relative-offset criterion ``|Q1'r| / |Q2'r| <= tol`` (Bates & Watts, as
    R); each Gauss-Newton step is halved until the residual sum of squares does not increase.
    Standard errors from ``(J'J)^-1 * RSS / (n - 2)`` at the solution, as ``summary.nls``.
    """
    t = np.asarray(t_k, dtype=np.float64)
    y = np.asarray(resp, dtype=np.float64)
    n = int(y.size)
    if n != t.size:
        raise ValueError("t_k and resp must have the same length")
    if n < 3:
        return NlsFit.failed(n, "fewer than 3 points")
    d = arrhenius_term(t, tref_k, t0_k)
    rb, e0 = float(start[0]), float(start[1])
    state = _model(rb, e0, d, y)
    if state is None:
        return NlsFit.failed(n, "non-finite model at start values")
    r, j1, j2 = state
    dev = float(r @ r)
    fac = 1.0
    converged = False
    it = 0
    for it in range(max_iter):
        q1, q2, r11, r12, r22 = _qr2(j1, j2)
        if r22 == 0.0:
            return NlsFit.failed(n, "singular gradient", it)
        qtr1, qtr2 = float(q1 @ r), float(q2 @ r)
        perp = r - qtr1 * q1 - qtr2 * q2
        perp2 = float(perp @ perp)
        proj2 = qtr1 * qtr1 + qtr2 * qtr2
        if perp2 == 0.0 or math.sqrt(proj2 / perp2) <= tol:
            converged = perp2 > 0.0 or proj2 == 0.0
            break
        # Gauss-Newton increment: R @ incr = Q'r
        inc_e0 = qtr2 / r22
        inc_rb = (qtr1 - r12 * inc_e0) / r11
        while fac >= min_factor:
            new_rb, new_e0 = rb + fac * inc_rb, e0 + fac * inc_e0
            new_state = _model(new_rb, new_e0, d, y)
            if new_state is None:
                return NlsFit.failed(n, "non-finite model during iterations", it)
            new_dev = float(new_state[0] @ new_state[0])
            if new_dev <= dev:
                rb, e0, dev = new_rb, new_e0, new_dev
                r, j1, j2 = new_state
                fac = min(2.0 * fac, 1.0)
                break
            fac /= 2.0
        if fac < min_factor:
            return NlsFit.failed(n, "step factor reduced below minFactor", it)
    if not converged:
        return NlsFit.failed(n, f"no convergence in {max_iter} iterations", it)
    q1, q2, r11, r12, r22 = _qr2(j1, j2)
    if r22 == 0.0:
        return NlsFit.failed(n, "singular gradient at solution", it)
    s2 = dev / (n - 2)
    # (R'R)^-1 = R^-1 R^-T with R = [[r11, r12], [0, r22]]
    var_e0 = s2 / (r22 * r22)
    var_rb = s2 * (1.0 / (r11 * r11) + (r12 * r12) / (r11 * r11 * r22 * r22))
    return NlsFit(rb, e0, math.sqrt(var_rb), math.sqrt(var_e0), n, True, "converged", it)


def fit_rb_e0_trimmed(
    t_k: ArrayLike,
    resp: ArrayLike,
    trim_percent: float = 5.0,
    tref_k: float = LLOYD_TAYLOR_TREF_K,
    t0_k: float = LLOYD_TAYLOR_T0_K,
) -> tuple[NlsFit, NlsFit | None]:
    """REddyProc's ``fOptimSingleE0``: fit, keep the points whose residuals lie between the
    ``trim_percent`` and ``100 - trim_percent`` percentiles (R quantile type 7), refit from the
    same start values. Returns (untrimmed fit, trimmed fit or None if the first fit failed)."""
    t = np.asarray(t_k, dtype=np.float64)
    y = np.asarray(resp, dtype=np.float64)
    first = fit_rb_e0(t, y, tref_k, t0_k)
    if not first.converged:
        return first, None
    resid = y - respiration(first.rb, first.e0_k, t, tref_k, t0_k)
    lo, hi = np.quantile(resid, [trim_percent / 100.0, 1.0 - trim_percent / 100.0])
    keep = (resid >= lo) & (resid <= hi)
    return first, fit_rb_e0(t[keep], y[keep], tref_k, t0_k)


@dataclass(frozen=True)
class LinearRbFit:
    rb: float
    rb_se: float
    n: int


def fit_rb_fixed_e0(
    t_k: ArrayLike,
    resp: ArrayLike,
    e0_k: float,
    tref_k: float = LLOYD_TAYLOR_TREF_K,
    t0_k: float = LLOYD_TAYLOR_T0_K,
) -> LinearRbFit:
    """rb with E0 fixed: ``lm(R ~ 0 + LT(1, E0, T))`` as REddyProc's ``sRegrRref``."""
    x = respiration(1.0, e0_k, t_k, tref_k, t0_k)
    y = np.asarray(resp, dtype=np.float64)
    sxx, sxy, syy = float(x @ x), float(x @ y), float(y @ y)
    return LinearRbFit(*rb_through_origin(sxx, sxy, syy, y.size))


def rb_through_origin(sxx: float, sxy: float, syy: float, n: int) -> tuple[float, float, int]:
    """rb, its standard error and n of ``y = rb * x`` from the sums ``x'x``, ``x'y``, ``y'y``."""
    if n < 1 or not sxx > 0.0:
        return math.nan, math.nan, n
    rb = sxy / sxx
    rss = max(syy - sxy * sxy / sxx, 0.0)
    se = math.sqrt(rss / (n - 1) / sxx) if n > 1 else math.nan
    return rb, se, n
