"""Driving metrics, computed per episode (never across episodes) from the steering trace.

- **distance before leaving the track** (m): ``distRaced`` at the first tick with
  ``abs(trackPos) > 1`` (the car's centre beyond a main-track edge), else at the episode's end;
- **steering jerk** (rad/s^3): mean of ``abs(Δ³ δ) / Δt³`` over the episode, ``δ`` the applied
  steering angle in rad (the command in [-1, 1] times the steer lock), ``Δt`` the robot tick.
  The tick is 20 ms nominally but TORCS calls robots after 10 or 11 simulation steps of 2 ms
  (the steps alternate, mean ≈ 21 ms), so by default ``Δt`` is the episode's measured mean tick;
- **steering entropy** (Nakayama et al. 1999, dimensionless in [0, 1]): the angle sampled
  every ``step`` ticks is predicted by a second-order Taylor extrapolation of the previous three
  samples, ``δ̂_n = δ_{n-1} + (δ_{n-1} - δ_{n-2}) + ½((δ_{n-1} - δ_{n-2}) - (δ_{n-2} - δ_{n-3}))``;
  the errors ``e_n = δ_n - δ̂_n`` are binned at ``±0.5α, ±α, ±2.5α, ±5α`` (9 bins) and
  ``H = -Σ p_i log_9 p_i``. ``α`` is the 90th percentile of ``|e|`` of the baseline driver (the
  expert's clean demonstrations on the training tracks), one constant for every driver;
- **laps** completed before leaving the track.

The authors' jerk (a signed mean over all episodes concatenated, normalised command, Δt = 0.1 s)
is :func:`authors_jerk`, only to show why their numbers are near zero.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
ENTROPY_EDGES = (-5.0, -2.5, -1.0, -0.5, 0.5, 1.0, 2.5, 5.0)  # in units of alpha


def _arr(x: ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=np.float64).ravel()


def mean_tick(time_s: ArrayLike) -> float:
    """Mean time step of one episode's ticks (s)."""
    t = _arr(time_s)
    return float(np.mean(np.diff(t))) if t.size > 1 else math.nan


def jerk(steer_rad: ArrayLike, dt: float) -> float:
    """Mean absolute third difference over ``dt³`` of one episode's steering angle.

    >>> jerk([0.0, 0.0, 0.0, 1.0, 1.0], dt=1.0)  # Δ³ = [1, -2]
    1.5
    """
    s = _arr(steer_rad)
    if s.size < 4 or not (dt > 0):
        return math.nan
    return float(np.mean(np.abs(np.diff(s, n=3))) / dt**3)


def episode_jerk(
    steer_rad: ArrayLike, time_s: ArrayLike, nominal_dt: float | None = None
) -> float:
    """:func:`jerk` with the episode's measured mean tick (or ``nominal_dt`` when given)."""
    dt = nominal_dt if nominal_dt is not None else mean_tick(time_s)
    return jerk(steer_rad, dt)


AUTHORS_JERK_DT_S = 0.1  # the authors' Analysis-Extended.ipynb (the real tick is ~0.02 s)


def authors_jerk(steer_cmds: Sequence[ArrayLike], dt: float = AUTHORS_JERK_DT_S) -> float:
    """The authors' jerk: the *signed* mean of ``Δ³ steer / dt³`` over every episode's
    normalised command concatenated (so it also differences across episode boundaries)."""
    s = np.concatenate([_arr(x) for x in steer_cmds]) if steer_cmds else np.zeros(0)
    if s.size < 4:
        return math.nan
    return float(np.mean(np.diff(s, n=3)) / dt**3)


def taylor_errors(steer_rad: ArrayLike, step: int = 1) -> FloatArray:
    """Nakayama's prediction errors of the angle sampled every ``step`` ticks."""
    s = _arr(steer_rad)[::step]
    if s.size < 4:
        return np.zeros(0)
    d1 = s[2:-1] - s[1:-2]  # δ_{n-1} - δ_{n-2}
    d2 = s[1:-2] - s[:-3]  # δ_{n-2} - δ_{n-3}
    pred = s[2:-1] + d1 + 0.5 * (d1 - d2)
    return s[3:] - pred


def entropy_alpha(steer_episodes: Sequence[ArrayLike], step: int, quantile: float = 0.9) -> float:
    """``alpha``: the ``quantile`` of the absolute prediction errors of a baseline driver,
    pooled over its episodes (each episode's errors on its own, never across episodes)."""
    errs = [np.abs(taylor_errors(s, step)) for s in steer_episodes]
    pooled = np.concatenate(errs) if errs else np.zeros(0)
    return float(np.quantile(pooled, quantile)) if pooled.size else math.nan


def steering_entropy(steer_rad: ArrayLike, alpha: float, step: int = 1) -> float:
    """Nakayama's steering entropy of one episode (NaN with fewer than 10 errors).

    A driver whose errors all fall in the central bin has entropy 0; errors spread evenly over
    the 9 bins give 1:

    >>> steering_entropy(np.zeros(50), alpha=0.1)
    0.0
    """
    e = taylor_errors(steer_rad, step)
    if e.size < 10 or not (alpha > 0):
        return math.nan
    edges = np.asarray(ENTROPY_EDGES) * alpha
    counts = np.bincount(np.searchsorted(edges, e, side="right"), minlength=9).astype(float)
    p = counts[counts > 0] / counts.sum()
    return max(0.0, float(-(p * np.log(p)).sum() / math.log(9.0)))  # no -0.0


def distance_before_offtrack(
    dist_raced: ArrayLike, track_pos: ArrayLike, limit: float = 1.0
) -> tuple[float, int | None]:
    """(distRaced at the first tick with ``abs(trackPos) > limit`` or at the end, index of that
    tick or None when the car never left the track).

    >>> distance_before_offtrack([0, 10, 20, 30], [0.1, 0.9, 1.2, 0.5])
    (20.0, 2)
    """
    d, p = _arr(dist_raced), _arr(track_pos)
    if d.size == 0:
        return math.nan, None
    off = np.flatnonzero(np.abs(p) > limit)
    if off.size:
        i = int(off[0])
        return float(d[i]), i
    return float(d[-1]), None
