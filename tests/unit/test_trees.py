"""Tree baselines (pernn.baselines.trees): the random forest's prediction is the trees' mean
summed in tree order, whatever n_jobs it was fitted with, and survives a save/load."""

from __future__ import annotations

import numpy as np
import pytest

from pernn.baselines.trees import TreeRegressor


@pytest.fixture()
def data():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 4)).astype(np.float32)
    nee_t = rng.normal(size=600).astype(np.float32)
    y = (x[:, 0] * 2.0 + np.sin(x[:, 1]) + 0.5 * nee_t + rng.normal(0, 0.1, 600)).astype(
        np.float32
    )
    return x, nee_t, y


def test_the_forest_predicts_the_mean_of_its_trees_in_tree_order(data, tmp_path):
    x, nee_t, y = data
    model = TreeRegressor("random_forest", True, {"n_estimators": 64, "n_jobs": 2}, seed=0)
    model.fit(x[:400], nee_t[:400], y[:400], x[400:], nee_t[400:], y[400:])
    design = np.column_stack([x, nee_t]).astype(np.float32)
    expected = np.zeros(len(x))
    for tree in model.model.estimators_:
        expected += tree.predict(design)
    expected /= len(model.model.estimators_)
    pred = model.predict(x, nee_t)
    assert np.array_equal(pred, expected)  # bit for bit: one order of summation
    assert model.model.n_jobs == 2  # the fitted model keeps its setting
    loaded = TreeRegressor.load(model.save(tmp_path / "rf.joblib"))
    assert np.array_equal(loaded.predict(x, nee_t), expected)


def test_predict_before_fit_is_an_error(data):
    x, nee_t, _ = data
    with pytest.raises(RuntimeError, match="predict before fit"):
        TreeRegressor("random_forest", False, {}, seed=0).predict(x, nee_t)
