"""DAgger's pure parts: the configuration, the beta mixture, the training-track guard, the
round plan, episode rows in the canonical layout, aggregation and the training table (on the
real fixture slices)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pernn.config import from_dict, load_params
from pernn.errors import ConfigError, DataError, SimulatorError
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering import dagger as dg
from pernn.steering.clean import clean
from pernn.steering.config import CleanConfig, LiveScenarioConfig, SplitConfig
from pernn.steering.control import PursuitSteer
from pernn.steering.features import output_columns, split_tables
from pernn.steering.live import LiveJob, TickLimit
from pernn.torcs.bridge import N_VALUES, V_LAPS, V_TIME, Status
from pernn.torcs.config import SCR_TRACK_ANGLES_DEG
from pernn.torcs.episode import EpisodeLog
from pernn.torcs.policies import STOP, Action, Observation

PARAMS = load_params()
SCENARIOS = {
    "empty": LiveScenarioConfig(),
    "traffic": LiveScenarioConfig(opponents=(2, 3), opponent_indices=(4, 5, 6)),
}
SPLIT = {  # the shape of metrics/steering/data/split.json
    "tracks": {"train": ["a", "b", "c"], "val": ["v"], "test": ["t1", "t2"], "unused": []},
    "train_sets": {"small": {"n_tracks": 2, "tracks": ["a", "b"]}},
}


def obs(expert: float | None, finders: float = 50.0) -> Observation:
    v = np.zeros(N_VALUES)
    v[sc.INDEX["track_1"] : sc.INDEX["track_1"] + 19] = finders
    v[sc.INDEX[sc.STEER]] = math.nan if expert is None else expert
    return Observation(v)


# --- configuration ---------------------------------------------------------------------------
def test_config_is_strict_and_checks_its_values():
    cfg = from_dict(dg.DaggerConfig, {"rounds": 3, "beta": [1, 0.5, 0]}, dg.SECTION)
    assert cfg.beta == (1.0, 0.5, 0.0) and cfg.episodes == {"empty": 1, "traffic": 1}
    assert cfg.beta_of(1) == 0.5
    with pytest.raises(ConfigError, match="round 3 outside 0..2"):
        cfg.beta_of(3)
    with pytest.raises(ConfigError, match="unknown"):
        from_dict(dg.DaggerConfig, {"rounds": 1, "beta": [1], "betas": [1]}, dg.SECTION)
    bad = [
        ({"rounds": 2, "beta": [1.0]}, "one value per round"),
        ({"rounds": 0, "beta": []}, "rounds must be >= 1"),
        ({"rounds": 2, "beta": [1.0, 1.5]}, r"\[0, 1\]"),
        ({"rounds": 1, "beta": [1.0], "episodes": {"traffic": 0}}, "episodes.traffic"),
        ({"rounds": 1, "beta": [1.0], "episodes": {}}, "at least one"),
        ({"rounds": 1, "beta": [1.0], "max_ticks_per_round": 0}, "max_ticks_per_round"),
        ({"rounds": 1, "beta": [1.0], "max_distance_m": 0}, "max_distance_m"),
        ({"rounds": 1, "beta": [1.0], "select": "best"}, "select"),
        ({"rounds": 1, "beta": [1.0], "validation": "test"}, "validation"),
    ]
    for raw, msg in bad:
        with pytest.raises(ConfigError, match=msg):
            from_dict(dg.DaggerConfig, raw, dg.SECTION)


# --- the mixture -----------------------------------------------------------------------------
def test_the_configured_dagger_is_what_params_yaml_says():
    cfg = from_dict(dg.DaggerConfig, PARAMS[dg.SECTION], dg.SECTION)
    assert cfg.select == "val_distance" and cfg.validation == "harness"
    assert cfg.takeover is not None and cfg.takeover.enter_trackpos == 0.95
    assert dg.best_round([100.0, 900.0, 900.0, 300.0]) == 2  # a tie: the later round
    with pytest.raises(ValueError, match="no round"):
        dg.best_round([])


def test_mix_is_the_expert_at_one_the_policy_at_zero_and_linear_between():
    assert dg.mix(1.0, 0.3, math.nan) == 0.3  # no policy needed when the expert drives
    assert dg.mix(0.0, 0.3, -0.5) == -0.5
    assert dg.mix(0.25, 0.4, -0.4) == pytest.approx(0.25 * 0.4 - 0.75 * 0.4)


def test_mixed_steer_labels_with_the_expert_and_records_every_tick():
    steer = dg.MixedSteer(lambda o: 3.0, beta=0.5)  # the policy's command is clipped to 1
    assert steer(obs(0.2)) == pytest.approx(0.6)
    assert steer(obs(-0.4)) == pytest.approx(0.3)
    assert steer.records == [
        (0.2, 1.0, pytest.approx(0.6), 0.0),
        (-0.4, 1.0, pytest.approx(0.3), 0.0),
    ]
    expert_only = dg.MixedSteer(None, beta=1.0)
    assert expert_only(obs(-0.7)) == -0.7
    assert math.isnan(expert_only.records[0][1])
    with pytest.raises(ConfigError, match="needs a policy"):
        dg.MixedSteer(None, beta=0.9)
    with pytest.raises(SimulatorError, match="hosted expert"):
        expert_only(obs(None))


def obs_at(expert: float, track_pos: float, angle: float = 0.0) -> Observation:
    o = obs(expert)
    o.array[sc.INDEX[sc.TRACK_POS]] = track_pos
    o.array[sc.INDEX[sc.ANGLE]] = angle
    return o


def test_takeover_gives_the_expert_the_wheel_near_the_edge_until_the_car_is_back():
    cfg = dg.TakeoverConfig(enter_trackpos=0.8, exit_trackpos=0.4, enter_angle_rad=0.5)
    steer = dg.MixedSteer(lambda o: -0.3, beta=0.0, takeover=cfg)
    path = [(0.5, 0.0), (-0.85, 0.0), (-0.6, 0.0), (-0.3, 0.3), (-0.3, 0.1), (0.2, 0.6)]
    applied = [steer(obs_at(0.7, p, a)) for p, a in path]
    # the policy, the expert from |trackPos| > 0.8 until |trackPos| < 0.4 and |angle| < 0.2,
    # the policy again, the expert at |angle| > 0.5
    assert applied == [-0.3, 0.7, 0.7, 0.7, -0.3, 0.7]
    assert [r[3] for r in steer.records] == [0.0, 1.0, 1.0, 1.0, 0.0, 1.0]
    assert all(r[0] == 0.7 and r[1] == -0.3 for r in steer.records)  # label and policy kept
    expert = dg.MixedSteer(None, beta=1.0, takeover=cfg)  # the expert needs no takeover
    expert(obs_at(0.7, 0.95))
    assert expert.records[0][3] == 0.0
    for bad in ({"enter_trackpos": 0.3, "exit_trackpos": 0.4}, {"enter_trackpos": 1.2},
                {"exit_angle_rad": 0.6}):  # fmt: skip
        with pytest.raises(ConfigError, match="takeover"):
            from_dict(dg.TakeoverConfig, bad, "takeover")
    cfg2 = from_dict(dg.DaggerConfig, {"rounds": 1, "beta": [1], "takeover": {}}, dg.SECTION)
    assert cfg2.takeover == dg.TakeoverConfig()


def test_pursuit_steer_aims_at_the_end_of_the_longest_finder():
    physics = {"wheelbase_m": 2.64, "steer_lock_rad": 0.366519}  # car1-trb1.xml (test_models)
    steer = PursuitSteer.from_physics(physics, SCR_TRACK_ANGLES_DEG)
    o = obs(0.0, finders=5.0)
    o.array[sc.INDEX["track_12"]] = 100.0  # +20 deg: the road bends right
    want = -math.atan(2 * 2.64 * math.sin(math.radians(20.0)) / 100.0) / 0.366519
    assert steer(o) == pytest.approx(want, rel=1e-5) and want < 0  # steers right
    assert steer.last == {"theta": pytest.approx(math.radians(20.0)), "lookahead": 100.0}


def test_tick_limit_stops_the_episode_after_its_share():
    limited = TickLimit(lambda o: Action(steer=0.1), max_ticks=2)
    assert [limited(obs(0.0)) for _ in range(3)] == [Action(0.1), Action(0.1), STOP]
    assert limited.ticks == 2


# --- the guard -------------------------------------------------------------------------------
def test_only_training_tracks_are_allowed():
    allowed = dg.training_tracks(SPLIT, "small")
    assert allowed == ("a", "b")
    dg.check_tracks(["b", "a"], allowed)
    for track in ("v", "t1", "c"):  # validation, test, and a training track of another set
        with pytest.raises(ConfigError, match=rf"\['{track}'\] are not training tracks"):
            dg.check_tracks(["a", track], allowed)
    with pytest.raises(ConfigError, match="no tracks"):
        dg.check_tracks([], allowed)
    with pytest.raises(ConfigError, match="no training set 'large'"):
        dg.training_tracks(SPLIT, "large")
    leaky = {**SPLIT, "train_sets": {"small": {"tracks": ["a", "v"]}}}
    with pytest.raises(ConfigError, match=r"held-out \['v'\]"):
        dg.training_tracks(leaky, "small")


# --- the round plan --------------------------------------------------------------------------
def test_round_plan_order_seeds_scenarios_and_tick_share():
    cfg = dg.DaggerConfig(
        rounds=3, beta=(1.0, 0.5, 0.0), episodes={"empty": 1, "traffic": 2}, seed=7
    )
    jobs = dg.plan_round(cfg, 2, ["a", "b"], SCENARIOS, driver="pernn", model_seed=1)
    assert [(j.live.track, j.live.scenario, j.episode) for j in jobs] == [
        ("a", "empty", 0), ("a", "traffic", 0), ("a", "traffic", 1),
        ("b", "empty", 0), ("b", "traffic", 0), ("b", "traffic", 1),
    ]  # fmt: skip
    assert [j.live.traffic_seed for j in jobs[:3]] == [2007, 2007, 2008]
    assert [j.scenario for j in jobs[:3]] == ["D1", "D2", "D2"]
    assert {j.beta for j in jobs} == {0.0} and {j.max_ticks for j in jobs} == {None}
    assert jobs[2].live == LiveJob("pernn", 1, "a", "traffic", 2008)
    assert jobs[2].episode_id == "dagger/2/traffic/a/001"
    capped = dg.DaggerConfig(rounds=1, beta=(1.0,), max_ticks_per_round=1000)
    assert {j.max_ticks for j in dg.plan_round(capped, 0, ["a", "b", "c"], SCENARIOS)} == {166}


def test_round_plan_refuses_what_cannot_run():
    twice_empty = dg.DaggerConfig(rounds=1, beta=(1.0,), episodes={"empty": 2})
    with pytest.raises(ConfigError, match="identical copies"):
        dg.plan_round(twice_empty, 0, ["a"], SCENARIOS)
    unknown = dg.DaggerConfig(rounds=1, beta=(1.0,), episodes={"rain": 1})
    with pytest.raises(ConfigError, match=r"\['rain'\] are not live scenarios"):
        dg.plan_round(unknown, 0, ["a"], SCENARIOS)
    tiny = dg.DaggerConfig(rounds=1, beta=(1.0,), max_ticks_per_round=3)
    with pytest.raises(ConfigError, match="less than one tick"):
        dg.plan_round(tiny, 0, ["a", "b"], SCENARIOS)


# --- rows ------------------------------------------------------------------------------------
def episode_log(n: int) -> EpisodeLog:
    """A bridge episode of ``n`` ticks with random values (race time and laps set)."""
    ep = EpisodeLog("g-track-1", "road", "traffic", 0, 0, 1, "pernnbot 0", 0, Status.STOPPED, "")
    v = np.random.default_rng(0).uniform(-1, 1, (n, N_VALUES))
    v[:, V_TIME] = np.arange(n) * 0.02 - 1.0
    v[:, V_LAPS] = np.nan  # the ingest reads missing laps as 0
    ep.values = v
    return ep


def test_episode_rows_are_canonical_rows_with_the_expert_label(ingested):
    ep = episode_log(6)
    v = ep.values
    assert v is not None
    job = dg.DaggerJob(LiveJob("m", 0, "g-track-1", "traffic", 5), 2, 0.5, 1, "D2", max_ticks=5)
    records = np.column_stack(
        [v[:5, sc.INDEX[sc.STEER]], np.full(5, 0.1), np.full(5, 0.2), [0, 0, 1, 1, 0]]
    )
    rows = dg.episode_rows(ep, records, job)
    canonical = list(ingested[0].columns)
    assert list(rows.columns) == canonical + list(dg.DAGGER_COLUMNS)
    assert len(rows) == 5  # the tick the episode was stopped at is no visited tick
    np.testing.assert_array_equal(rows[sc.STEER], v[:5, sc.INDEX[sc.STEER]])
    np.testing.assert_array_equal(rows[sc.SCR_NAMES].to_numpy(), v[:5, : len(sc.SCR_NAMES)])
    assert rows[sc.TICK].tolist() == [0, 1, 2, 3, 4] and (rows[sc.LAP] == 0).all()
    assert set(rows[sc.EPISODE_ID]) == {"dagger/2/traffic/g-track-1/001"}
    assert set(rows[sc.SCENARIO]) == {"D2"} and set(rows[dg.LIVE_SCENARIO]) == {"traffic"}
    assert rows[dg.APPLIED].tolist() == [0.2] * 5 and rows[dg.POLICY].tolist() == [0.1] * 5
    assert rows[dg.TAKEOVER].tolist() == [0, 0, 1, 1, 0]
    for col, dtype in zip(canonical, ingested[0].dtypes, strict=True):
        if not isinstance(dtype, pd.CategoricalDtype):  # strings become categories later
            assert rows[col].dtype == dtype, col
    with pytest.raises(DataError, match="7 steering calls but only 6 ticks"):
        dg.episode_rows(ep, np.zeros((7, 4)), job)


def dagger_rows(table: pd.DataFrame, round_: int, track: str = "g-track-1") -> pd.DataFrame:
    """A real fixture episode dressed as round ``round_`` (the expert alone: beta 1)."""
    rows = table[table[sc.TRACK] == track].copy()
    rows[sc.EPISODE_ID] = f"dagger/{round_}/empty/{track}/000"
    rows[dg.ROUND] = np.int32(round_)
    rows[dg.BETA] = 1.0
    rows[dg.LIVE_SCENARIO] = "empty"
    rows[dg.APPLIED] = rows[sc.STEER]
    rows[dg.POLICY] = np.nan
    rows[dg.TAKEOVER] = np.int8(0)
    return dg.aggregate(None, rows)


def test_aggregate_keeps_every_round_in_one_order(table):
    r0, r1 = dagger_rows(table, 0), dagger_rows(table, 1)
    both = dg.aggregate(r0, r1)
    assert len(both) == len(r0) + len(r1)
    pd.testing.assert_frame_equal(both, dg.aggregate(r1, r0))  # whatever the inputs' order
    assert both[dg.ROUND].tolist() == [0] * len(r0) + [1] * len(r1)
    assert (np.diff(both[sc.TICK].to_numpy()[: len(r0)]) == 1).all()
    assert isinstance(both[sc.EPISODE_ID].dtype, pd.CategoricalDtype)
    pd.testing.assert_frame_equal(dg.aggregate(None, r0), r0)
    with pytest.raises(DataError, match=r"round \[1\] already in the aggregate"):
        dg.aggregate(both, r1)
    with pytest.raises(DataError, match="different columns"):
        dg.aggregate(r0, r1.drop(columns=[dg.POLICY]))


def configs() -> tuple[SplitConfig, CleanConfig]:
    split = scfg.load("split_steering", SplitConfig, PARAMS)
    return split, scfg.load("clean_torcs", CleanConfig, PARAMS)


def test_training_table_is_a_train_split_with_the_pipelines_labels(table):
    split_cfg, clean_cfg = configs()
    rows = dg.aggregate(dagger_rows(table, 0), dagger_rows(table, 1))
    out, rep = dg.training_table(rows, split_cfg, clean_cfg, SCR_TRACK_ANGLES_DEG, ["g-track-1"])
    features = sc.expand_features(split_cfg.features)
    assert list(out.columns) == output_columns(features) + list(dg.DAGGER_COLUMNS)
    # the same rows and labels as the pipeline's own split of the same (clean) episode
    demo, _ = clean(table[table[sc.TRACK] == "g-track-1"].reset_index(drop=True), clean_cfg)
    ref = split_tables(demo, pool_config(split_cfg), SCR_TRACK_ANGLES_DEG)[0]["train"]
    assert len(out) == 2 * len(ref) == rep["rows"] and rep["rows_by_round"] == {
        "0": len(ref),
        "1": len(ref),
    }
    for col in (sc.STEER, sc.THETA_LABEL, sc.LOOKAHEAD_LABEL, sc.EMPTY_ROAD, "is_d1"):
        np.testing.assert_array_equal(out[col].to_numpy()[: len(ref)], ref[col].to_numpy())
    assert (out[sc.SPLIT] == "train").all() and out[sc.STEER].dtype == np.float32
    assert out[dg.APPLIED].dtype == np.float32 and out[dg.ROUND].dtype == np.int32
    with pytest.raises(ConfigError, match=r"\['g-track-1'\] are not training tracks"):
        dg.training_table(rows, split_cfg, clean_cfg, SCR_TRACK_ANGLES_DEG, ["aalborg"])


def pool_config(cfg: SplitConfig) -> SplitConfig:
    """Every track of the table in the training pool (as training_table splits)."""
    return dataclasses.replace(
        cfg, test_categories=(), test_tracks=(), val_tracks=(), train_sets={"s": "all"}
    )


def test_cleaning_drops_the_ticks_the_pipeline_drops(table):
    split_cfg, clean_cfg = configs()
    rows = dagger_rows(table, 0)
    rows.loc[rows.index[:10], sc.TRACK_POS] = 1.5  # off the track: dropped by clean_torcs
    out, rep = dg.training_table(rows, split_cfg, clean_cfg, SCR_TRACK_ANGLES_DEG, ["g-track-1"])
    assert rep["clean"]["rules"]["off_track"]["flagged"] == 10
    assert len(out) == len(rows) - rep["clean"]["rows_dropped"]
    assert (out[sc.TRACK_POS].abs() <= 1.0).all()


def test_demonstrations_and_dagger_rows_make_one_training_table(table):
    split_cfg, clean_cfg = configs()
    out, _ = dg.training_table(
        dagger_rows(table, 0), split_cfg, clean_cfg, SCR_TRACK_ANGLES_DEG, ["g-track-1"]
    )
    demo = split_tables(table, pool_config(split_cfg), SCR_TRACK_ANGLES_DEG)[0]["train"]
    both = dg.with_demonstrations(out, demo)
    assert list(both.columns) == list(out.columns) and len(both) == len(demo) + len(out)
    assert both[dg.ROUND].tolist() == [-1] * len(demo) + [0] * len(out)
    np.testing.assert_array_equal(both[dg.APPLIED][: len(demo)], demo[sc.STEER])
    assert isinstance(both[sc.EPISODE_ID].dtype, pd.CategoricalDtype)
    assert both[sc.EPISODE_ID].nunique() == demo[sc.EPISODE_ID].nunique() + 1
    with pytest.raises(DataError, match="differ in columns"):
        dg.with_demonstrations(out, demo.drop(columns=[sc.LAP]))


def test_round_summary_gives_ticks_distance_and_on_policy_error_per_scenario():
    episodes = pd.DataFrame(
        {
            dg.LIVE_SCENARIO: ["empty", "traffic", "traffic"],
            "ticks": [100, 50, 70],
            "distance_m": [300.0, 100.0, 200.0],
            "status": ["max distance", "left track", "left track"],
            "policy_mae": [0.1, 0.2, 0.4],
            "policy_distance_m": [300.0, 50.0, 200.0],
            "takeovers": [0, 2, 0],
            "takeover_fraction": [0.0, 0.5, 0.0],
        }
    )
    out = dg.round_summary(dg.RoundData(pd.DataFrame(index=range(220)), episodes, 2.0))
    assert (out["episodes"], out["ticks"], out["ticks_per_s"]) == (3, 220, 110.0)
    assert out["traffic"] == {
        "episodes": 2,
        "ticks": 120,
        "distance_m_mean": 150.0,
        "left_track": 2,
        "policy_mae": pytest.approx(0.3),
        "policy_distance_m_mean": 125.0,
        "takeovers": 2,
        "takeover_fraction": pytest.approx(25 / 120),
        "km_per_takeover": pytest.approx(0.15),
    }
    assert math.isnan(out["empty"]["km_per_takeover"])  # no takeover: not a number of km


def test_the_dagger_stage_depends_on_every_key_it_runs_with_but_the_model_list():
    """dvc.yaml lists dagger_steering's keys one by one, so that adding a model adds its
    stage without rerunning the others; a new key must be added there too (else changing it
    would not rerun the stage)."""
    dvc = yaml.safe_load((Path(__file__).parents[3] / "dvc.yaml").read_text())
    declared = dvc["stages"]["dagger_steering"]["do"]["params"]
    section = dg.SECTION
    keys = {p.removeprefix(f"{section}.") for p in declared if p.startswith(f"{section}.")}
    assert section not in declared  # not the whole section (it holds the model list)
    assert keys == {f.name for f in dataclasses.fields(dg.DaggerConfig)} - {"models"}
