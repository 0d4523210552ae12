"""Metrics against values computed by hand on small arrays."""

import math

import numpy as np
import pytest

from pernn import metrics as mt

Y = np.array([1.0, 2.0, 3.0, 4.0])
P = np.array([1.5, 2.0, 2.0, 5.0])


def test_point_metrics_by_hand():
    assert mt.mae(Y, P) == pytest.approx((0.5 + 0 + 1 + 1) / 4)
    assert mt.rmse(Y, P) == pytest.approx(math.sqrt((0.25 + 0 + 1 + 1) / 4))
    assert mt.bias(Y, P) == pytest.approx((0.5 + 0 - 1 + 1) / 4)
    # ss_tot = 1.5^2 + .5^2 + .5^2 + 1.5^2 = 5 ; ss_res = 2.25
    assert mt.r2(Y, P) == pytest.approx(1 - 2.25 / 5)


def test_rows_without_an_observation_are_not_scored_and_lengths_must_match():
    assert mt.mae([1.0, np.nan, 3.0], [2.0, 5.0, 3.0]) == 0.5
    with pytest.raises(ValueError, match="differ in length"):
        mt.mae([1.0], [1.0, 2.0])


@pytest.mark.parametrize("fn", [mt.mae, mt.rmse, mt.bias, mt.r2, mt.regression_metrics])
def test_a_missing_prediction_is_an_error_not_a_dropped_point(fn):
    """A filler that cannot predict some points must not be scored on the easier rest."""
    with pytest.raises(mt.MissingPredictionError, match="1 of 3 observed points") as info:
        fn([1.0, 2.0, 3.0], [1.0, np.nan, 3.0])
    assert (info.value.n_missing, info.value.n_observed) == (1, 3)
    with pytest.raises(mt.MissingPredictionError):
        fn([1.0, 2.0, 3.0], [1.0, 2.0, np.inf])


def test_wasserstein_of_shifted_sample_is_the_shift():
    assert mt.wasserstein(Y, Y + 0.7) == pytest.approx(0.7)


def test_mmd_by_hand_authors_variant():
    y, p = np.array([0.0, 1.0]), np.array([0.0, 2.0])

    def k(a, b):
        return math.exp(-((a - b) ** 2))

    kyy = (k(0, 0) + k(0, 1) + k(1, 0) + k(1, 1)) / 4
    kpp = (k(0, 0) + k(0, 2) + k(2, 0) + k(2, 2)) / 4
    kyp = (k(0, 0) + k(0, 2) + k(1, 0) + k(1, 2)) / 4
    assert mt.mmd(y, p, variant="authors") == pytest.approx(math.sqrt(kyy + kpp - 2 * kyp))


def test_mmd_standardised_is_unit_free_and_zero_for_identical_samples():
    rng = np.random.default_rng(0)
    y, p = rng.normal(size=500), rng.normal(0.3, 1.2, size=500)
    assert mt.mmd(y, y) == pytest.approx(0.0, abs=1e-7)
    assert mt.mmd(y * 1000, p * 1000) == pytest.approx(mt.mmd(y, p), rel=1e-9)
    assert mt.mmd(y * 1000, p * 1000, variant="authors") != pytest.approx(
        mt.mmd(y, p, variant="authors")
    )


def test_kl_by_hand_with_two_bins():
    # smoothed: union range [0, 1], 2 bins; y counts (2, 0), p counts (1, 1)
    y, p = np.array([0.1, 0.2]), np.array([0.1, 1.0])
    py = np.array([2.5, 0.5]) / 3.0
    qp = np.array([1.5, 1.5]) / 3.0
    assert mt.kl_divergence(y, p, bins=2) == pytest.approx(float(np.sum(py * np.log(py / qp))))
    assert mt.kl_divergence(y, y, bins=10) == pytest.approx(0.0)


def test_kl_authors_variant_drops_predictions_outside_observed_range():
    y = np.array([0.0, 1.0, 1.0, 2.0, 2.0, 2.0])
    p = np.array([0.0, 1.0, 1.0, 2.0, 50.0, 60.0])  # two predictions beyond the observed range
    # authors: 2 bins over [0, 2]; y counts (1, 5); in-range p counts (1, 3); + 1e-10 each
    py = np.array([1 / 6, 5 / 6]) + 1e-10
    qp = np.array([1 / 4, 3 / 4]) + 1e-10
    py, qp = py / py.sum(), qp / qp.sum()
    expected = float(np.sum(py * np.log(py / qp)))
    assert mt.kl_divergence(y, p, variant="authors", bins=2) == pytest.approx(expected)
    # the default variant sees the outliers and says the distributions differ much more
    assert mt.kl_divergence(y, p, bins=2) > 3 * expected


def test_regression_metrics_and_mean_sd():
    out = mt.regression_metrics(Y, P)
    assert set(out) == {"n", "mae", "rmse", "bias", "r2", "wasserstein", "mmd", "kl"}
    assert out["n"] == 4
    mean, sd = mt.mean_sd([1.0, 2.0, 3.0])
    assert (mean, sd) == (2.0, 1.0)
    assert math.isnan(mt.mean_sd([1.0])[1])
