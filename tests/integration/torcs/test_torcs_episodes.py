"""Episodes in the real simulator: how they end, the expert's log, the Gym environment."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pernn.torcs import scr
from pernn.torcs.bridge import Status
from pernn.torcs.env import TorcsEnv
from pernn.torcs.episode import BridgeEpisode, run_episode, run_expert
from pernn.torcs.policies import STOP, Action, CentreLine, SteerHard
from pernn.torcs.tracks import get_track, track_geometry

pytestmark = pytest.mark.torcs


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_steering_hard_off_the_road_ends_with_left_track(torcs_cfg, direction):
    ep = run_episode("aalborg", SteerHard(direction, after_m=20.0), cfg=torcs_cfg)
    assert ep.status is Status.LEFT_TRACK and ep.status_label == "left track"
    assert "|trackPos|" in ep.reason
    last = ep.values[-1]
    assert np.sign(last[68]) == np.sign(direction)  # + = left of the centre line
    assert abs(last[68]) > 1.0
    # from the centre line of a 10 m straight, full lock from 20 m: off within a few car lengths
    assert 22.0 < ep.distance_m < 50.0
    assert ep.values[:, 78].max() == pytest.approx(max(direction, 0.0))  # logged steer applied


def test_expert_drives_two_laps_and_logs_the_scr_csv(torcs_cfg, tmp_path):
    csv = tmp_path / "mixed-1.csv"
    ep = run_expert("mixed-1", "empty", 0, log_csv=csv, cfg=torcs_cfg)
    assert ep.status is Status.FINISHED and ep.laps == 2 and ep.offtrack_ticks == 0
    assert ep.ticks_per_s > 5000
    text = csv.read_text()
    assert text.splitlines()[0] == scr.HEADER  # the robot writes the authors' exact header
    df = scr.read_csv(csv)
    assert len(df) == ep.ticks
    length = track_geometry(get_track("mixed-1", torcs_cfg.system.data_dir).xml).total_length
    assert df[scr.DIST_RACED].iloc[-1] == pytest.approx(2 * length + 100, abs=30)
    assert (df[scr.CUR_LAP_TIME].iloc[:40] < 0).all()  # cars are held before the start
    assert df[scr.STEER].between(-1, 1).all() and df[scr.ACCEL].between(0, 1).all()
    assert df[scr.STEER].std() > 0.01  # the expert steers
    assert (df[scr.TRACK] >= 0).all().all()  # never off the track
    # the Python writer reproduces the robot's file byte for byte
    assert scr.write_csv(df, tmp_path / "again.csv").read_text() == text


def test_stop_and_limits(torcs_cfg):
    centre = CentreLine(60)
    ticks = []

    def stop_after_100(obs):
        ticks.append(obs["time"])
        return STOP if len(ticks) > 100 else centre(obs)

    ep = run_episode("g-track-1", stop_after_100, cfg=torcs_cfg)
    assert ep.status is Status.STOPPED and ep.ticks == 101
    ep = run_episode("g-track-1", centre, max_time=3.0, cfg=torcs_cfg)
    assert ep.status is Status.MAX_TIME and 3.0 <= ep.time_s < 3.1
    ep = run_episode("g-track-1", centre, max_distance=250.0, cfg=torcs_cfg)
    assert ep.status is Status.MAX_DISTANCE and 250.0 <= ep.distance_m < 252.0
    ep = run_episode("g-track-1", lambda obs: Action(brake=1.0), cfg=torcs_cfg)
    assert ep.status is Status.STUCK and ep.time_s == pytest.approx(20.0, abs=1.0)


def test_expert_labels_while_the_policy_drives(torcs_cfg):
    with BridgeEpisode("e-track-3", max_distance=300, expert=True, cfg=torcs_cfg) as ep:
        obs = ep.start()
        experts = []
        while obs is not None:
            experts.append(obs.expert)
            obs = ep.act(Action(steer=0.0, accel=0.4))
    log = ep.log
    assert log is not None and log.status is Status.MAX_DISTANCE
    assert all(e is not None for e in experts)
    # the logged label is the expert's, the car got the policy's action
    np.testing.assert_allclose(log.values[:, 78], [e.steer for e in experts])
    np.testing.assert_allclose(log.values[:, 88], 0.0)  # applied steer
    # applied accel as the simulator left it: it cuts the throttle to 0.1 while shifting
    accel = log.values[:, 84]
    assert np.isin(np.round(accel, 6), [0.1, 0.4]).all() and np.mean(np.isclose(accel, 0.4)) > 0.9


@pytest.mark.filterwarnings("ignore:.*Box observation space:UserWarning")
def test_gym_environment(torcs_cfg):
    env = TorcsEnv("g-track-1", max_distance=200, cfg=torcs_cfg)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        obs, info = env.reset(seed=3)
        assert obs["track"].shape == (19,) and env.observation_space.contains(obs)
        total, steps = 0.0, 0
        while True:
            steer = (obs["angle"][0] - 0.5 * obs["trackPos"][0]) / 0.3665
            obs, reward, terminated, truncated, info = env.step(
                np.array([np.clip(steer, -1, 1), 0.5, 0.0], np.float32)
            )
            total += reward
            steps += 1
            if terminated or truncated:
                break
        assert truncated and not terminated and info["status"] == "max distance"
        assert total == pytest.approx(200.0, abs=2.0)  # reward = metres of progress
        obs, _ = env.reset(seed=4)
        for _ in range(400):
            obs, _, terminated, truncated, info = env.step(Action(steer=1.0, accel=0.6))
            if terminated or truncated:
                break
        assert terminated and info["status"] == "left track"
    finally:
        env.close()
