"""Gap-filling never reads observed NEE inside a gap, and rolls the ODE forward correctly."""

import numpy as np
import pytest

from pernn import schema
from pernn.baselines.mds import mds_fill_points
from pernn.nee import gaps as gapfill
from pernn.nee import synthetic
from pernn.nee.config import GapsConfig

FEATURES = (schema.TA, schema.SW_IN)


class ChainPredictor:
    """NEE_{k+1} = NEE_k + 0.1 * Ta_k (a known one-step map) and Reco = 2 + 0.1 * Ta."""

    name = "chain"
    uses_state = True
    has_reco = True

    def step(self, x, nee_t, ta_k):
        return np.asarray(nee_t) + 0.1 * x[:, 0]

    def reco(self, x, nee_t, ta_k):
        return 2.0 + 0.1 * x[:, 0] + 0.0 * np.asarray(nee_t)

    def outputs(self, x, nee_t, ta_k):
        return {"nee_next": self.step(x, nee_t, ta_k)}


@pytest.fixture(scope="module")
def table_and_gaps():
    table = synthetic.model_table(days=120, seed=5, missing=0.1)
    cfg = GapsConfig(lengths_days={"1d": 1, "1w": 7}, counts={"1d": 6, "1w": 3}, seed=2)
    gaps = gapfill.index_gaps(table, gapfill.place_gaps(table, cfg))
    return table, gaps


@pytest.mark.parametrize(
    "fill", ["chain_rollout", "chain_reco", "chain_reco_cal", "persistence", "mds"]
)
def test_fillers_never_read_observed_nee_inside_the_gap(table_and_gaps, fill):
    table, gaps = table_and_gaps

    def run(t, g):
        if fill == "persistence":
            return gapfill.fill_persistence(t, [g])
        if fill == "mds":
            return gapfill.fill_mds(t, [g])
        return gapfill.fill_gaps(
            ChainPredictor(), t, [g], FEATURES, 3.0, fill.removeprefix("chain_")
        )

    col = table.columns.get_loc(schema.NEE)
    for g in gaps:  # each gap is its own experiment: poison only its observed NEE
        poisoned = table.copy()
        vals = poisoned.iloc[g.a : g.b, col]
        poisoned.iloc[g.a : g.b, col] = np.where(vals.notna(), 1e6, np.nan)
        clean, dirty = run(table, g), run(poisoned, g)
        np.testing.assert_array_equal(clean["predicted"].to_numpy(), dirty["predicted"].to_numpy())
        assert (dirty["observed"] == 1e6).all()  # scoring still sees the (poisoned) truth
        assert np.isfinite(clean["predicted"]).all()


def test_rollout_chains_one_step_predictions_from_the_last_observation(table_and_gaps):
    table, gaps = table_and_gaps
    filled = gapfill.fill_gaps(ChainPredictor(), table, gaps, FEATURES, 3.0, "rollout")
    ta = table[schema.TA].to_numpy()
    night = table[schema.IS_NIGHT].to_numpy()
    nee = table[schema.NEE].to_numpy()
    for g in gaps:
        got = filled[filled["gap_id"] == g.gap_id].set_index("timestamp")["predicted"]
        # recompute by hand: state carried over consecutive night half-hours, anchored otherwise
        state = nee[g.a - 1] if night[g.a - 1] and np.isfinite(nee[g.a - 1]) else np.nan
        expected = {}
        for i in range(g.a, g.b):
            if not night[i]:
                state = np.nan
                continue
            if np.isfinite(state) and night[i - 1]:
                state = state + 0.1 * ta[i - 1]
            else:
                state = 2.0 + 0.1 * ta[i]  # the Reco anchor
            expected[table[schema.TIMESTAMP_START].iloc[i]] = state
        for ts, value in got.items():
            assert value == pytest.approx(expected[ts], rel=1e-12)


def test_mds_uses_similar_conditions_and_reports_its_attempt():
    table = synthetic.model_table(days=60, seed=1, missing=0.0, noise=0.0)
    i = 30 * 48 + 2  # a night half-hour in the middle
    values, src = mds_fill_points(table, np.array([i]), (i - 24, i + 24))
    assert src[0].startswith("lut3")
    # donors are night rows within +-7 days with Ta within 2.5 degC: NEE = Reco(Ta) is close
    assert values[0] == pytest.approx(table[schema.NEE].iloc[i], rel=0.25)
