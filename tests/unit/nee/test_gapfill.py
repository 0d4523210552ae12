"""Gap-filling never reads observed NEE inside a gap, and rolls the ODE forward correctly."""

import numpy as np
import pandas as pd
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
    "fill",
    [
        "chain_rollout",
        "chain_reco",
        "chain_reco_cal",
        "persistence",
        "mds",
        "lloyd_taylor",
        "lloyd_taylor_cal",
    ],
)
def test_fillers_never_read_observed_nee_inside_the_gap(table_and_gaps, fill):
    table, gaps = table_and_gaps

    def run(t, g):
        if fill == "persistence":
            return gapfill.fill_persistence(t, [g])
        if fill == "mds":
            return gapfill.fill_mds(t, [g])
        if fill == "lloyd_taylor":
            return gapfill.fill_lloyd_taylor(t, [g], 7.0, "fit")
        if fill == "lloyd_taylor_cal":
            return gapfill.fill_lloyd_taylor(t, [g], 7.0, "cal", rb_base=3.0)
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


def test_physics_alone_recovers_lloyd_taylor_with_rb_from_either_side():
    """Noise-free Lloyd-Taylor night NEE with rb drifting in time: rb fitted on the week
    before and after each gap and interpolated gives back the truth closely; the calibrated
    constant-rb form does as well; neither reads the gap's NEE (test above)."""
    table = synthetic.model_table(days=120, seed=5, missing=0.1, noise=0.0)
    cfg = GapsConfig(lengths_days={"1w": 7}, counts={"1w": 3}, seed=2)
    gaps = gapfill.index_gaps(table, gapfill.place_gaps(table, cfg))
    truth = table[schema.RECO]
    for mode, kwargs in (("fit", {}), ("cal", {"rb_base": 1.0})):
        filled = gapfill.fill_lloyd_taylor(table, gaps, 7.0, mode, **kwargs)
        assert np.isfinite(filled["predicted"]).all(), mode
        # the synthetic E0 column is noisy (+-5 K around the truth): a few per cent at most
        ref = truth.set_axis(table[schema.TIMESTAMP_START]).loc[filled["timestamp"]].to_numpy()
        rel = np.abs(filled["predicted"].to_numpy() - ref) / ref
        assert np.median(rel) < 0.05, mode


def test_every_filler_lists_the_same_points_in_the_same_order(table_and_gaps):
    table, gaps = table_and_gaps
    frames = [
        gapfill.fill_gaps(ChainPredictor(), table, gaps, FEATURES, 3.0, "rollout"),
        gapfill.fill_gaps(ChainPredictor(), table, gaps, FEATURES, 3.0, "reco_cal"),
        gapfill.fill_persistence(table, gaps),
        gapfill.fill_mds(table, gaps),
        gapfill.fill_lloyd_taylor(table, gaps),
    ]
    for f in frames[1:]:
        pd.testing.assert_frame_equal(
            f[["gap_id", "split", "replicate", "timestamp", "observed"]],
            frames[0][["gap_id", "split", "replicate", "timestamp", "observed"]],
        )


def test_hidden_drivers_are_missing_inside_the_gap(table_and_gaps):
    """A model that needs a driver measured with NEE (here SW_IN stands in for an EC flux)
    cannot use it inside the gap: its Reco fills are NaN there, its roll-out steps only from
    the row before the gap, and poisoning that driver inside the gap changes nothing."""
    table, gaps = table_and_gaps
    hidden = (schema.SW_IN,)
    reco = gapfill.fill_gaps(ChainPredictor(), table, gaps, FEATURES, 3.0, "reco", hidden=hidden)
    assert reco["predicted"].isna().all()
    free = gapfill.fill_gaps(
        ChainPredictor(), table, gaps, (schema.TA,), 3.0, "reco", hidden=hidden
    )
    assert free["predicted"].notna().all()  # a model without the hidden driver is unaffected
    roll = gapfill.fill_gaps(
        ChainPredictor(), table, gaps, FEATURES, 3.0, "rollout", hidden=hidden
    )
    assert not (roll["how"] == "anchor_reco").any()
    col = table.columns.get_loc(schema.SW_IN)
    uses_sw = (schema.SW_IN, schema.TA)  # ChainPredictor steps with x[:, 0]: here SW_IN
    changed = 0
    for g in gaps:
        poisoned = table.copy()
        poisoned.iloc[g.a : g.b, col] = 1e6
        for hide, expect_same in ((hidden, True), ((), False)):
            a = gapfill.fill_gaps(
                ChainPredictor(), table, [g], uses_sw, 3.0, "rollout", hidden=hide
            )
            b = gapfill.fill_gaps(
                ChainPredictor(), poisoned, [g], uses_sw, 3.0, "rollout", hidden=hide
            )
            same = np.array_equal(a["predicted"].to_numpy(), b["predicted"].to_numpy(), True)
            if expect_same:
                assert same, g.gap_id
            else:
                changed += not same
    assert changed > 0  # without hiding, the poisoned driver does reach the fill
