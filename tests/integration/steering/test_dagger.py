"""DAgger in real TORCS: a round on a short stretch of a real track, empty road and traffic,
through the live evaluation's harness. Every visited tick is a row whose label is the hosted
expert's command at that tick (the same the live evaluation records), the car got the mixture,
a rerun gives the same rows, the rows become a training split the pipeline reads, and driving
on a validation or test track is refused before any simulator starts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from pernn.config import load_params
from pernn.errors import ConfigError
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering import dagger as dg
from pernn.steering.config import CleanConfig, EvaluateConfig, MetricsConfig, SplitConfig
from pernn.steering.control import PursuitSteer
from pernn.steering.data import read_split, to_split
from pernn.steering.features import assign_splits, output_columns
from pernn.steering.live import Harness, LiveJob, run_jobs
from pernn.steering.stages import resolve_physics
from pernn.torcs.bridge import N_VALUES
from pernn.torcs.policies import Observation
from pernn.torcs.tracks import installed_tracks

pytestmark = [pytest.mark.torcs, pytest.mark.slow]

PARAMS = load_params()
TRACK = "g-track-1"  # a training track of the small set (the authors' 6)
CFG = dg.DaggerConfig(
    rounds=2, beta=(1.0, 0.5), episodes={"empty": 1, "traffic": 1}, max_distance_m=250.0, seed=3
)


@dataclasses.dataclass
class Setup:
    harness: Harness
    policy: PursuitSteer
    physics: dict
    split: dict  # the shape of metrics/steering/data/split.json
    allowed: tuple[str, ...]


@pytest.fixture(scope="module")
def setup(torcs_cfg) -> Setup:
    ev = scfg.load("evaluate_steering", EvaluateConfig, PARAMS)
    angles = torcs_cfg.sensors.track_angles_deg
    h = Harness(ev, torcs_cfg, MetricsConfig(), 0.05, 0.366519, angles)  # car1-trb1's lock
    physics, _ = resolve_physics(PARAMS)
    (pp,) = physics.values()
    split_cfg = scfg.load("split_steering", SplitConfig, PARAMS)
    tracks = {n: t.category for n, t in installed_tracks(torcs_cfg.system.data_dir).items()}
    by_track, sets = assign_splits(tracks, split_cfg)
    split = {
        "tracks": {s: sorted(t for t, v in by_track.items() if v == s) for s in ("val", "test")},
        "train_sets": {k: {"tracks": v} for k, v in sets.items()},
    }
    allowed = dg.training_tracks(split, "small")
    return Setup(h, PursuitSteer.from_physics(pp, angles), physics, split, allowed)


@pytest.fixture(scope="module")
def round1(setup) -> dg.RoundData:
    return dg.collect(setup.policy, 1, CFG, [TRACK], setup.allowed, setup.harness, progress=False)


@pytest.fixture(scope="module")
def round0(setup) -> dg.RoundData:
    """The expert alone, each of the 2 episodes stopped at its share of 1,200 ticks."""
    cfg = dataclasses.replace(CFG, max_ticks_per_round=1200)
    return dg.collect(None, 0, cfg, [TRACK], setup.allowed, setup.harness, progress=False)


def test_a_round_records_every_tick_with_the_experts_command_as_label(setup, round1):
    rows, episodes = round1.rows, round1.episodes
    assert list(episodes[dg.LIVE_SCENARIO]) == ["empty", "traffic"]
    assert set(episodes["status"]) <= {"max distance", "left track"}
    assert episodes["drivers"].iloc[1].count("berniw") >= 2  # traffic
    assert (episodes["ticks"] > 300).all() and episodes["ticks"].sum() == len(rows)
    # the live evaluation drives the same jobs: its trace holds, tick by tick, what the
    # harness recorded (the expert's command) and what TORCS applied to the car
    h = dataclasses.replace(
        setup.harness, cfg=dataclasses.replace(setup.harness.cfg, max_distance_m=250.0)
    )
    jobs = [LiveJob("policy", -1, TRACK, s, CFG.seed + 1000) for s in ("empty", "traffic")]
    _, traces, _ = run_jobs(jobs, lambda j: dg.MixedSteer(setup.policy, 0.5), h, False)
    for (scen, got), (_, trace) in zip(
        rows.groupby(dg.LIVE_SCENARIO, observed=True), traces.groupby("scenario"), strict=True
    ):
        assert len(got) == len(trace), scen
        np.testing.assert_array_equal(got[sc.TIME], trace["time_s"])
        label = got[sc.STEER].to_numpy()
        np.testing.assert_array_equal(label.astype(np.float32), trace["expert_steer"])
        applied = got[dg.APPLIED].to_numpy()
        # the last command is never applied: the race ended at that tick
        np.testing.assert_allclose(applied[:-1], trace["steer"].to_numpy()[:-1], atol=1e-6)
        np.testing.assert_allclose(applied, 0.5 * label + 0.5 * got[dg.POLICY], atol=1e-12)
        assert np.abs(applied - label).max() > 0.05  # the label is not the applied command
        in_range = (got[sc.OPPONENTS].to_numpy() < 200.0).any()
        assert in_range == (scen == "traffic")  # opponents seen in traffic only
    # the policy's column is the policy on the very sensors of that row
    v = np.zeros((len(rows), N_VALUES))
    v[:, : len(sc.SCR_NAMES)] = rows[sc.SCR_NAMES].to_numpy()
    again = [setup.policy(Observation(r)) for r in v]
    np.testing.assert_allclose(rows[dg.POLICY], np.clip(again, -1, 1), atol=1e-6)
    assert set(rows[sc.SCENARIO]) == {"D1", "D2"} and (rows[dg.ROUND] == 1).all()


def test_a_rerun_with_the_same_seed_gives_the_same_data(setup, round1):
    again = dg.collect(setup.policy, 1, CFG, [TRACK], setup.allowed, setup.harness, progress=False)
    pd.testing.assert_frame_equal(again.rows, round1.rows)
    keep = [c for c in round1.episodes.columns if c != "wall_s"]
    pd.testing.assert_frame_equal(again.episodes[keep], round1.episodes[keep])


def test_round_zero_is_the_expert_alone_in_the_harness(round0):
    rows = round0.rows
    np.testing.assert_array_equal(rows[dg.APPLIED], rows[sc.STEER])
    assert rows[dg.POLICY].isna().all() and (rows[dg.BETA] == 1.0).all()
    assert set(round0.episodes["status"]) == {"stopped"}  # at its share, still on the road
    assert round0.episodes["ticks"].tolist() == [600, 600] and len(rows) == 1200
    assert (rows[sc.TRACK_POS].abs() < 1.0).all()


def test_aggregated_rounds_become_a_training_split(setup, round0, round1, tmp_path):
    agg = dg.aggregate(round1.rows, round0.rows)
    pd.testing.assert_frame_equal(agg, dg.aggregate(round0.rows, round1.rows))
    split_cfg = scfg.load("split_steering", SplitConfig, PARAMS)
    clean_cfg = scfg.load("clean_torcs", CleanConfig, PARAMS)
    angles = setup.harness.angles_deg
    table, rep = dg.training_table(agg, split_cfg, clean_cfg, angles, setup.allowed)
    features = sc.expand_features(split_cfg.features)
    assert list(table.columns)[: len(output_columns(features))] == output_columns(features)
    assert 0 < len(table) < len(agg) and rep["clean"]["rules"]["start_transient"]["dropped"] > 0
    assert set(rep["rows_by_round"]) == {"0", "1"}
    # labels: the expert's command of the very tick, after cleaning
    keyed = agg.set_index([sc.EPISODE_ID, sc.TICK])[sc.STEER]
    want = keyed.loc[list(zip(table[sc.EPISODE_ID], table[sc.TICK], strict=True))].to_numpy()
    np.testing.assert_array_equal(table[sc.STEER], want.astype(np.float32))
    # ... and the training code reads it like data/processed/steering/train.parquet
    table.to_parquet(tmp_path / "train.parquet")
    df = read_split(tmp_path, "train", features, [TRACK])
    split = to_split(df, features, setup.physics)
    np.testing.assert_array_equal(split.tensors["steer"].numpy().ravel(), table[sc.STEER])
    assert split.tensors["x"].shape == (len(table), len(features))


def test_driving_on_a_validation_or_test_track_is_refused(setup):
    held_out = [setup.split["tracks"]["val"][0], setup.split["tracks"]["test"][0]]
    assert TRACK in setup.allowed and not set(held_out) & set(setup.allowed)
    for track in held_out:  # refused as a whole, before the training track is driven
        with pytest.raises(ConfigError, match=rf"\['{track}'\] are not training tracks"):
            dg.collect(
                setup.policy, 1, CFG, [TRACK, track], setup.allowed, setup.harness, progress=False
            )


def test_the_expert_takes_over_near_the_edge_and_the_round_goes_on(setup):
    """The pure-pursuit heuristic alone leaves g-track-1 within 600 m; with the takeover the
    expert steers from |trackPos| > 0.9 back to 0.5, so the episode reaches its cap. The
    takeover column follows the hysteresis on each row's own trackPos and angle, the car got
    the expert's command exactly there, the policy's elsewhere, and every row keeps the label."""
    cfg = dataclasses.replace(
        CFG,
        beta=(1.0, 0.0),
        episodes={"empty": 1},
        max_distance_m=600.0,
        takeover=dg.TakeoverConfig(enter_trackpos=0.9, exit_trackpos=0.5),
    )
    without = dg.collect(
        setup.policy, 1, dataclasses.replace(cfg, takeover=None), [TRACK], setup.allowed,
        setup.harness, progress=False,
    )  # fmt: skip
    assert without.episodes["status"].tolist() == ["left track"]
    got = dg.collect(setup.policy, 1, cfg, [TRACK], setup.allowed, setup.harness, progress=False)
    ep, rows = got.episodes.iloc[0], got.rows
    assert ep["status"] == "max distance" and ep["takeovers"] >= 1
    assert 0.0 < ep["takeover_fraction"] < 1.0
    assert ep["policy_distance_m"] < ep["distance_m"]  # the policy's own distance: 1st takeover
    assert cfg.takeover is not None
    hysteresis = dg.Takeover(cfg.takeover)
    pos, angle = rows[sc.TRACK_POS], rows[sc.ANGLE]
    want = [hysteresis.update(p, a) for p, a in zip(pos, angle, strict=True)]
    taken = rows[dg.TAKEOVER].to_numpy() == 1
    np.testing.assert_array_equal(taken, want)
    np.testing.assert_array_equal(rows[dg.APPLIED][taken], rows[sc.STEER][taken])
    np.testing.assert_array_equal(rows[dg.APPLIED][~taken], rows[dg.POLICY][~taken])
    assert rows[dg.POLICY].notna().all()  # the policy answered on every tick, also when overruled
