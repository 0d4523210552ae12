"""Daytime flux partitioning as REddyProc 1.3.3's ``sGLFluxPartition`` (Lasslop et al. 2010).

Model, per window, with T in Kelvin inside (the table carries °C)::

    NEE = -GPP + Reco
    GPP = alpha * beta * Rg / (alpha * Rg + beta),   beta = beta0 * exp(-k * (VPD - VPD0))
                                                      if VPD > VPD0 (10 hPa), else beta0
    Reco = rb * exp(E0 * (1 / (Tref - T0) - 1 / (T - T0)))      Tref = 15 °C, T0 = -46.02 °C

Steps per block (a calendar year by default, as the reference runs; see docs/partitioning.md,
"Daytime partitioning"):

1. Windows: 4-day windows every 2 days on REddyProc's record grid (``applyWindows``); night
   windows of 12 days around the same centres.
2. Night (``Rg <= 4`` and potential radiation 0): E0 per night window by non-linear least
   squares of (R at the median temperature, E0), accepted inside 50..400 K; failed windows
   refitted with 24- and 48-day windows; E0 smoothed across windows by Gaussian-process
   regression (REddyProc: ``mlegp``); rb at 15 °C per night window with that E0 (regression
   through the origin), gaps filled forward.
3. Day (``Rg > 4`` and potential radiation > 0): per window, weighted least squares of
   (k, beta0, alpha, rb) with E0 fixed and REddyProc's weak priors, from three starts; the
   fallbacks k = 0 and alpha = previous good window's alpha, and REddyProc's bounds.
4. GPP_DT and Reco_DT at every half hour: both neighbouring windows' predictions, weighted
   linearly by the distance in records to the windows' mean valid record.

Failed windows are listed in the per-window table with their reason, never raised; unusable
input (missing columns, no daytime data at all) is a :class:`~pernn.errors.DataError`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

from pernn import schema
from pernn.errors import ConfigError, DataError
from pernn.flux import lloyd_taylor as lt
from pernn.flux.partition import check_input
from pernn.flux.solar import local_standard_time, potential_radiation_for_intervals

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Columns (daytime partitioning only; the shared names live in pernn.schema).
NEE_SD = "nee_fsd_umol_m2_s"  # optional input: NEE uncertainty (MDS NEE_fsd), µmol m-2 s-1
GPP_DT = "gpp_dt_umol_m2_s"  # gross primary production, daytime method, µmol m-2 s-1
RECO_DT = "reco_dt_umol_m2_s"  # ecosystem respiration, daytime method, µmol m-2 s-1
DT_QC = "dt_qc"  # 0 good fit, 1 a parameter fixed (k or alpha), 2 next fit > 14 days away

C_G_PER_UMOL = 12.011e-6  # g C per µmol CO2: µmol m-2 s-1 x 1800 s x this = g C m-2 per half hour

REQUIRED_COLUMNS = (schema.TIMESTAMP_START, schema.NEE, schema.TA, schema.SW_IN, schema.VPD)

# Window status values of the per-window table.
OK = "ok"
STATUSES = (
    OK,
    "no_e0",  # REddyProc 1010
    "too_few_points",  # 1011
    "no_rref_night",  # REddyProc stops ("must provide finite RRefNight")
    "not_converged",  # optim convergence != 0
    "out_of_bounds",  # 1002: alpha, rb, beta0 < 0, beta0 >= 250, or beta0 > 100 with SE >= it
    "covariance_failed",  # 1005 / 1006
)
FIT_VPD = "vpd"
FIT_NO_VPD = "no_vpd"  # REddyProc's refit with isNeglectVPDEffect for rows without VPD

PARAMS = ("k", "beta0", "alpha", "rb", "e0")  # REddyProc's theta order (k, beta, alpha, RRef, E0)
K, BETA, ALPHA, RB, E0 = range(5)

Scope = Literal["year", "record"]


@dataclass(frozen=True)
class DaytimeConfig:
    """REddyProc 1.3.3 ``partGLControl()`` defaults, except ``nBootUncertainty`` (see docs)."""

    scope: Scope = "year"  # one partitioning per calendar year (the references), or the record
    use_solar_time: bool = True  # potential radiation in solar time (REddyProc's default)
    rg_night_max: float = 4.0  # night: Rg <= 4 W m-2 and potential radiation 0 (Lasslop 2010)
    rg_day_min: float = 4.0  # day: Rg > 4 W m-2 and potential radiation > 0
    window_days: int = 4  # daytime LRC window (winSizeDays)
    step_days: int = 2  # windows move by 2 days (strideInDays)
    night_window_days: int = 12  # night E0 / rb window around the same centre (winSizeNight)
    night_window_extend_days: tuple[int, ...] = (24, 48)  # refits of failed E0 windows
    min_records: int = 10  # minNRecInDayWindow, for day and night windows
    freezing_c: float = -1.0  # night records with T <= -1 °C dropped ...
    freezing_min_left: int = 12  # ... if at least 12 records remain (isValidNightRecord)
    e0_start_k: float = 100.0  # nls start of E0 when the previous window has none
    e0_max_iter: int = 20  # nls maxiter of the night E0 fit
    e0_min_k: float = 50.0  # night E0 accepted within [50, 400] K
    e0_max_k: float = 400.0
    smooth_e0: bool = True  # smoothTempSensEstimateAcrossTime (Gaussian process)
    vpd0_hpa: float = 10.0  # VPD0
    alpha_max: float = 0.22  # alpha above it: refit with alpha fixed at the last good alpha
    beta_max: float = 250.0  # beta0 >= 250 rejected
    beta_uncertain_min: float = 100.0  # beta0 > 100 with SE >= beta0 rejected
    prior_k: float = 0.05  # prior location (and start) of k, hPa-1
    prior_alpha: float = 0.1  # prior location (and start) of alpha
    prior_beta_quantiles: tuple[float, float] = (0.03, 0.97)  # beta0 prior = |q03 - q97| of NEE
    prior_sd: tuple[float, float, float, float] = (50.0, 600.0, 10.0, 80.0)  # k, beta0, alpha, rb
    beta_start_factors: tuple[float, ...] = (1.0, 1.3, 0.8)  # three starts of beta0
    sd_missing_fraction: float = 0.2  # missing NEE sd := max(0.7, 0.2 * |NEE|)
    sd_missing_min: float = 0.7
    sd_lower_quantile: float | None = 0.3  # sd raised to its 30th percentile in each window
    refit_missing_vpd: bool = True  # isRefitMissingVPDWithNeglectVPDEffect
    qc_far_days: float = 14.0  # dt_qc = 2 beyond this distance to the next fit
    lrc_reltol: float = 1e-3  # LRCFitConvergenceTolerance: optim BFGS reltol
    tref_k: float = schema.LLOYD_TAYLOR_TREF_K
    t0_k: float = schema.LLOYD_TAYLOR_T0_K

    def __post_init__(self) -> None:
        checks = {
            "window_days": self.window_days >= 2 and self.window_days % 2 == 0,
            "step_days": self.step_days >= 1,
            "night_window_days": self.night_window_days >= 2 and self.night_window_days % 2 == 0,
            "night_window_extend_days": all(
                d >= 2 and d % 2 == 0 for d in self.night_window_extend_days
            ),
            "min_records": self.min_records >= 5,
            "e0_min_k": 0.0 < self.e0_min_k < self.e0_max_k,
            "alpha_max": self.alpha_max > 0.0,
            "beta_max": self.beta_max > 0.0,
            "prior_sd": all(s > 0.0 for s in self.prior_sd),
            "beta_start_factors": len(self.beta_start_factors) >= 1,
            "sd_missing_min": self.sd_missing_min > 0.0,
            "sd_lower_quantile": self.sd_lower_quantile is None
            or 0.0 <= self.sd_lower_quantile < 1.0,
            "t0_k": 0.0 < self.t0_k < self.tref_k,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"daytime partitioning: invalid value(s) for {bad}")


@dataclass(frozen=True)
class DaytimeResult:
    """``table``: the input rows plus GPP_DT, RECO_DT and DT_QC; ``windows``: one row per window
    (and fit set); ``summary``: per block counts, medians and sums."""

    table: pd.DataFrame
    windows: pd.DataFrame
    summary: dict[str, Any]


# --------------------------------------------------------------------------------------------
# the light response model


def vpd_factor(k: float, vpd: ArrayLike, vpd0: float = 10.0) -> FloatArray:
    """``beta / beta0``: ``exp(-k (VPD - VPD0))`` above VPD0, else 1; with k == 0 always 1 (also
    where VPD is missing, as REddyProc's ``fixVPD = (k == 0)``)."""
    v = np.asarray(vpd, dtype=np.float64)
    if k == 0.0:
        return np.ones_like(v)
    with np.errstate(over="ignore", invalid="ignore"):
        f = np.where(v > vpd0, np.exp(-k * (v - vpd0)), 1.0)
    return np.asarray(np.where(np.isnan(v), np.nan, f), dtype=np.float64)


def gpp_lrc(theta: ArrayLike, rg: ArrayLike, vpd: ArrayLike, vpd0: float = 10.0) -> FloatArray:
    """Rectangular hyperbola with VPD limitation; ``theta`` = (k, beta0, alpha, rb, E0)."""
    th = np.asarray(theta, dtype=np.float64)
    amax = th[BETA] * vpd_factor(float(th[K]), vpd, vpd0)
    r = np.asarray(rg, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.asarray(amax * th[ALPHA] * r / (th[ALPHA] * r + amax), dtype=np.float64)


def nee_lrc(
    theta: ArrayLike,
    rg: ArrayLike,
    vpd: ArrayLike,
    t_k: ArrayLike,
    vpd0: float = 10.0,
    tref_k: float = schema.LLOYD_TAYLOR_TREF_K,
    t0_k: float = schema.LLOYD_TAYLOR_T0_K,
) -> FloatArray:
    """Modelled NEE = Reco - GPP (µmol m-2 s-1) at Rg (W m-2), VPD (hPa) and T (Kelvin)."""
    th = np.asarray(theta, dtype=np.float64)
    reco = lt.respiration(th[RB], th[E0], t_k, tref_k, t0_k)
    return np.asarray(reco - gpp_lrc(th, rg, vpd, vpd0), dtype=np.float64)


# --------------------------------------------------------------------------------------------
# one window


@dataclass(frozen=True)
class WindowData:
    """Valid daytime records of one window: NEE, its sd, Rg, VPD (hPa), T (Kelvin)."""

    nee: FloatArray
    sd: FloatArray
    rg: FloatArray
    vpd: FloatArray
    t_k: FloatArray


@dataclass(frozen=True)
class LrcFit:
    """One light-response fit: all five parameters (E0 fixed), SEs of the fitted ones."""

    theta: FloatArray  # (k, beta0, alpha, rb, E0); NaN when the fit failed
    se: FloatArray
    status: str
    vpd_fixed: bool  # k not fitted (k = 0, or no VPD above VPD0 in the window)
    alpha_fixed: bool  # alpha fixed at the previous good window's alpha
    cost: float
    nfev: int

    @property
    def ok(self) -> bool:
        return self.status == OK

    @property
    def fallback(self) -> str:
        parts = [
            p for p, on in (("k_fixed", self.vpd_fixed), ("alpha_fixed", self.alpha_fixed)) if on
        ]
        return "+".join(parts) if parts else "none"


@dataclass(frozen=True)
class _Opt:
    theta: FloatArray  # NaN where the optimisation broke down
    converged: bool
    cost: float
    jac: FloatArray  # Jacobian of the weighted residuals (observations and priors)
    nfev: int


OPTIM_NDEPS = 1e-3  # R optim: central-difference step of the numerical gradient
OPTIM_MAXIT = 100  # R optim: BFGS maxit
_STEPREDN, _ACCTOL, _RELTEST = 0.2, 1e-4, 10.0  # R vmmin constants


def bfgs_vmmin(
    cost: Any, x0: FloatArray, reltol: float, maxit: int = OPTIM_MAXIT, ndeps: float = OPTIM_NDEPS
) -> tuple[FloatArray, float, bool, int]:
    """R's ``optim(method = "BFGS")`` (``vmmin``) with its numerical central-difference
    gradient: variable-metric updates, backtracking line search (step x 0.2, Armijo 1e-4),
    stop when an accepted step changes the cost by no more than ``reltol * (|f| + reltol)``.
    ``cost`` maps an (m, p) array of parameter vectors to m costs (gradients in one call).
    Returns (x, f, converged, evaluations); converged is False when ``maxit`` was reached."""
    n = x0.size
    eye = np.eye(n)

    def f1(x: FloatArray) -> float:
        return float(cost(x[None, :])[0])

    def grad(x: FloatArray) -> FloatArray:
        pts = np.vstack([x + ndeps * eye, x - ndeps * eye])
        v = cost(pts)
        return np.asarray((v[:n] - v[n:]) / (2.0 * ndeps), dtype=np.float64)

    b = x0.astype(np.float64).copy()
    f = f1(b)
    if not math.isfinite(f):
        return b, f, False, 1
    fmin = f
    nfev = 1 + 2 * n
    g = grad(b)
    it, gradcount, ilast = 1, 1, 1
    B = eye.copy()
    while True:
        if ilast == gradcount:
            B = eye.copy()
        X, c = b.copy(), g.copy()
        t = -B @ g
        gradproj = float(t @ g)
        count = 0
        if gradproj < 0.0:
            step = 1.0
            accpoint = False
            while True:
                bn = X + step * t
                count = int(np.sum(_RELTEST + bn == _RELTEST + X))
                if count < n:
                    f = f1(bn)
                    nfev += 1
                    accpoint = math.isfinite(f) and f <= fmin + gradproj * step * _ACCTOL
                    if not accpoint:
                        step *= _STEPREDN
                if count == n or accpoint:
                    break
            b = bn
            enough = abs(f - fmin) > reltol * (abs(fmin) + reltol)
            if not enough:
                count = n
                fmin = f
            if count < n:
                fmin = f
                g = grad(b)
                nfev += 2 * n
                gradcount += 1
                it += 1
                t = step * t
                c = g - c
                d1 = float(t @ c)
                if d1 > 0:
                    Bc = B @ c
                    d2 = 1.0 + float(Bc @ c) / d1
                    B = B + (d2 * np.outer(t, t) - np.outer(Bc, t) - np.outer(t, Bc)) / d1
                else:
                    ilast = gradcount
            elif ilast < gradcount:
                count = 0
                ilast = gradcount
        else:
            count = 0
            if ilast == gradcount:
                count = n
            else:
                ilast = gradcount
        if it >= maxit:
            break
        if gradcount - ilast > 2 * n:
            ilast = gradcount
        if count == n and ilast == gradcount:
            break
    return b, fmin, it < maxit, nfev


def _optimise(
    theta0: FloatArray,
    i_opt: list[int],
    prior: FloatArray,
    prior_sd: FloatArray,
    w: WindowData,
    flux_sd: FloatArray,
    cfg: DaytimeConfig,
) -> _Opt:
    """Minimise REddyProc's cost ``sum(((NEP_mod - NEP) / sd)^2) + sum(((p - prior) / sd_p)^2)``
    over the parameters ``i_opt`` with R's BFGS (unbounded, as REddyProc; its bounds are checked
    after the fit)."""
    idx = np.asarray(i_opt)
    d = lt.arrhenius_term(w.t_k, cfg.tref_k, cfg.t0_k)
    nep = -w.nee
    dv = np.where(w.vpd > cfg.vpd0_hpa, w.vpd - cfg.vpd0_hpa, 0.0)
    k_fixed_zero = K not in i_opt and theta0[K] == 0.0

    pos = {j: c for c, j in enumerate(i_opt)}
    prior_o, prior_sd_o = prior[idx], prior_sd[idx]

    def col(p: FloatArray, j: int) -> FloatArray | float:
        return p[:, pos[j] : pos[j] + 1] if j in pos else float(theta0[j])

    def residuals(p: FloatArray) -> FloatArray:
        """Observation residuals, one row per parameter vector (errors silenced by caller)."""
        e = 1.0 if k_fixed_zero else np.exp(-col(p, K) * dv)
        amax = col(p, BETA) * e
        ar = col(p, ALPHA) * w.rg
        reco = col(p, RB) * tf
        return np.asarray((amax * ar / (ar + amax) - reco - nep) / flux_sd, dtype=np.float64)

    def cost(p: FloatArray) -> FloatArray:
        r = residuals(p)
        v = np.einsum("ij,ij->i", r, r) + np.sum(((p - prior_o) / prior_sd_o) ** 2, axis=1)
        return np.asarray(np.where(np.isfinite(v), v, np.inf), dtype=np.float64)

    tf = np.exp(theta0[E0] * d)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        x, fmin, converged, nfev = bfgs_vmmin(cost, theta0[idx], cfg.lrc_reltol)
        th = theta0.copy()
        th[idx] = x
        if not (np.all(np.isfinite(th)) and math.isfinite(fmin)):
            return _Opt(np.full(5, np.nan), False, math.inf, np.zeros((0, idx.size)), nfev)
        # Jacobian of all residuals by central differences (for the curvature covariance)
        eye = OPTIM_NDEPS * np.eye(idx.size)
        j_obs = (residuals(x + eye) - residuals(x - eye)) / (2.0 * OPTIM_NDEPS)
    jac = np.vstack([j_obs.T, np.diag(1.0 / prior_sd_o)])
    return _Opt(th, converged, fmin, np.asarray(jac, dtype=np.float64), nfev)


def fit_lrc_window(
    w: WindowData,
    e0_k: float,
    rb_night: float,
    last_alpha: float,
    cfg: DaytimeConfig = DaytimeConfig(),
    neglect_vpd: bool = False,
    e0_sd: float = math.nan,
) -> LrcFit:
    """REddyProc's ``fitLRC`` + ``optimLRCBounds`` for one window (see the module docstring).

    ``last_alpha``: alpha of the previous good window (NaN: none yet, then 0.22 is used)."""
    nan5 = np.full(5, np.nan)
    if not math.isfinite(e0_k):
        return LrcFit(nan5, nan5, "no_e0", False, False, math.nan, 0)
    if not math.isfinite(rb_night):
        return LrcFit(nan5, nan5, "no_rref_night", False, False, math.nan, 0)
    q_lo, q_hi = np.quantile(w.nee, cfg.prior_beta_quantiles)
    prior = np.array([cfg.prior_k, abs(q_lo - q_hi), cfg.prior_alpha, rb_night, e0_k])
    prior_sd = np.array([*cfg.prior_sd, np.nan])
    flux_sd = w.sd
    if cfg.sd_lower_quantile is not None:
        flux_sd = np.maximum(w.sd, np.quantile(w.sd, cfg.sd_lower_quantile))
    alpha_fix = last_alpha if math.isfinite(last_alpha) else cfg.alpha_max
    no_high_vpd = not bool(np.any(w.vpd >= cfg.vpd0_hpa))

    def i_opt(vpd_fixed: bool, alpha_fixed: bool) -> list[int]:
        return [
            i
            for i, fixed in ((K, vpd_fixed), (BETA, False), (ALPHA, alpha_fixed), (RB, False))
            if not fixed
        ]

    def bad_k(o: _Opt) -> bool:
        return bool(np.isnan(o.theta[K]) or o.theta[K] < 0.0)

    def bad_alpha(o: _Opt) -> bool:
        return bool(np.isnan(o.theta[ALPHA]) or o.theta[ALPHA] > cfg.alpha_max)

    candidates: list[tuple[_Opt, bool, bool, str]] = []
    for factor in cfg.beta_start_factors:
        theta0 = prior.copy()
        theta0[BETA] = prior[BETA] * factor
        vpd_fixed = neglect_vpd or no_high_vpd
        alpha_fixed = False
        if neglect_vpd:
            theta0[K] = 0.0

        def run(theta0: FloatArray, vf: bool, af: bool) -> _Opt:
            return _optimise(theta0, i_opt(vf, af), prior, prior_sd, w, flux_sd, cfg)

        o = run(theta0, vpd_fixed, alpha_fixed)
        if bad_k(o):
            vpd_fixed, theta0[K] = True, 0.0
            o = run(theta0, vpd_fixed, alpha_fixed)
            if bad_alpha(o):
                alpha_fixed, theta0[ALPHA] = True, alpha_fix
                o = run(theta0, vpd_fixed, alpha_fixed)
        elif bad_alpha(o):
            alpha_fixed, theta0[ALPHA] = True, alpha_fix
            o = run(theta0, vpd_fixed, alpha_fixed)
            if bad_k(o):
                vpd_fixed, theta0[K] = True, 0.0
                o = run(theta0, vpd_fixed, alpha_fixed)
        status = OK
        if not o.converged:
            status = "not_converged"
        else:
            th = o.theta
            if th[ALPHA] < 0 or th[RB] < 0 or th[BETA] < 0 or th[BETA] >= cfg.beta_max:
                status = "out_of_bounds"
        candidates.append((o, vpd_fixed, alpha_fixed, status))
    good = [c for c in candidates if c[3] == OK]
    if not good:
        o, vf, af, status = candidates[0]
        return LrcFit(nan5, nan5, status, vf, af, o.cost, o.nfev)
    o, vf, af, _ = min(good, key=lambda c: c[0].cost)  # first of equal costs, as which.min
    # curvature covariance (REddyProc nBootUncertainty = 0): solve(Hessian), Hessian = 2 J'J
    idx = i_opt(vf, af)
    hess = 2.0 * o.jac.T @ o.jac
    cov: NDArray[Any] = np.zeros((len(idx), len(idx)))
    try:
        if hess[0, 0] < 1e-8:
            cov[1:, 1:] = np.linalg.inv(hess[1:, 1:])
        else:
            cov = np.linalg.inv(hess)
    except np.linalg.LinAlgError:
        return LrcFit(nan5, nan5, "covariance_failed", vf, af, o.cost, o.nfev)
    if np.any(np.diag(cov) < 0):
        return LrcFit(nan5, nan5, "covariance_failed", vf, af, o.cost, o.nfev)
    se = np.full(5, np.nan)
    se[idx] = np.sqrt(np.diag(cov))
    se[E0] = e0_sd
    th = o.theta
    if th[BETA] > cfg.beta_uncertain_min and se[BETA] >= th[BETA]:
        return LrcFit(nan5, nan5, "out_of_bounds", vf, af, o.cost, o.nfev)
    return LrcFit(th, se, OK, vf, af, o.cost, o.nfev)


# --------------------------------------------------------------------------------------------
# night-time temperature sensitivity and basal respiration


@dataclass(frozen=True)
class Windows:
    """REddyProc's ``applyWindows`` geometry on a record grid of ``n`` rows (0-based)."""

    n: int
    centre: NDArray[np.int64]  # iCentralRec - 1
    day_start: NDArray[np.int64]  # first day (1-based) of the reference window

    def bounds(self, size_days: int, spd: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """[start, end) rows of the windows of ``size_days`` around the centres."""
        half = size_days // 2 * spd
        return np.maximum(0, self.centre - half), np.minimum(self.n, self.centre + half)


def make_windows(n: int, spd: int, cfg: DaytimeConfig) -> Windows:
    n_day = math.ceil(n / spd)
    last = n_day - cfg.window_days / 2
    starts = np.arange(1, math.floor(last) + 1, cfg.step_days, dtype=np.int64)
    centre = (starts - 1 + cfg.window_days // 2) * spd
    return Windows(n, centre, starts)


def _night_valid(
    is_night: BoolArray, nee: FloatArray, t_c: FloatArray, cfg: DaytimeConfig
) -> BoolArray:
    """REddyProc ``isValidNightRecord`` inside one window."""
    valid = is_night & np.isfinite(nee) & np.isfinite(t_c)
    freezing = valid & (t_c <= cfg.freezing_c)
    if int((valid & ~freezing).sum()) >= cfg.freezing_min_left:
        valid &= ~freezing
    return valid


def night_e0_windows(
    win: Windows,
    spd: int,
    is_night: BoolArray,
    nee: FloatArray,
    t_c: FloatArray,
    cfg: DaytimeConfig,
) -> pd.DataFrame:
    """E0 (K) and its SE per window from night data (``partGLFitNightTimeTRespSens`` before
    smoothing), with REddyProc's successive window extensions; columns e0_fit_k, e0_fit_se_k,
    night_window_days, n_night."""
    nw = win.centre.size
    e0 = np.full(nw, np.nan)
    se = np.full(nw, np.nan)
    used = np.zeros(nw, dtype=np.int64)
    n_night = np.zeros(nw, dtype=np.int64)
    for size in (cfg.night_window_days, *cfg.night_window_extend_days):
        todo = ~np.isfinite(e0)
        if not todo.any():
            break
        lo, hi = win.bounds(size, spd)
        prev = math.nan
        for i in range(nw):
            v = _night_valid(is_night[lo[i] : hi[i]], nee[lo[i] : hi[i]], t_c[lo[i] : hi[i]], cfg)
            e_i, s_i = math.nan, math.nan
            if v.sum() >= cfg.min_records:
                y = nee[lo[i] : hi[i]][v]
                t = t_c[lo[i] : hi[i]][v] + schema.ZERO_CELSIUS_K
                start = (float(np.mean(y)), prev if math.isfinite(prev) else cfg.e0_start_k)
                fit = lt.fit_rb_e0(
                    t, y, float(np.median(t)), cfg.t0_k, start=start, max_iter=cfg.e0_max_iter
                )
                if fit.converged and cfg.e0_min_k <= fit.e0_k <= cfg.e0_max_k:
                    e_i, s_i = fit.e0_k, fit.e0_se
            prev = e_i
            if todo[i]:
                e0[i], se[i], used[i], n_night[i] = e_i, s_i, size, int(v.sum())
    return pd.DataFrame(
        {"e0_fit_k": e0, "e0_fit_se_k": se, "night_window_days": used, "n_night": n_night}
    )


def smooth_e0_gp(x: FloatArray, e0: FloatArray, sd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Gaussian-process smoothing of window E0s as REddyProc's ``partGLSmoothTempSens`` with
    ``mlegp``: constant mean, Gaussian correlation ``exp(-b (x - x')^2)``, nugget ``s * sd^2``;
    b, s, the mean and the process variance by maximum likelihood (deterministic start grid).
    Returns the prediction at every ``x`` and its sd (prediction SE + sqrt(nugget), where the
    window had no estimate the nugget's 90th percentile)."""
    ok = np.isfinite(e0) & np.isfinite(sd)
    xs = x[ok].astype(np.float64)
    z = e0[ok]
    nug = np.maximum(sd[ok] ** 2, 1e-12)
    if z.size < 3 or np.ptp(z) == 0:
        mean = float(np.mean(z)) if z.size else math.nan
        return np.full(x.size, mean), np.full(
            x.size, float(np.quantile(sd[ok], 0.9)) if z.size else math.nan
        )
    scale = float(np.ptp(xs)) or 1.0
    u = xs / scale
    d2 = (u[:, None] - u[None, :]) ** 2
    ones = np.ones(z.size)

    def profile(p: FloatArray) -> tuple[float, float, float, FloatArray]:
        b, lam = math.exp(p[0]), math.exp(p[1])
        c = np.exp(-b * d2) + lam * np.diag(nug)
        try:
            chol = cho_factor(c, lower=True)
        except np.linalg.LinAlgError:
            return math.inf, math.nan, math.nan, c
        sol = cho_solve(chol, np.column_stack([ones, z]))
        mu = float(sol[:, 0] @ z / (sol[:, 0] @ ones))
        s2 = float(z @ sol[:, 1] - mu * (ones @ sol[:, 1])) / z.size
        if not s2 > 0:
            return math.inf, mu, s2, c
        nll = z.size * math.log(s2) + 2.0 * float(np.sum(np.log(np.diag(chol[0]))))
        return nll, mu, s2, c

    best: tuple[float, FloatArray] = (math.inf, np.zeros(2))
    for lb in (1.0, 4.0):
        for ll in (-4.0, 0.0):
            start = np.array([lb, ll - math.log(float(np.median(nug)))])
            res = minimize(
                lambda p: profile(p)[0],
                start,
                method="Nelder-Mead",
                options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 400},
            )
            if res.fun < best[0]:
                best = (float(res.fun), np.asarray(res.x, dtype=np.float64))
    _, mu, s2, c = profile(best[1])
    b, lam = math.exp(best[1][0]), math.exp(best[1][1])
    r = np.exp(-b * (x[:, None] / scale - u[None, :]) ** 2)
    fit = mu + r @ np.linalg.solve(c, z - mu)
    var = s2 * (1.0 - np.einsum("ij,ji->i", r, np.linalg.solve(c, r.T)))
    nugget_fit = lam * s2 * nug
    nugget = np.full(x.size, float(np.quantile(nugget_fit, 0.9)))
    nugget[ok] = nugget_fit
    return np.asarray(fit, dtype=np.float64), np.sqrt(np.maximum(var, 0.0)) + np.sqrt(nugget)


def smooth_e0(
    table: pd.DataFrame, win: Windows, cfg: DaytimeConfig
) -> tuple[FloatArray, FloatArray]:
    """E0 and sdE0 for every window from the night fits (REddyProc ``partGLSmoothTempSens``,
    or forward filling with ``smooth_e0: false``)."""
    e0 = table["e0_fit_k"].to_numpy(dtype=np.float64).copy()
    sd = table["e0_fit_se_k"].to_numpy(dtype=np.float64).copy()
    if not cfg.smooth_e0:
        sd[~np.isfinite(e0)] = np.nanquantile(sd, 0.9)
        return _fill_forward(e0, float(np.nanmedian(e0))), sd
    # a value equal to the previous window's is REddyProc's mark of a copied estimate
    same = np.concatenate([[False], np.diff(e0) == 0])
    e0[same] = np.nan
    year = np.ceil(
        np.maximum(1, win.day_start + cfg.window_days // 2 - cfg.night_window_days // 2) / 365
    )
    out_e0 = np.full(e0.size, np.nan)
    out_sd = np.full(e0.size, np.nan)
    x = win.centre.astype(np.float64) + 1.0
    for yr in np.unique(year):
        m = year == yr
        if np.isfinite(e0[m]).any():
            out_e0[m], out_sd[m] = smooth_e0_gp(x[m], e0[m], sd[m])
    miss = ~np.isfinite(out_e0)
    if miss.any() and (~miss).any():
        out_e0[miss] = np.mean(out_e0[~miss])
        out_sd[miss] = np.quantile(out_sd[~miss], 0.9) * 1.5
    return out_e0, out_sd


def night_rref_windows(
    win: Windows,
    spd: int,
    is_night: BoolArray,
    nee: FloatArray,
    t_c: FloatArray,
    e0: FloatArray,
    cfg: DaytimeConfig,
) -> FloatArray:
    """rb at 15 °C per window from night data with the window's E0 (``partGLFitNightRespRef
    OneWindow``): regression through the origin, negative values set to 0, gaps filled forward."""
    lo, hi = win.bounds(cfg.night_window_days, spd)
    rb = np.full(win.centre.size, np.nan)
    for i in range(win.centre.size):
        sl = slice(int(lo[i]), int(hi[i]))
        v = _night_valid(is_night[sl], nee[sl], t_c[sl], cfg)
        if v.sum() >= cfg.min_records and math.isfinite(e0[i]):
            fit = lt.fit_rb_fixed_e0(
                t_c[sl][v] + schema.ZERO_CELSIUS_K, nee[sl][v], float(e0[i]), cfg.tref_k, cfg.t0_k
            )
            rb[i] = max(0.0, fit.rb)
    first = rb[np.isfinite(rb)]
    return _fill_forward(rb, float(first[0]) if first.size else math.nan)


def _fill_forward(x: FloatArray, first: float) -> FloatArray:
    out = x.copy()
    for i in range(out.size):
        if not np.isfinite(out[i]):
            out[i] = first if i == 0 else out[i - 1]
    return out


# --------------------------------------------------------------------------------------------
# a block on its record grid


@dataclass(frozen=True)
class _Grid:
    """A block's rows placed on REddyProc's equidistant grid from local midnight of day 1."""

    rows: NDArray[np.int64]  # positions in the full table
    pos: NDArray[np.int64]  # grid index of each row
    n: int  # grid length


def _on_grid(grid: _Grid, values: FloatArray) -> FloatArray:
    out = np.full(grid.n, np.nan)
    out[grid.pos] = values[grid.rows]
    return out


def _window_day_data(
    sl: slice,
    nee: FloatArray,
    sd: FloatArray,
    rg: FloatArray,
    vpd: FloatArray,
    t_c: FloatArray,
    is_day: BoolArray,
    cfg: DaytimeConfig,
    neglect_vpd: bool,
) -> tuple[WindowData | None, int, float, bool]:
    """Valid day records of one window (``partGLFitLRCOneWindow``): data, count, mean record
    (0-based, R ``round`` half to even) and whether the VPD constraint had to be dropped."""
    base = is_day[sl] & np.isfinite(nee[sl]) & np.isfinite(t_c[sl]) & np.isfinite(rg[sl])
    base &= np.isfinite(sd[sl])
    valid = base if neglect_vpd else base & np.isfinite(vpd[sl])
    dropped = False
    if valid.sum() < cfg.min_records:
        valid, dropped = base, True
    idx = np.flatnonzero(valid)
    mean_rec = float(np.round(np.mean(idx + 1))) - 1 + sl.start if idx.size else math.nan
    if idx.size < cfg.min_records:
        return None, int(idx.size), mean_rec, dropped
    s = slice(sl.start, sl.stop)
    data = WindowData(
        nee[s][valid],
        sd[s][valid],
        rg[s][valid],
        vpd[s][valid],
        t_c[s][valid] + schema.ZERO_CELSIUS_K,
    )
    return data, int(idx.size), mean_rec, dropped


def _fit_windows(
    win: Windows,
    spd: int,
    grid_vals: dict[str, FloatArray],
    is_day: BoolArray,
    e0: FloatArray,
    e0_sd: FloatArray,
    rb_night: FloatArray,
    cfg: DaytimeConfig,
    neglect_vpd: bool,
) -> list[dict[str, Any]]:
    lo, hi = win.bounds(cfg.window_days, spd)
    last_alpha = math.nan
    records: list[dict[str, Any]] = []
    for i in range(win.centre.size):
        sl = slice(int(lo[i]), int(hi[i]))
        data, n_valid, mean_rec, dropped = _window_day_data(
            sl,
            grid_vals["nee"],
            grid_vals["sd"],
            grid_vals["rg"],
            grid_vals["vpd"],
            grid_vals["t_c"],
            is_day,
            cfg,
            neglect_vpd,
        )
        rec: dict[str, Any] = {
            "fit_set": FIT_NO_VPD if neglect_vpd else FIT_VPD,
            "window": i,
            "row_start": int(lo[i]),
            "row_end": int(hi[i]),
            "row_centre": int(win.centre[i]),
            "row_mean": mean_rec,
            "n_day": n_valid,
            "e0_k": float(e0[i]),
            "e0_sd_k": float(e0_sd[i]),
            "rb_night_umol_m2_s": float(rb_night[i]),
        }
        if data is None:
            fit = LrcFit(
                np.full(5, np.nan), np.full(5, np.nan), "too_few_points", False, False, math.nan, 0
            )
            if not math.isfinite(e0[i]):
                fit = LrcFit(fit.theta, fit.se, "no_e0", False, False, math.nan, 0)
        else:
            fit = fit_lrc_window(
                data,
                float(e0[i]),
                float(rb_night[i]),
                last_alpha,
                cfg,
                neglect_vpd=neglect_vpd or dropped,
                e0_sd=float(e0_sd[i]),
            )
        if fit.ok:
            last_alpha = float(fit.theta[ALPHA])
        rec.update(
            {
                "k_hpa": fit.theta[K],
                "beta0_umol_m2_s": fit.theta[BETA],
                "alpha": fit.theta[ALPHA],
                "rb_umol_m2_s": fit.theta[RB],
                "k_se": fit.se[K],
                "beta0_se": fit.se[BETA],
                "alpha_se": fit.se[ALPHA],
                "rb_se": fit.se[RB],
                "converged": fit.ok,
                "status": fit.status,
                "fallback": fit.fallback if data is not None else "none",
                "vpd_dropped": dropped,
                "cost": fit.cost,
                "nfev": fit.nfev,
            }
        )
        records.append(rec)
    return records


def _interpolate(
    fits: pd.DataFrame,
    n: int,
    rg: FloatArray,
    vpd: FloatArray,
    t_c: FloatArray,
    cfg: DaytimeConfig,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """GPP and Reco from the two neighbouring good windows (``partGLInterpolateFluxes``):
    each window's prediction, weighted by the distance in records to the window's mean valid
    record; before the first / after the last good window that window alone. Returns GPP,
    Reco and the signed distance in records to the closer window."""
    good = fits[fits["converged"] & fits["row_mean"].notna()]
    good = good.drop_duplicates("row_mean", keep="first")
    if good.empty:
        nan = np.full(n, np.nan)
        return nan, nan.copy(), nan.copy()
    anchor = good["row_mean"].to_numpy(dtype=np.int64)
    order = np.argsort(anchor, kind="stable")
    anchor = anchor[order]
    thetas = good[["k_hpa", "beta0_umol_m2_s", "alpha", "rb_umol_m2_s", "e0_k"]].to_numpy()[order]
    rows = np.arange(n)
    after = np.clip(np.searchsorted(anchor, rows, side="left"), 0, anchor.size - 1)
    before = np.clip(np.searchsorted(anchor, rows, side="right") - 1, 0, anchor.size - 1)
    span = (anchor[after] - anchor[before]).astype(np.float64)
    w_after = np.where(span > 0, (rows - anchor[before]) / np.where(span > 0, span, 1.0), 0.5)
    w_before = np.where(span > 0, 1.0 - w_after, 0.5)
    t_k = t_c + schema.ZERO_CELSIUS_K
    gpp = np.zeros(n)
    reco = np.zeros(n)
    for j in range(anchor.size):
        m_b, m_a = before == j, after == j
        m = m_b | m_a
        if not m.any():
            continue
        w = np.where(m_b, w_before, 0.0) + np.where(m_a, w_after, 0.0)
        th = thetas[j]
        g = gpp_lrc(th, rg[m], vpd[m], cfg.vpd0_hpa)
        r = lt.respiration(th[RB], th[E0], t_k[m], cfg.tref_k, cfg.t0_k)
        gpp[m] += w[m] * g
        reco[m] += w[m] * r
    d_b, d_a = anchor[before] - rows, anchor[after] - rows
    dist = np.where(np.abs(d_b) <= np.abs(d_a), d_b, d_a).astype(np.float64)
    return gpp, reco, dist


def _partition_block(
    grid: _Grid,
    spd: int,
    vals: dict[str, FloatArray],
    potrad: FloatArray,
    cfg: DaytimeConfig,
    name: str,
) -> tuple[dict[str, FloatArray], pd.DataFrame, dict[str, Any]]:
    g = {key: _on_grid(grid, v) for key, v in vals.items()}
    pot = _on_grid(grid, potrad)
    with np.errstate(invalid="ignore"):
        is_night = np.asarray((g["rg"] <= cfg.rg_night_max) & (pot <= 0.0))
        is_day = np.asarray((g["rg"] > cfg.rg_day_min) & (pot > 0.0))
    win = make_windows(grid.n, spd, cfg)
    summary: dict[str, Any] = {"n_rows": int(grid.rows.size), "n_windows": int(win.centre.size)}
    if win.centre.size == 0:
        return {}, _empty_windows(), {**summary, "reason": "shorter than one window"}
    night = night_e0_windows(win, spd, is_night, g["nee"], g["t_c"], cfg)
    n_e0 = int(np.isfinite(night["e0_fit_k"]).sum())
    summary["n_e0_windows"] = n_e0
    if n_e0 < 5 and n_e0 < 0.1 * win.centre.size:
        # REddyProc stops here ("Estimated valid temperature sensitivity for only n windows")
        summary["reason"] = f"night E0 estimated in only {n_e0} of {win.centre.size} windows"
        table = night.assign(block=name, window=np.arange(win.centre.size), status="no_e0")
        return {}, table, summary
    e0, e0_sd = smooth_e0(night, win, cfg)
    rb_night = night_rref_windows(win, spd, is_night, g["nee"], g["t_c"], e0, cfg)
    recs = _fit_windows(win, spd, g, is_day, e0, e0_sd, rb_night, cfg, neglect_vpd=False)
    fits = pd.DataFrame.from_records(recs)
    gpp, reco, dist = _interpolate(fits, grid.n, g["rg"], g["vpd"], g["t_c"], cfg)
    tables = [pd.concat([fits, night], axis=1)]
    refill = ~np.isfinite(g["vpd"]) & ~np.isfinite(gpp)
    if cfg.refit_missing_vpd and refill.any():
        recs2 = _fit_windows(win, spd, g, is_day, e0, e0_sd, rb_night, cfg, neglect_vpd=True)
        fits2 = pd.DataFrame.from_records(recs2)
        gpp2, reco2, dist2 = _interpolate(fits2, grid.n, g["rg"], g["vpd"], g["t_c"], cfg)
        gpp[refill], reco[refill], dist[refill] = gpp2[refill], reco2[refill], dist2[refill]
        tables.append(pd.concat([fits2, night], axis=1))
        summary["n_rows_no_vpd_refit"] = int(refill[grid.pos].sum())
    # quality flag (FP_qc): that of the closer good window; 2 when it is > 14 days away
    good = fits[fits["converged"]].drop_duplicates("row_mean")
    qc = np.full(grid.n, np.nan)
    if not good.empty:
        flag = pd.Series(
            (good["fallback"] != "none").astype(float).to_numpy(),
            index=good["row_mean"].astype(np.int64),
        )
        near = np.arange(grid.n) + np.nan_to_num(dist).astype(np.int64)
        qc = np.array(flag.reindex(near).to_numpy(dtype=np.float64), copy=True)
        qc[np.abs(dist) > cfg.qc_far_days * spd] = 2.0
    out = {"gpp": gpp[grid.pos], "reco": reco[grid.pos], "qc": qc[grid.pos]}
    windows = pd.concat(tables, ignore_index=True)
    windows.insert(0, "block", name)
    ok = fits[fits["converged"]]
    summary.update(
        {
            "n_windows_fitted": len(ok),
            "status": {s: int((fits["status"] == s).sum()) for s in STATUSES},
            "fallback": {str(k): int(v) for k, v in ok["fallback"].value_counts().items()},
            "median_alpha": _median(ok["alpha"]),
            "median_beta0_umol_m2_s": _median(ok["beta0_umol_m2_s"]),
            "median_k_hpa": _median(ok["k_hpa"]),
            "median_rb_umol_m2_s": _median(ok["rb_umol_m2_s"]),
            "median_e0_k": _median(fits["e0_k"]),
        }
    )
    return out, windows, summary


def _median(s: pd.Series) -> float:
    v = s.to_numpy(dtype=np.float64)
    return float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan


# --------------------------------------------------------------------------------------------
# public entry


def partition_daytime(
    df: pd.DataFrame,
    site: schema.SiteMeta,
    cfg: DaytimeConfig = DaytimeConfig(),
    source: str | Path = "<table>",
) -> DaytimeResult:
    """Partition half-hourly NEE into GPP_DT and RECO_DT (see the module docstring).

    ``df`` carries measured NEE (gaps as NaN; only measured values are fitted), air temperature
    (°C), Rg (W m-2) and VPD (hPa); pass gap-filled meteorology as REddyProc does (its fits and
    predictions use ``Tair_f``, ``VPD_f``, ``Rg_f``). The optional column :data:`NEE_SD` is the
    NEE uncertainty (MDS ``NEE_fsd``); where it is missing, ``max(0.7, 0.2 |NEE|)``."""
    check_input(df, source, REQUIRED_COLUMNS, "daytime partitioning")
    ts = df[schema.TIMESTAMP_START]
    step = ts.diff().median() if len(df) > 1 else pd.Timedelta(minutes=schema.STEP_MINUTES)
    step_min = float(step / pd.Timedelta(minutes=1))
    if not (step_min > 0 and (24 * 60) % step_min == 0):
        raise DataError(
            source,
            f"time step of {step_min} minutes does not divide a day",
            column=schema.TIMESTAMP_START,
            expected="30 or 60 minute intervals",
        )
    spd = round(24 * 60 / step_min)
    ts_end = (
        df[schema.TIMESTAMP_END]
        if schema.TIMESTAMP_END in df.columns
        else ts + pd.Timedelta(minutes=step_min)
    )
    potrad = potential_radiation_for_intervals(
        ts, ts_end, site.latitude, site.longitude, site.utc_offset_hours, cfg.use_solar_time
    )
    nee = df[schema.NEE].to_numpy(dtype=np.float64, na_value=np.nan)
    sd = (
        df[NEE_SD].to_numpy(dtype=np.float64, na_value=np.nan, copy=True)
        if NEE_SD in df.columns
        else np.full(len(df), np.nan)
    )
    miss = ~np.isfinite(sd)
    sd[miss] = np.maximum(cfg.sd_missing_min, np.abs(nee[miss] * cfg.sd_missing_fraction))
    sd[~np.isfinite(nee)] = np.nan
    vals = {
        "nee": nee,
        "sd": sd,
        "rg": df[schema.SW_IN].to_numpy(dtype=np.float64, na_value=np.nan),
        "vpd": df[schema.VPD].to_numpy(dtype=np.float64, na_value=np.nan),
        "t_c": df[schema.TA].to_numpy(dtype=np.float64, na_value=np.nan),
    }
    with np.errstate(invalid="ignore"):
        day = (vals["rg"] > cfg.rg_day_min) & (potrad > 0) & np.isfinite(nee)
    if not day.any():
        raise DataError(
            source,
            "no daytime NEE to fit the light response to",
            column=schema.NEE,
            n_rows=len(df),
            expected=f"measured NEE with Rg > {cfg.rg_day_min} W m-2 in daylight",
        )
    local = local_standard_time(ts, site.utc_offset_hours).reset_index(drop=True)
    minutes = ((local - pd.Timestamp("1970-01-01")) / pd.Timedelta(minutes=1)).to_numpy(
        dtype=np.float64
    )
    if cfg.scope == "record":
        groups = [("record", np.arange(len(df)))]
    else:
        years = local.dt.year.to_numpy()
        groups = [(str(y), np.flatnonzero(years == y)) for y in np.unique(years)]
    n = len(df)
    gpp = np.full(n, np.nan)
    reco = np.full(n, np.nan)
    qc = np.full(n, np.nan)
    tables: list[pd.DataFrame] = []
    blocks: dict[str, Any] = {}
    for name, rows in groups:
        origin = local.iloc[int(rows[0])].floor("D")
        origin_min = float((origin - pd.Timestamp("1970-01-01")) / pd.Timedelta(minutes=1))
        pos = np.round((minutes[rows] - origin_min) / step_min).astype(np.int64)
        grid = _Grid(rows, pos, int(pos[-1]) + 1)
        out, windows, summary = _partition_block(grid, spd, vals, potrad, cfg, name)
        if out:
            gpp[rows], reco[rows], qc[rows] = out["gpp"], out["reco"], out["qc"]
        else:
            log.warning("%s: block %s not partitioned: %s", source, name, summary.get("reason"))
        windows = windows.copy()
        windows["block"] = name
        tables.append(windows)
        halfhour_g = step_min * 60.0 * C_G_PER_UMOL  # µmol m-2 s-1 per step -> g C m-2
        summary["gpp_dt_sum_gc_m2"] = float(np.nansum(gpp[rows]) * halfhour_g)
        summary["reco_dt_sum_gc_m2"] = float(np.nansum(reco[rows]) * halfhour_g)
        summary["n_gpp_dt"] = int(np.isfinite(gpp[rows]).sum())
        blocks[name] = summary
    table = df.copy()
    table[GPP_DT] = gpp
    table[RECO_DT] = reco
    table[DT_QC] = pd.array(np.where(np.isfinite(qc), qc, np.nan), dtype="Float64").astype("Int8")
    windows_all = pd.concat(tables, ignore_index=True) if tables else _empty_windows()
    return DaytimeResult(
        table, windows_all, {"site": site.site_id, "scope": cfg.scope, "blocks": blocks}
    )


def _empty_windows() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "block": pd.Series(dtype="string"),
            "window": pd.Series(dtype="int64"),
            "status": pd.Series(dtype="string"),
        }
    )


# --------------------------------------------------------------------------------------------
# the stage: drivers and NEE uncertainty by MDS, then the partitioning, per calendar year


def _per_year(df: pd.DataFrame) -> list[np.ndarray]:
    """Row positions of each calendar year, in order (the references ran every year alone)."""
    years = df[schema.TIMESTAMP_START].dt.year.to_numpy()
    return [np.flatnonzero(years == year) for year in np.unique(years)]


def fill_drivers(df: pd.DataFrame) -> pd.DataFrame:
    """Rg, Tair and VPD gap-filled by MDS per calendar year alone, as REddyProc's
    ``sGLFluxPartition`` gets them (``FillAll = FALSE``: observations kept, each variable filled
    from its own donors). The other columns, NEE among them, are returned unchanged."""
    from pernn.baselines.mds import mds_fill_missing

    out = df.copy()
    for rows in _per_year(df):
        part = df.iloc[rows].reset_index(drop=True)
        for col in (schema.SW_IN, schema.TA, schema.VPD):
            tmp = part.copy()
            tmp[schema.NEE] = part[col]
            out.iloc[rows, out.columns.get_loc(col)] = mds_fill_missing(tmp)[0]
    return out


def nee_uncertainty(df: pd.DataFrame) -> np.ndarray:
    """The NEE uncertainty (:data:`NEE_SD`) per calendar year from the MDS with ``FillAll = TRUE``
    on the measured NEE of ``df`` (:func:`pernn.baselines.mds.mds_fill_all`): hide NEE in ``df``
    first and the hidden points neither get nor give an uncertainty from their own values."""
    from pernn.baselines.mds import mds_fill_all

    sd = np.full(len(df), np.nan)
    for rows in _per_year(df):
        sd[rows] = mds_fill_all(df.iloc[rows].reset_index(drop=True)).nee_fsd
    return sd


def prepare_inputs(df: pd.DataFrame) -> pd.DataFrame:
    """The inputs REddyProc's ``sGLFluxPartition`` gets: the drivers filled per year
    (:func:`fill_drivers`) and the NEE uncertainty :data:`NEE_SD` (:func:`nee_uncertainty`).
    NEE itself stays measured: only measured NEE is fitted."""
    out = fill_drivers(df)
    out[NEE_SD] = nee_uncertainty(df)
    return out


def annual_sums(result: DaytimeResult) -> dict[str, dict[str, float]]:
    """GPP_DT and RECO_DT per calendar year in g C m-2 (µmol m-2 s-1 x 1800 s x 12.011e-6 g C
    per µmol, per half hour), from each year's first measured NEE, with the half hours counted."""
    t = result.table
    step_s = float(
        (t[schema.TIMESTAMP_START].diff().median() / pd.Timedelta(seconds=1))
        if len(t) > 1
        else schema.STEP_MINUTES * 60
    )
    out: dict[str, dict[str, float]] = {}
    years = t[schema.TIMESTAMP_START].dt.year
    for year, part in t.groupby(years):
        measured = np.flatnonzero(np.isfinite(part[schema.NEE].to_numpy()))
        if measured.size == 0:
            continue
        sl = part.iloc[measured[0] :]
        out[str(year)] = {
            "gpp_dt_gc_m2": float(np.nansum(sl[GPP_DT].to_numpy()) * step_s * C_G_PER_UMOL),
            "reco_dt_gc_m2": float(np.nansum(sl[RECO_DT].to_numpy()) * step_s * C_G_PER_UMOL),
            "n_half_hours": float(len(sl)),
            "n_filled": float(np.isfinite(sl[GPP_DT].to_numpy()).sum()),
        }
    return out


OUTPUT_COLUMNS = (schema.TIMESTAMP_START, schema.TIMESTAMP_END, NEE_SD, GPP_DT, RECO_DT, DT_QC)


def run_partition_daytime(
    inp: Path, out: Path, windows_out: Path, report: Path, cfg: DaytimeConfig = DaytimeConfig()
) -> DaytimeResult:
    """File level (stage ``partition_day_flux``): read the clean table, prepare the inputs
    (:func:`prepare_inputs`), partition, and write the half-hourly GPP_DT / RECO_DT table, the
    per-window parameters (CSV) and a JSON summary with the annual sums, each atomically."""
    from pernn import io
    from pernn.flux.readers import site_meta_from_attrs

    df = io.read_parquet(inp)
    site = site_meta_from_attrs(df.attrs, inp)
    prepared = prepare_inputs(df)
    result = partition_daytime(prepared, site, cfg, source=inp)
    cols = [c for c in OUTPUT_COLUMNS if c in result.table.columns]
    io.write_parquet(result.table[cols], out, stable_floats=True)
    io.write_csv(result.windows, windows_out, index=False, stable_floats=True)
    summary = {**result.summary, "annual_sums": annual_sums(result)}
    io.write_json(summary, report, float_digits=10)
    for year, s in summary["annual_sums"].items():
        log.info(
            "%s %s: GPP_DT %.0f, Reco_DT %.0f g C m-2",
            site.site_id,
            year,
            s["gpp_dt_gc_m2"],
            s["reco_dt_gc_m2"],
        )
    return result
