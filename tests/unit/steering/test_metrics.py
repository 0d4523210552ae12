"""Driving metrics on hand-computed arrays: jerk, Nakayama's entropy, distance before leaving
the track; per episode, never across episodes."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from pernn.steering import metrics as dm
from pernn.steering.config import MetricsConfig
from pernn.steering.evaluate import seed_live_summary
from pernn.steering.live import episode_metrics


def test_jerk_is_the_mean_absolute_third_difference_over_dt_cubed():
    s = np.array(
        [0.0, 0.0, 0.0, 0.02, 0.02, 0.0]
    )  # Δ² = [0, .02, -.02, -.02]: Δ³ = [.02, -.04, 0]
    assert dm.jerk(s, dt=0.02) == pytest.approx(0.06 / 3 / 0.02**3)  # 2500 rad/s³
    assert dm.jerk(s, dt=0.1) == pytest.approx(0.06 / 3 / 1e-3)
    assert math.isnan(dm.jerk([1.0, 2.0, 3.0], 0.02))  # fewer than 4 samples
    t = np.array([0.0, 0.02, 0.042, 0.062, 0.084, 0.104])  # TORCS' 20/22 ms ticks
    assert dm.mean_tick(t) == pytest.approx(0.0208)
    assert dm.episode_jerk(s, t) == pytest.approx(0.06 / 3 / 0.0208**3)
    assert dm.episode_jerk(s, t, nominal_dt=0.02) == pytest.approx(dm.jerk(s, 0.02))


def test_a_ramp_has_no_jerk_and_the_signed_authors_jerk_telescopes():
    ramp = np.linspace(0, 1, 50)
    assert dm.jerk(ramp, 0.02) == pytest.approx(0.0, abs=1e-6)
    zigzag = np.tile([0.1, -0.1], 25)
    assert dm.jerk(zigzag, 0.02) == pytest.approx(0.8 / 0.02**3)  # |Δ³| = 0.8 everywhere
    # signed: telescopes to (Δ²_last - Δ²_first) / (n - 3), a twentieth of the absolute mean
    assert abs(dm.authors_jerk([zigzag])) == pytest.approx(0.8 / 47 / 0.1**3)
    assert abs(dm.authors_jerk([zigzag])) < 0.05 * dm.jerk(zigzag, 0.1)


def test_jerk_never_crosses_episodes():
    a, b = np.zeros(20), np.full(20, 0.5)  # two constant episodes at different angles
    assert dm.jerk(a, 0.02) == 0.0 and dm.jerk(b, 0.02) == 0.0
    assert dm.jerk(np.r_[a, b], 0.02) > 0  # the concatenation invents a step
    assert dm.authors_jerk([a, b]) == 0.0  # crosses the boundary, and the signed sum hides it
    mcfg = MetricsConfig()
    rows = []
    for ep in (a, b):
        n = len(ep)
        trace = pd.DataFrame(
            {
                "time_s": np.arange(n) * 0.02,
                "dist_raced": np.arange(n) * 1.0,
                "track_pos": np.zeros(n),
                "speed_x": np.full(n, 50.0),
                "laps": np.zeros(n),
                "steer": ep,
                "expert_steer": ep,
            }
        )
        rows.append({"scenario": "empty", **episode_metrics(trace, mcfg, 0.05, 0.366519)})
    summary = seed_live_summary(pd.DataFrame(rows))
    assert summary["empty/jerk_rad_s3"] == 0.0 and summary["empty/episodes"] == 2


def test_taylor_prediction_errors_and_entropy_by_hand():
    s = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    # δ̂_3 = 2 + 1 + 0.5 * (1 - 1) = 3 -> e = 0; δ̂_4 = 3 + 1 + 0 = 4 -> e = 1
    np.testing.assert_allclose(dm.taylor_errors(s), [0.0, 1.0])
    # a parabola sampled every 2nd tick, (2k)²: second difference 8, Nakayama's error ½·8 = 4
    np.testing.assert_allclose(dm.taylor_errors(np.arange(12.0) ** 2, step=2), [4.0] * 3)
    alpha = 1.0
    assert dm.steering_entropy(np.zeros(40), alpha) == 0.0  # all in the central bin
    rng = np.random.default_rng(0)
    # errors placed in the 9 bins equally often -> entropy 1 (base 9)
    centres = np.array([-7, -3.5, -1.5, -0.75, 0.0, 0.75, 1.5, 3.5, 7])
    e = np.repeat(centres, 30)
    rng.shuffle(e)
    edges = np.asarray(dm.ENTROPY_EDGES) * alpha
    counts = np.bincount(np.searchsorted(edges, e, side="right"), minlength=9)
    assert counts.tolist() == [30] * 9
    # an angle sequence with exactly these errors: δ_n = δ̂_n + e_n
    seq = [0.0, 0.0, 0.0]
    for err in e:
        d1, d2 = seq[-1] - seq[-2], seq[-2] - seq[-3]
        seq.append(seq[-1] + d1 + 0.5 * (d1 - d2) + err)
    assert dm.steering_entropy(np.asarray(seq), alpha) == pytest.approx(1.0)
    two = np.r_[np.zeros(20), 0.75 * np.ones(20)]  # errors in 2 bins, 50/50 -> log9(2)
    seq = [0.0, 0.0, 0.0]
    for err in two:
        d1, d2 = seq[-1] - seq[-2], seq[-2] - seq[-3]
        seq.append(seq[-1] + d1 + 0.5 * (d1 - d2) + err)
    assert dm.steering_entropy(np.asarray(seq), alpha) == pytest.approx(math.log(2) / math.log(9))
    assert math.isnan(dm.steering_entropy(np.zeros(8), alpha))


def test_alpha_is_the_quantile_of_pooled_per_episode_errors():
    ep1 = np.r_[np.zeros(3), np.ones(7)]  # errors [1, 0, 0, ...]
    alpha = dm.entropy_alpha([ep1, np.zeros(10)], step=1, quantile=0.9)
    errs = np.abs(np.r_[dm.taylor_errors(ep1), dm.taylor_errors(np.zeros(10))])
    assert alpha == pytest.approx(np.quantile(errs, 0.9))


def test_distance_before_leaving_the_track():
    d, i = dm.distance_before_offtrack([0, 5, 10, 15, 20], [0.0, 0.5, -1.01, 0.2, 1.5])
    assert (d, i) == (10.0, 2)  # the first tick beyond an edge, not the last
    assert dm.distance_before_offtrack([0, 5, 10], [0.1, -0.99, 1.0]) == (10.0, None)
    trace = pd.DataFrame(
        {
            "time_s": [-0.04, -0.02, 0.0, 0.02, 0.04, 0.06],
            "dist_raced": [0.0, 0.0, 0.0, 1.0, 2.0, 3.0],
            "track_pos": [0.0, 0.0, 0.3, 0.8, 1.2, 1.5],
            "speed_x": [0.0, 0.0, 10.0, 20.0, 30.0, 40.0],
            "laps": [0, 0, 0, 0, 0, 0],
            "steer": [0.5, 0.5, 0.1, 0.2, 0.3, 0.4],
            "expert_steer": [0.5, 0.5, 0.0, 0.0, 0.0, 0.0],
        }
    )
    m = episode_metrics(trace, MetricsConfig(), 0.05, 0.366519)
    assert m["distance_m"] == 2.0 and m["left_track"] == 1.0
    assert m["on_policy_mae"] == pytest.approx((0.1 + 0.2) / 2)  # race time >= 0, on track
    assert m["mean_speed_kmh"] == pytest.approx(15.0)
