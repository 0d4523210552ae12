"""A trained tiny model drives a real track in real TORCS through the shared harness; the
steering the car received is exactly the network's output on the observed sensors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tests.unit.steering.conftest import ingest_fixtures

from pernn.config import load_params
from pernn.nn.registry import build_model
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering.config import MetricsConfig, SplitConfig
from pernn.steering.control import Driver, SpeedController
from pernn.steering.data import problem_spec, target_std, to_split
from pernn.steering.features import split_tables
from pernn.steering.live import Harness, LiveJob, run_jobs
from pernn.steering.policy import NetSteer, export
from pernn.steering.stages import resolve_physics
from pernn.torcs.bridge import V_PREV_APPLIED
from pernn.torcs.config import SCR_TRACK_ANGLES_DEG
from pernn.torcs.episode import run_episode
from pernn.train.loop import PhaseConfig, TrainConfig, fit
from pernn.train.losses import LossTermConfig

pytestmark = [pytest.mark.torcs, pytest.mark.slow]

PARAMS = load_params()


@pytest.fixture(scope="module")
def trained():
    """PERNN trained for a few epochs on the real fixture slices (360 ticks)."""
    table, _ = ingest_fixtures()
    split_cfg: SplitConfig = scfg.load("split_steering", SplitConfig, PARAMS)
    cfg = SplitConfig(
        features=split_cfg.features,
        test_categories=(),
        test_tracks=(),
        val_tracks=("g-track-1",),
        train_sets={"small": "all"},
    )
    tables, rep = split_tables(table, cfg, SCR_TRACK_ANGLES_DEG)
    physics, _ = resolve_physics(PARAMS)
    feats = rep["features"]
    train = to_split(tables["train"], feats, physics)
    val = to_split(tables["val"], feats, physics)
    entry = scfg.load_models(PARAMS)["pernn"]
    problem = problem_spec(train)
    torch.manual_seed(0)
    model = build_model(entry.net, problem, physics)
    mae = LossTermConfig(kind="mae")
    phases = (
        PhaseConfig("perception", 3, {"theta": mae, "lookahead": mae}, ("encoder", "heads")),
        PhaseConfig("end_to_end", 3, {"steer": 1.0}),
    )
    fit(model, train.tensors, val.tensors, TrainConfig(phases, batch_size=64),
        target_std(problem), seed=0, output="steer")  # fmt: skip
    return model.eval(), feats


def test_a_trained_model_drives_and_the_car_gets_its_output(trained, torcs_cfg):
    model, feats = trained
    twin = export(model)
    ctl = scfg.load("evaluate_steering", scfg.EvaluateConfig, PARAMS).controller
    driver = Driver(NetSteer(twin, feats), SpeedController(ctl, SCR_TRACK_ANGLES_DEG))
    ep = run_episode("g-track-1", driver, "empty", max_distance=150, expert=True, cfg=torcs_cfg)
    assert ep.status.label in ("max distance", "left track")
    assert ep.ticks > 100 and ep.distance_m <= 152.0
    v = ep.values
    idx = [sc.INDEX[f] for f in feats]
    with torch.inference_mode():
        want = model({"x": torch.from_numpy(v[:, idx].astype(np.float32))})["steer"]
    applied = v[:, V_PREV_APPLIED + 4]
    # the last observation's command is never applied: the race ended at that tick
    want = np.clip(want.numpy().ravel(), -1, 1)
    np.testing.assert_allclose(applied[:-1], want[:-1], atol=1e-5)
    assert np.isfinite(v[:, sc.INDEX["steer"]]).all()  # the hosted expert labels every tick


def test_live_jobs_in_worker_processes_give_per_episode_metrics(trained, torcs_cfg):
    model, feats = trained
    twin = export(model)
    p = PARAMS
    cfg = scfg.load("evaluate_steering", scfg.EvaluateConfig, p)
    import dataclasses

    cfg = dataclasses.replace(cfg, max_distance_m=120.0, workers=2)
    # 0.366519 rad: car1-trb1's steer lock, 21 deg (car1-trb1.xml)
    h = Harness(cfg, torcs_cfg, MetricsConfig(), 0.05, 0.366519, SCR_TRACK_ANGLES_DEG)
    jobs = [LiveJob("pernn", 0, "g-track-1", s) for s in ("empty", "traffic")]
    episodes, traces, speed = run_jobs(jobs, lambda j: NetSteer(twin, feats), h, progress=False)
    assert list(episodes["scenario"]) == ["empty", "traffic"]
    assert (episodes["distance_m"] <= 122.0).all() and (episodes["distance_m"] > 0).all()
    traffic = episodes.iloc[1]
    assert traffic["drivers"].count("berniw") >= 2  # the traffic scenario has opponents
    for (_, row), (_, tr) in zip(episodes.iterrows(), traces.groupby("scenario", sort=False),
                                 strict=True):  # fmt: skip
        assert len(tr) == row["ticks"]
        assert np.isfinite(tr["theta"]).all() and np.isfinite(tr["lookahead"]).all()
        assert row["jerk_rad_s3"] > 0 and 0 <= row["entropy"] <= 1
        assert row["tick_s"] == pytest.approx(0.021, abs=0.0015)  # TORCS' 20/22 ms ticks
    assert speed["ticks"] == int(episodes["ticks"].sum())


def test_the_live_evaluation_through_the_scr_protocol_is_the_same_evaluation(trained, torcs_cfg):
    """The harness with the driver as an SCR client (issue: the SCR protocol): the same
    episodes, metrics and per-tick traces (the hosted expert's labels included) as through the
    binary bridge."""
    import dataclasses

    model, feats = trained
    twin = export(model)
    cfg = scfg.load("evaluate_steering", scfg.EvaluateConfig, PARAMS)
    cfg = dataclasses.replace(cfg, max_distance_m=300.0, workers=2)
    out = {}
    for protocol in ("binary", "scr"):
        h = Harness(
            cfg, torcs_cfg, MetricsConfig(), 0.05, 0.366519, SCR_TRACK_ANGLES_DEG, protocol
        )
        jobs = [LiveJob("pernn", 0, "g-track-1", s) for s in ("empty", "traffic")]
        out[protocol] = run_jobs(jobs, lambda j: NetSteer(twin, feats), h, progress=False)
    (eb, tb, _), (es, ts, _) = out["binary"], out["scr"]
    timing = ["wall_s"]
    assert eb.drop(columns=timing).equals(es.drop(columns=timing))
    assert tb.equals(ts)
    assert np.isfinite(ts["expert_steer"]).all()  # the expert labels came through SCR too
    assert eb["ticks"].min() > 100
