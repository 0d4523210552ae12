"""Every metric the reports use, defined once.

Point metrics (``y`` observed, ``p`` predicted, over the rows with an observation). A missing
prediction where there is an observation is an error, never dropped silently: a filler that
cannot predict everywhere is scored on the same points as its rivals by the caller (e.g.
:mod:`pernn.nee.scoring`: a declared fallback, or the points every filler covers).

- ``mae`` = mean |p - y|; ``rmse`` = sqrt(mean (p - y)^2); ``bias`` = mean (p - y);
- ``r2`` = 1 - sum (p - y)^2 / sum (y - mean y)^2 (negative when worse than the mean).

Distribution metrics (compare the two samples as distributions, ignoring pairing):

- ``wasserstein``: 1-Wasserstein distance of the empirical distributions
  (``scipy.stats.wasserstein_distance``), in the variable's unit.
- ``mmd``: maximum mean discrepancy with an RBF kernel ``k(a, b) = exp(-gamma (a - b)^2)``,
  reported as ``sqrt(max(MMD^2, 0))`` with the biased (V-statistic) estimate
  ``MMD^2 = mean k(y, y') + mean k(p, p') - 2 mean k(y, p)``.
  ``variant="standardised"`` (default): both samples are z-scored with the observations' mean and
  standard deviation and ``gamma = 0.5`` (a bandwidth of one observed standard deviation), so the
  value does not depend on the unit. ``variant="authors"``: ``gamma = 1`` on raw values, as the
  authors' ``compute_mmd`` (its bandwidth then depends on the unit of NEE).
- ``kl``: KL(P_obs || Q_pred) of histograms. ``variant="smoothed"`` (default): 100 equal-width
  bins over the range of both samples together, a pseudo-count of 0.5 added to every bin of both
  histograms (Krichevsky-Trofimov), so no prediction is dropped and no bin gives log(0).
  ``variant="authors"``: 100 bins over the observations' range only, predictions outside it are
  dropped, 1e-10 added to each normalised bin (as the authors' ``compute_kl_divergence``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
AUTHORS_MMD_GAMMA = 1.0  # the authors' compute_mmd: RBF gamma on raw values


def _pair(y: ArrayLike, p: ArrayLike) -> tuple[FloatArray, FloatArray]:
    y_arr = np.asarray(y, dtype=np.float64).ravel()
    p_arr = np.asarray(p, dtype=np.float64).ravel()
    if y_arr.shape != p_arr.shape:
        raise ValueError(f"observed and predicted differ in length: {y_arr.size} vs {p_arr.size}")
    observed = np.isfinite(y_arr)
    missing = observed & ~np.isfinite(p_arr)
    if missing.any():
        raise MissingPredictionError(int(missing.sum()), int(observed.sum()))
    return y_arr[observed], p_arr[observed]


class MissingPredictionError(ValueError):
    """Predictions are missing where observations exist: the metric would be computed on a
    subset the rivals are not scored on."""

    def __init__(self, n_missing: int, n_observed: int) -> None:
        super().__init__(
            f"{n_missing} of {n_observed} observed points have no (finite) prediction: score "
            "every method on the same points (fill with a declared fallback, or restrict all "
            "methods to the points every one of them predicts) instead of dropping them"
        )
        self.n_missing = n_missing
        self.n_observed = n_observed


def mae(y: ArrayLike, p: ArrayLike) -> float:
    yy, pp = _pair(y, p)
    return float(np.mean(np.abs(pp - yy))) if yy.size else float("nan")


def rmse(y: ArrayLike, p: ArrayLike) -> float:
    yy, pp = _pair(y, p)
    return float(np.sqrt(np.mean((pp - yy) ** 2))) if yy.size else float("nan")


def bias(y: ArrayLike, p: ArrayLike) -> float:
    yy, pp = _pair(y, p)
    return float(np.mean(pp - yy)) if yy.size else float("nan")


def r2(y: ArrayLike, p: ArrayLike) -> float:
    yy, pp = _pair(y, p)
    if yy.size < 2:
        return float("nan")
    ss_tot = float(np.sum((yy - yy.mean()) ** 2))
    if ss_tot == 0.0:
        return float("nan")
    return 1.0 - float(np.sum((pp - yy) ** 2)) / ss_tot


def wasserstein(y: ArrayLike, p: ArrayLike) -> float:
    from scipy.stats import wasserstein_distance  # imported here: scipy.stats costs ~1 s

    yy, pp = _pair(y, p)
    return float(wasserstein_distance(yy, pp)) if yy.size else float("nan")


def _mean_rbf(a: FloatArray, b: FloatArray, gamma: float, chunk: int = 2048) -> float:
    total = 0.0
    for i in range(0, a.size, chunk):
        d = a[i : i + chunk, None] - b[None, :]
        total += float(np.exp(-gamma * d * d).sum())
    return total / (a.size * b.size)


def mmd(
    y: ArrayLike,
    p: ArrayLike,
    variant: Literal["standardised", "authors"] = "standardised",
    max_points: int = 6000,
    seed: int = 0,
) -> float:
    """RBF-kernel MMD (see module docstring). Samples longer than ``max_points`` are subsampled
    with a fixed seed (the estimate is O(n^2))."""
    yy, pp = _pair(y, p)
    if yy.size < 2:
        return float("nan")
    if yy.size > max_points:
        idx = np.random.default_rng(seed).choice(yy.size, max_points, replace=False)
        yy, pp = yy[idx], pp[idx]
    if variant == "standardised":
        sd = float(yy.std()) or 1.0
        mu = float(yy.mean())
        yy, pp = (yy - mu) / sd, (pp - mu) / sd
        gamma = 0.5
    else:
        gamma = AUTHORS_MMD_GAMMA
    m2 = _mean_rbf(yy, yy, gamma) + _mean_rbf(pp, pp, gamma) - 2.0 * _mean_rbf(yy, pp, gamma)
    return float(np.sqrt(max(m2, 0.0)))


def kl_divergence(
    y: ArrayLike,
    p: ArrayLike,
    variant: Literal["smoothed", "authors"] = "smoothed",
    bins: int = 100,
) -> float:
    """KL(P_obs || Q_pred) of histograms (see module docstring)."""
    yy, pp = _pair(y, p)
    if yy.size < 2:
        return float("nan")
    if variant == "authors":
        counts_y, edges = np.histogram(yy, bins=bins)
        inside = (pp >= edges[0]) & (pp <= edges[-1])
        counts_p, _ = np.histogram(pp[inside], bins=edges)
        py = counts_y / max(counts_y.sum(), 1) + 1e-10
        qp = counts_p / max(counts_p.sum(), 1) + 1e-10
    else:
        lo, hi = float(min(yy.min(), pp.min())), float(max(yy.max(), pp.max()))
        if hi <= lo:
            return 0.0
        edges = np.linspace(lo, hi, bins + 1)
        counts_y, _ = np.histogram(yy, bins=edges)
        counts_p, _ = np.histogram(pp, bins=edges)
        py = (counts_y + 0.5) / (counts_y.sum() + 0.5 * bins)
        qp = (counts_p + 0.5) / (counts_p.sum() + 0.5 * bins)
    py, qp = py / py.sum(), qp / qp.sum()
    return float(np.sum(py * np.log(py / qp)))


def regression_metrics(
    y: ArrayLike,
    p: ArrayLike,
    mmd_variant: Literal["standardised", "authors"] = "standardised",
    kl_variant: Literal["smoothed", "authors"] = "smoothed",
    distributions: bool = True,
) -> dict[str, float]:
    """All metrics of one prediction, keyed by name (plus ``n``, the rows scored)."""
    yy, pp = _pair(y, p)
    out = {
        "n": float(yy.size),
        "mae": mae(yy, pp),
        "rmse": rmse(yy, pp),
        "bias": bias(yy, pp),
        "r2": r2(yy, pp),
    }
    if distributions:
        out["wasserstein"] = wasserstein(yy, pp)
        out["mmd"] = mmd(yy, pp, variant=mmd_variant)
        out["kl"] = kl_divergence(yy, pp, variant=kl_variant)
    return out


def prefixed(metrics: Mapping[str, float], prefix: str) -> dict[str, float]:
    """``{"mae": 1} -> {"test/mae": 1}`` (MLflow and DVC metric names)."""
    return {f"{prefix}/{k}": float(v) for k, v in metrics.items()}


def mean_sd(values: ArrayLike) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1; sd is NaN for a single value)."""
    arr = np.asarray(values, dtype=np.float64)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return float("nan"), float("nan")
    sd = float(arr.std(ddof=1)) if arr.size > 1 else float("nan")
    return float(arr.mean()), sd
