"""The shared speed controller and gear logic, and the driver wrapper that clips steering."""

from __future__ import annotations

import numpy as np
import pytest

from pernn.steering import columns as sc
from pernn.steering.config import ControllerConfig
from pernn.steering.control import Driver, SpeedController, expert_steer, finder_indices
from pernn.torcs.config import SCR_TRACK_ANGLES_DEG
from pernn.torcs.policies import Observation


def row(speed: float, front: float, side: float = 5.0) -> np.ndarray:
    v = np.zeros(89)
    v[sc.INDEX["track_1"] : sc.INDEX["track_1"] + 19] = side
    v[sc.INDEX["track_10"]] = front
    v[sc.INDEX["speedX"]] = speed
    v[78] = np.nan  # no hosted expert
    return v


def test_target_speed_from_the_front_finders():
    c = SpeedController(ControllerConfig(), SCR_TRACK_ANGLES_DEG)
    assert finder_indices(SCR_TRACK_ANGLES_DEG, (-10, 0, 10)) == [57, 58, 59]
    assert c.target_kmh(row(0, 80.0)) == 80.0  # 1 km/h per metre
    assert c.target_kmh(row(0, 10.0)) == 40.0  # at least min_kmh
    assert c.target_kmh(row(0, 200.0)) == 130.0  # at most max_kmh
    assert c.target_kmh(row(0, 20.0, side=70.0)) == 70.0  # the longest of the three


def test_pi_control_accelerates_below_and_brakes_above_target():
    cfg = ControllerConfig(kp=0.1, ki=0.0)
    c = SpeedController(cfg, SCR_TRACK_ANGLES_DEG)
    accel, brake, _ = c(row(70.0, 80.0))
    assert (accel, brake) == (pytest.approx(1.0), 0.0)  # 10 km/h slow: 0.1 * 10
    accel, brake, _ = c(row(85.0, 80.0))
    assert (accel, brake) == (0.0, pytest.approx(0.5))
    ci = SpeedController(
        ControllerConfig(kp=0.0, ki=1.0, integral_limit=0.3), SCR_TRACK_ANGLES_DEG
    )
    for _ in range(100):
        accel, _, _ = ci(row(70.0, 80.0))
    assert accel == pytest.approx(0.3)  # anti-windup: the integral is clamped


def test_gears_shift_up_on_thresholds_and_down_with_hysteresis():
    c = SpeedController(ControllerConfig(), SCR_TRACK_ANGLES_DEG)
    assert [c.gear(s) for s in (10, 55, 85, 120, 150, 175)] == [1, 2, 3, 4, 5, 6]
    assert c.gear(165) == 6  # 170 - 10 margin: stays in 6th
    assert c.gear(159) == 5 and c.gear(75) == 3 and c.gear(0) == 1
    c.reset()
    assert c.gear(100) == 3


def test_driver_clips_the_command_and_shares_the_controller():
    c = SpeedController(ControllerConfig(), SCR_TRACK_ANGLES_DEG)
    d = Driver(lambda obs: 3.0, c)
    a = d(Observation(row(30.0, 100.0)))
    assert a.steer == 1.0 and a.accel > 0 and a.brake == 0.0 and a.gear == 1
    assert Driver(lambda obs: -7.0, c)(Observation(row(30.0, 100.0))).steer == -1.0
    v = row(30.0, 100.0)
    v[78], v[74], v[75], v[77], v[76] = -0.25, 1.0, 0.0, 3, 0.0
    assert expert_steer(Observation(v)) == -0.25
    assert expert_steer(Observation(row(30.0, 100.0))) == 0.0
