"""Observations, actions and a few simple driving policies for the bridge.

A policy is any callable ``policy(obs) -> action``:

- ``obs`` is an :class:`Observation`: a read-only mapping with the SCR sensor names
  (``obs["track"]`` is a (19,) array, ``obs["speedX"]`` a float, ...; see
  :data:`pernn.torcs.scr.SENSORS`), plus ``time``, ``laps``, ``x``, ``y``, ``yaw``; ``obs.array``
  is the whole value vector (the 79 SCR CSV columns first) and ``obs.expert`` the hosted
  expert's action when the episode runs one;
- ``action`` is an :class:`Action`, a mapping with its field names, or a sequence
  ``[steer, accel, brake(, gear, clutch, meta)]``. ``gear=None`` lets the robot shift.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from pernn.torcs import scr

STEER_LOCK_RAD = 0.366519
"""Steering lock used to normalise steering angles (21 deg, as SCR clients and the authors)."""

_EXTRAS = {"time": 79, "laps": 80, "x": 81, "y": 82, "yaw": 83}
_SLICES: dict[str, tuple[int, int]] = {**scr.SENSORS, **{k: (i, 1) for k, i in _EXTRAS.items()}}


@dataclass(frozen=True, slots=True)
class Action:
    steer: float = 0.0  # [-1, 1], + = left, in units of the steering lock
    accel: float = 0.0  # [0, 1]
    brake: float = 0.0  # [0, 1]
    gear: int | None = None  # -1 .. 6; None = automatic (the robot shifts on engine speed)
    clutch: float = 0.0  # [0, 1]
    meta: int = 0  # 0 drive, 1 restart (SCR), 2 stop: ends the episode


STOP = Action(brake=1.0, meta=2)


def as_action(x: Any) -> Action:
    """Coerce what a policy returned into an :class:`Action`."""
    if isinstance(x, Action):
        return x
    if isinstance(x, Mapping):
        return Action(**{k: x[k] for k in x})
    vals = list(x) if isinstance(x, Sequence) else np.asarray(x, np.float64).ravel().tolist()
    if not 1 <= len(vals) <= 6:
        raise ValueError(
            f"an action sequence is [steer, accel, brake(, gear, clutch, meta)]: {x!r}"
        )
    vals += [0.0] * (3 - len(vals))
    steer, accel, brake = vals[:3]
    gear = None if len(vals) < 4 or vals[3] is None else int(vals[3])
    clutch = float(vals[4]) if len(vals) > 4 else 0.0
    meta = int(vals[5]) if len(vals) > 5 else 0
    return Action(float(steer), float(accel), float(brake), gear, clutch, meta)


class Observation(Mapping[str, Any]):
    """One tick's sensors, as a mapping over the SCR names (cheap: no copies)."""

    __slots__ = ("_v",)

    def __init__(self, values: NDArray[np.float64]) -> None:
        self._v = values

    @property
    def array(self) -> NDArray[np.float64]:
        return self._v

    @property
    def expert(self) -> Action | None:
        """The hosted expert's action at this tick (None without an expert)."""
        v = self._v
        if math.isnan(v[78]):
            return None
        return Action(float(v[78]), float(v[74]), float(v[75]), int(v[77]), float(v[76]))

    def __getitem__(self, key: str) -> Any:
        i, n = _SLICES[key]
        return float(self._v[i]) if n == 1 else self._v[i : i + n]

    def __iter__(self) -> Iterator[str]:
        return iter(_SLICES)

    def __len__(self) -> int:
        return len(_SLICES)

    def __repr__(self) -> str:
        v = self._v
        return (
            f"Observation(t={v[79]:.2f}, distRaced={v[4]:.1f}, trackPos={v[68]:.3f}, "
            f"angle={v[0]:.3f}, speedX={v[46]:.1f})"
        )


class Policy(Protocol):
    def __call__(self, obs: Observation) -> Any: ...


def speed_control(speed_x: float, target_kmh: float, gain: float = 0.1) -> tuple[float, float]:
    """(accel, brake) of a proportional speed controller."""
    err = target_kmh - speed_x
    if err >= 0:
        return min(1.0, gain * err), 0.0
    return 0.0, min(1.0, -gain * err / 2.0)


@dataclass(frozen=True)
class CentreLine:
    """Follow the centre line at a target speed (a P-controller on angle and trackPos)."""

    target_kmh: float = 80.0
    k_pos: float = 0.5

    def __call__(self, obs: Observation) -> Action:
        v = obs.array
        steer = (v[0] - self.k_pos * v[68]) / STEER_LOCK_RAD
        accel, brake = speed_control(v[46], self.target_kmh)
        return Action(max(-1.0, min(1.0, steer)), accel, brake)


@dataclass(frozen=True)
class SteerHard:
    """Drive off the road: full lock to one side (+1 left, -1 right) once rolling."""

    direction: float = 1.0
    accel: float = 0.6
    after_m: float = 20.0

    def __call__(self, obs: Observation) -> Action:
        v = obs.array
        steer = self.direction if v[4] > self.after_m else 0.0
        return Action(steer, self.accel, 0.0)


@dataclass(frozen=True)
class Hold:
    """Stand still on the brakes (sensor checks at the grid position)."""

    def __call__(self, obs: Observation) -> Action:
        return Action(0.0, 0.0, 1.0, gear=0)
