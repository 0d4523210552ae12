"""The SCR text protocol, client side (pernn.torcs.scrproto): messages in, actions out. The
server side is tested against real TORCS in tests/integration/torcs/test_torcs_scr.py."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from pernn.torcs import scr
from pernn.torcs.bridge import N_VALUES, V_TIME
from pernn.torcs.scrproto import (
    EXTRAS,
    N_EXTRAS,
    format_action,
    format_init,
    parse_message,
    read_sensors,
    values_from_message,
)

ROBOT = Path(__file__).resolve().parents[3] / "torcs" / "robot"


def message(values: np.ndarray, *, extras: bool = False, end: int | None = None) -> str:
    """A sensor message in the server's layout (scrserver.cpp), NUL-terminated."""
    groups = {name: values[i : i + n] for name, (i, n) in scr.SENSORS.items()}
    order = ["angle", "curLapTime", "damage", "distFromStart", "distRaced"]
    text = "".join(f"({k} {' '.join(repr(float(x)) for x in groups[k])})" for k in order)
    text += "(focus -1 -1 -1 -1 -1)"
    for k in [k for k in scr.SENSORS if k not in order]:
        text += f"({k} {' '.join(repr(float(x)) for x in groups[k])})"
    if extras:
        text += f"({EXTRAS} {' '.join(repr(float(x)) for x in values[scr.N_SENSORS :])})"
    if end is not None:
        text += f"(pernnEnd {end})"
    return text + "\x00"


def test_a_message_reads_back_to_the_same_doubles():
    rng = np.random.default_rng(0)
    v = rng.normal(size=N_VALUES) * 1e3
    v[V_TIME + 5] = math.nan  # the first tick has no previous action
    got, focus, end = read_sensors(message(v, extras=True))
    np.testing.assert_array_equal(got, v)  # sensors, then the extras (labels, time, ...)
    assert focus == [-1.0] * 5 and end is None
    plain, _, _ = read_sensors(message(v))
    np.testing.assert_array_equal(plain[: scr.N_SENSORS], v[: scr.N_SENSORS])
    assert np.isnan(plain[scr.N_SENSORS :]).all()  # no extras unless asked for
    assert read_sensors(message(v, extras=True, end=4))[2] == 4


def test_bad_sensor_messages_say_what_is_wrong():
    v = np.zeros(N_VALUES)
    with pytest.raises(ValueError, match="name value"):
        parse_message("***what***")
    with pytest.raises(ValueError, match=r"\(angle 0\.1x\) has a value that is not a number"):
        parse_message("(angle 0.1x)(gear 1)")
    text = message(v).replace("(trackPos 0.0)", "")
    with pytest.raises(ValueError, match="trackPos needs 1 value"):
        values_from_message(parse_message(text))
    text = message(v).replace("(z 0.0)", "(z)")
    with pytest.raises(ValueError, match="z needs 1 value.*got 0"):
        values_from_message(parse_message(text))


def test_init_and_action_strings():
    angles = [-90.0 + 10 * i for i in range(19)]
    assert format_init(angles) == "SCR(init " + " ".join(repr(a) for a in angles) + ")"
    assert format_init(angles, extras=True).endswith(")(pernn 1)")
    with pytest.raises(ValueError, match="19 finder angles"):
        format_init(angles[:5])
    text = format_action(np.float64(0.1), 1.0, 0.0, 0.25, 100, 0)
    assert text == "(accel 1.0)(brake 0.0)(clutch 0.25)(gear 100)(steer 0.1)(focus 360.0)(meta 0)"
    groups = parse_message(text)
    assert groups["steer"] == [0.1] and groups["gear"] == [100.0]
    x = 1 / 3
    assert float(parse_message(format_action(x, 0, 0, 0, 1, 0))["steer"][0]) == x  # exact
    with pytest.raises(ValueError, match="steer is not finite"):
        format_action(math.nan, 0, 0, 0, 1, 0)


def test_the_server_sends_the_groups_the_client_expects():
    """scrserver.cpp writes every SCR sensor the client reads, in the documented order."""
    src = (ROBOT / "scrserver.cpp").read_text()
    body = src[src.index("std::string scrSensorMessage") :]
    body = body[: body.index("return s;")]
    sent = re.findall(r'append(?:Group|Int)\(s, "(\w+)"', body)
    assert set(sent) == {*scr.SENSORS, "focus", EXTRAS}
    doc = (ROBOT / "scrserver.h").read_text()
    doc = doc[doc.index('server -> client  "(angle') : doc.index('client -> server  "(accel')]
    documented = re.findall(r"\((\w+) (?:\.\.|f1|o1|t1|w1)", doc)
    assert [n for n in sent if n != EXTRAS] == documented
    assert "PNB_N_VALUES - V_ACCEL" in body and N_EXTRAS == N_VALUES - scr.N_SENSORS
