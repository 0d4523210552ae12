"""The SCR championship's text protocol over UDP, client side (the server is the bridge robot in
SCR mode, ``torcs/robot/scrserver.h``; ``pernn torcs serve`` starts it for any SCR client).

The exchange (SCR manual, Loiacono et al., arXiv:1304.1672):

- client -> server ``SCR(init a1 ... a19)``: the client's 19 range-finder angles (degrees,
  + = right); the server answers ``***identified***``;
- every 20 ms robot tick, server -> client: ``(angle 0.0012)(curLapTime 3.1)...(z 0.34)``, the
  sensors of :data:`pernn.torcs.scr.SENSORS` plus ``focus`` (5 range finders around the
  requested focus angle, -1 when not given); client -> server:
  ``(accel 1)(brake 0)(clutch 0)(gear 1)(steer 0.1)(focus 0)(meta 0)``;
- at the end, server -> client ``***shutdown***`` (race over) or ``***restart***`` (after the
  client's ``meta 1``).

Our own policies can drive through this path too (:class:`ScrClientSocket`, used by
``BridgeEpisode(protocol="scr")``). They ask for ``(pernn 1)`` extras at init: the values the
binary bridge carries beyond the SCR sensors (a hosted expert's action, race time, laps, x, y,
yaw and the action applied at the previous tick) and, before ``***shutdown***``, the final
state with ``(pernnEnd status)`` as the binary end message has it. They use two extensions of
the action: ``gear 100`` lets the robot shift and ``meta 2`` stops the episode. Numbers travel
in their shortest round-trip form, so both paths give the policy the same doubles and the car
the same commands: the same trajectory.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from pernn.errors import SimulatorError
from pernn.torcs import scr
from pernn.torcs.bridge import (
    EVENT_END,
    EVENT_OBS,
    N_VALUES,
    Message,
    SimulatorFailedError,
)

log = logging.getLogger(__name__)

IDENTIFIED = "***identified***"
SHUTDOWN = "***shutdown***"
RESTART = "***restart***"
EXTRAS = "pernnExtras"
END = "pernnEnd"
N_EXTRAS = N_VALUES - scr.N_SENSORS  # the action columns (expert labels), then the bridge's
FOCUS = "focus"
DATAGRAM = 1 << 16


def format_init(angles_deg: Sequence[float], *, extras: bool = False, sid: str = "SCR") -> str:
    """The identification: ``SCR(init a1 ... a19)``, plus ``(pernn 1)`` for the extras."""
    if len(angles_deg) != scr.N_TRACK:
        raise ValueError(f"SCR init needs {scr.N_TRACK} finder angles, got {len(angles_deg)}")
    text = f"{sid}(init {' '.join(repr(float(a)) for a in angles_deg)})"
    return text + ("(pernn 1)" if extras else "")


def parse_message(text: str) -> dict[str, list[float]]:
    """``(name v ...)(name v ...)`` -> {name: [v, ...]} (a trailing NUL is ignored).

    Raises ValueError naming the group that is not ``(name numbers...)``."""
    body = text.rstrip("\x00").strip()
    if not body.startswith("(") or not body.endswith(")"):
        raise ValueError(f"an SCR message is (name value ...) groups: {body[:60]!r}")
    out: dict[str, list[float]] = {}
    for group in body[1:-1].split(")("):
        name, *vals = group.split(" ")
        try:
            out[name] = [float(v) for v in vals if v]
        except ValueError:
            raise ValueError(
                f"SCR group ({group[:60]}) has a value that is not a number"
            ) from None
    return out


def values_from_message(groups: dict[str, list[float]]) -> tuple[NDArray[np.float64], list[float]]:
    """The bridge's value vector (:data:`pernn.torcs.bridge.N_VALUES`, NaN where the SCR
    message has nothing: everything after the sensors unless the extras were asked for) and
    the 5 focus readings."""
    v = np.full(N_VALUES, np.nan)
    for name, (i, n) in scr.SENSORS.items():
        got = groups.get(name)
        if got is None or len(got) != n:
            raise ValueError(
                f"SCR sensor message: {name} needs {n} value(s), got "
                f"{'none' if got is None else len(got)}"
            )
        v[i : i + n] = got
    extras = groups.get(EXTRAS)
    if extras is not None:
        if len(extras) != N_EXTRAS:
            raise ValueError(f"{EXTRAS} needs {N_EXTRAS} values, got {len(extras)}")
        v[scr.N_SENSORS :] = extras
    return v, list(groups.get(FOCUS, [-1.0] * 5))


def read_sensors(text: str) -> tuple[NDArray[np.float64], list[float], int | None]:
    """A sensor message -> (value vector, focus readings, the end status or None).

    Its cost is Python's ``float()`` of about 100 numbers (about 50 us a message here, see
    benchmarks/torcs_throughput.py --cost): the price of a text protocol."""
    groups = parse_message(text)
    values, focus = values_from_message(groups)
    end = groups.get(END)
    return values, focus, None if end is None else int(end[0])


def format_action(
    steer: float,
    accel: float,
    brake: float,
    clutch: float,
    gear: int,
    meta: int,
    focus: float = 360.0,
) -> str:
    """An action in SCR's order; floats in shortest round-trip form (``repr``)."""
    for name, x in (("steer", steer), ("accel", accel), ("brake", brake), ("clutch", clutch)):
        if not math.isfinite(x):
            raise ValueError(f"SCR action {name} is not finite: {x}")
    steer, accel, brake, clutch = float(steer), float(accel), float(brake), float(clutch)
    focus = float(focus)
    return (
        f"(accel {accel!r})(brake {brake!r})(clutch {clutch!r})(gear {int(gear)})"
        f"(steer {steer!r})(focus {focus!r})(meta {int(meta)})"
    )


class ScrClientSocket:
    """An SCR client on 127.0.0.1, with the bridge socket's interface (``receive`` / ``send``),
    so that :class:`pernn.torcs.episode.BridgeEpisode` runs a policy through the SCR path.

    ``receive`` turns the sensor message into a :class:`~pernn.torcs.bridge.Message` (seq = the
    tick count; ``***shutdown***`` and ``***restart***`` become an end event whose status the
    robot's summary gives)."""

    def __init__(self, port: int, angles_deg: Sequence[float], *, extras: bool = True) -> None:
        self.port = port
        self.server = ("127.0.0.1", port)
        self.init = format_init(angles_deg, extras=extras).encode()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.identified = False
        self.seq = 0
        self.focus: list[float] = [-1.0] * 5
        self._last: NDArray[np.float64] = np.full(N_VALUES, np.nan)

    def identify(self, timeout: float, alive: Callable[[], bool] | None = None) -> None:
        """Send the init every 0.1 s until the server answers; SimulatorError after
        ``timeout`` s (or as soon as ``alive()`` says the simulator is gone)."""
        end = time.monotonic() + timeout
        self.sock.settimeout(0.1)
        while time.monotonic() < end:
            if alive is not None and not alive():
                raise SimulatorError("the simulator ended before its SCR server answered")
            try:
                self.sock.sendto(self.init, self.server)
                data, _ = self.sock.recvfrom(DATAGRAM)
            except (TimeoutError, ConnectionRefusedError):
                continue
            if data.rstrip(b"\x00").decode("ascii", "replace") == IDENTIFIED:
                self.identified = True
                return
        raise SimulatorError(f"no SCR server answered on 127.0.0.1:{self.port} in {timeout:g} s")

    def receive(self, timeout: float) -> Message | None:
        """The next tick's sensors (or the end), None after ``timeout`` s of silence."""
        self.sock.settimeout(timeout)
        while True:
            try:
                data, addr = self.sock.recvfrom(DATAGRAM)
            except TimeoutError:
                return None
            if addr != self.server:
                log.warning("dropped a datagram from %s (not the SCR server)", addr)
                continue
            text = data.rstrip(b"\x00").decode("ascii", "replace")
            if text == IDENTIFIED:  # the answer to a repeated init
                continue
            if text in (SHUTDOWN, RESTART):  # (after the final state, when it came)
                return Message(self.seq + 1, EVENT_END, -1, self._last)
            try:
                values, self.focus, end = read_sensors(text)
            except ValueError as exc:
                raise SimulatorFailedError(f"bad SCR sensor message: {exc}") from None
            if end is not None:
                self._last = values
                return Message(self.seq + 1, EVENT_END, end, values)
            self.seq += 1
            self._last = values
            return Message(self.seq, EVENT_OBS, 0, values)

    def send(
        self,
        seq: int,
        steer: float,
        accel: float,
        brake: float,
        clutch: float,
        gear: int,
        meta: int,
    ) -> None:
        text = format_action(steer, accel, brake, clutch, gear, meta)
        self.sock.sendto(text.encode(), self.server)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ScrClientSocket:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now (the robot binds it next)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
