"""The bridge protocol: Python mirrors torcs/robot/protocol.h; datagram parsing; actions."""

import re
import socket
from pathlib import Path

import numpy as np
import pytest

from pernn.torcs import bridge, scr
from pernn.torcs.bridge import (
    ACTION,
    OBS_HEADER,
    BridgeSocket,
    RobotSettings,
    SimulatorFailedError,
)
from pernn.torcs.policies import STOP, Action, Observation, as_action

ROBOT = Path(__file__).resolve().parents[3] / "torcs" / "robot"


def header_enum(text: str) -> dict[str, int]:
    return {m[1]: int(m[2]) for m in re.finditer(r"\b([A-Z][A-Z_]+)\s*=\s*(\d+)", text)}


def test_python_mirrors_protocol_h():
    c = header_enum((ROBOT / "protocol.h").read_text())
    assert c["PNB_N_VALUES"] == bridge.N_VALUES
    assert c["PNB_N_CSV"] == scr.N_COLUMNS
    assert c["V_TIME"] == bridge.V_TIME and c["V_PREV_APPLIED"] == bridge.V_PREV_APPLIED
    sensor_names = {
        "angle": "V_ANGLE",
        "distRaced": "V_DIST_RACED",
        "opponents": "V_OPPONENTS",
        "racePos": "V_RACE_POS",
        "track": "V_TRACK",
        "trackPos": "V_TRACK_POS",
        "wheelSpinVel": "V_WHEEL_SPIN",
        "z": "V_Z",
    }
    for name, const in sensor_names.items():
        assert scr.SENSORS[name][0] == c[const], name
    assert scr.ACTIONS["steer"] == c["V_STEER"] and scr.ACTIONS["accel"] == c["V_ACCEL"]
    statuses = {k: v for k, v in c.items() if k.startswith("ST_")}
    for name, code in statuses.items():
        assert bridge.Status[name[3:]] == code
    defines = re.findall(r"#define\s+(\w+)\s+(\d+)", (ROBOT / "protocol.h").read_text())
    assert int(dict(defines)["GEAR_AUTO"]) == bridge.GEAR_AUTO
    assert (c["META_RESTART"], c["META_STOP"]) == (bridge.META_RESTART, bridge.META_STOP)
    # packed sizes: 4 + 3 * 4 header bytes, then doubles
    assert OBS_HEADER.size == 16 and ACTION.size == 16 + 4 * 8


def test_settings_keys_are_the_ones_the_robot_parses(tmp_path):
    accepted = set(re.findall(r'key == "(\w+)"', (ROBOT / "config.cpp").read_text()))
    s = RobotSettings(
        summary=tmp_path / "s.txt",
        port=4000,
        host=bridge.HostedExpert(tmp_path / "b.so", "berniw", 3),
        log_csv=tmp_path / "l.csv",
        max_distance_m=100.0,
    )
    keys = {line.split("=")[0].strip() for line in s.text().splitlines()}
    assert keys <= accepted
    assert "track_angles = -90 -80" in s.text() and "max_distance = 100" in s.text()


def fake_robot_send(port: int, payload: bytes) -> socket.socket:
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.connect(("127.0.0.1", port))
    out.send(payload)
    return out


def test_socket_receives_observations_and_replies():
    values = np.arange(bridge.N_VALUES, dtype="<f8")
    with BridgeSocket() as sock:
        robot = fake_robot_send(sock.port, b"junk")  # foreign datagrams are dropped
        robot.send(OBS_HEADER.pack(b"PNB1", 7, 0, 0) + values.tobytes())
        msg = sock.receive(2.0)
        assert msg is not None and (msg.seq, msg.event, msg.status) == (7, 0, 0)
        np.testing.assert_array_equal(msg.values, values)
        sock.send(7, 0.25, 0.5, 0.0, 0.0, bridge.GEAR_AUTO, 0)
        reply = robot.recv(1024)
        magic, seq, meta, gear, steer, accel, brake, clutch = ACTION.unpack(reply)
        assert (magic, seq, meta, gear) == (b"PNA1", 7, 0, bridge.GEAR_AUTO)
        assert (steer, accel, brake, clutch) == (0.25, 0.5, 0.0, 0.0)
        assert sock.receive(0.05) is None  # silence
        robot.send(OBS_HEADER.pack(b"PNB1", 8, 0, 0) + values[:-4].tobytes())
        with pytest.raises(SimulatorFailedError, match="protocol mismatch"):
            sock.receive(2.0)
        robot.close()


def test_as_action_accepts_the_documented_forms():
    assert as_action(Action(0.1)) == Action(0.1)
    assert as_action({"steer": -0.2, "accel": 1.0}) == Action(-0.2, 1.0)
    assert as_action([0.3, 0.4, 0.1]) == Action(0.3, 0.4, 0.1, None)
    assert as_action(np.array([0.3, 0.4])) == Action(0.3, 0.4, 0.0)
    assert as_action([0, 1, 0, 2, 0.5, 2]) == Action(0.0, 1.0, 0.0, 2, 0.5, 2)
    assert STOP.meta == 2
    with pytest.raises(ValueError, match="steer, accel, brake"):
        as_action([0.0] * 7)


def test_observation_is_a_mapping_over_scr_names():
    v = np.arange(bridge.N_VALUES, dtype=float)
    obs = Observation(v)
    assert obs["angle"] == 0.0 and obs["trackPos"] == 68.0 and obs["time"] == 79.0
    assert obs["track"].shape == (19,) and obs["track"][0] == 49.0
    assert obs["opponents"].shape == (36,)
    assert set(scr.SENSORS) <= set(obs)
    assert obs.expert == Action(78.0, 74.0, 75.0, 77, 76.0)
    v[78] = np.nan
    assert obs.expert is None
