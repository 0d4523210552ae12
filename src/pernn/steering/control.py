"""The one speed controller and gear logic every driver shares, so that only steering differs.

Target speed ``v* = clip(kmh_per_m * front, min_kmh, max_kmh)`` with ``front`` the longest of
the range finders at ``front_finders_deg`` (the road visible ahead); a PI controller on
``speedX`` gives ``u = kp e + ki ∫e`` (``e = v* - speedX`` in km/h, the integral clamped for
anti-windup): ``u > 0`` is throttle, ``u < 0`` brake. Gears follow speed thresholds: up from
gear ``g`` above ``upshift_kmh[g - 1]``, down below that threshold minus the margin.

Steering functions (``obs -> command``) besides the trained policies: :func:`expert_steer` (the
hosted expert) and :class:`PursuitSteer` (pure pursuit on the heuristic look-ahead point, no
learning: a deterministic baseline and test policy).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pernn.steering import columns as sc
from pernn.steering.config import ControllerConfig
from pernn.steering.features import heuristic_labels
from pernn.steering.policy import PurePursuitNp
from pernn.torcs.policies import Action, Observation

_SPEED = sc.INDEX[sc.SPEED_X]
_TRACK0 = sc.INDEX["track_1"]


def finder_indices(angles_deg: tuple[float, ...], wanted_deg: tuple[float, ...]) -> list[int]:
    """Positions (in the SCR row) of the configured finders closest to ``wanted_deg``."""
    a = np.asarray(angles_deg, dtype=float)
    return sorted({_TRACK0 + int(np.argmin(np.abs(a - w))) for w in wanted_deg})


@dataclass
class SpeedController:
    """Throttle, brake and gear for one episode (stateful: call :meth:`reset` between)."""

    cfg: ControllerConfig
    track_angles_deg: tuple[float, ...]
    tick_s: float = 0.02
    _front: list[int] = field(default_factory=list, init=False)
    _integral: float = field(default=0.0, init=False)
    _gear: int = field(default=1, init=False)

    def __post_init__(self) -> None:
        self._front = finder_indices(self.track_angles_deg, self.cfg.front_finders_deg)

    def reset(self) -> None:
        self._integral, self._gear = 0.0, 1

    def target_kmh(self, values: np.ndarray) -> float:
        front = max(float(values[i]) for i in self._front)
        c = self.cfg
        return min(c.max_kmh, max(c.min_kmh, c.kmh_per_m * front))

    def gear(self, speed_kmh: float) -> int:
        up = self.cfg.upshift_kmh
        g = self._gear
        while g <= len(up) and speed_kmh > up[g - 1]:
            g += 1
        while g > 1 and speed_kmh < up[g - 2] - self.cfg.downshift_margin_kmh:
            g -= 1
        self._gear = g
        return g

    def __call__(self, values: np.ndarray) -> tuple[float, float, int]:
        """(accel, brake, gear) for this tick's SCR values."""
        c = self.cfg
        speed = float(values[_SPEED])
        err = self.target_kmh(values) - speed
        self._integral = min(
            c.integral_limit, max(-c.integral_limit, self._integral + err * self.tick_s)
        )
        u = c.kp * err + c.ki * self._integral
        accel, brake = (min(1.0, u), 0.0) if u >= 0 else (0.0, min(1.0, -u))
        return accel, brake, self.gear(speed)


SteerFn = Callable[[Observation], float]


@dataclass
class Driver:
    """A policy for :func:`pernn.torcs.episode.run_episode`: ``steer_fn`` steers (a command in
    [-1, 1], clipped here), the shared controller drives the pedals and gears. Every applied
    command is what TORCS receives and what the metrics see."""

    steer_fn: SteerFn
    controller: SpeedController

    def reset(self) -> None:
        self.controller.reset()
        reset = getattr(self.steer_fn, "reset", None)
        if reset is not None:
            reset()

    def __call__(self, obs: Observation) -> Action:
        steer = self.steer_fn(obs)
        steer = -1.0 if steer < -1.0 else 1.0 if steer > 1.0 else steer
        accel, brake, gear = self.controller(obs.array)
        return Action(steer, accel, brake, gear=gear)


def expert_steer(obs: Observation) -> float:
    """The hosted expert's steering (episodes run with ``expert=True``)."""
    e = obs.expert
    return 0.0 if e is None else float(e.steer)


@dataclass
class PursuitSteer:
    """Pure pursuit on the heuristic look-ahead point, no learning: the Phase I labels of this
    tick's range finders (:func:`~pernn.steering.features.heuristic_labels`: the longest finder
    gives ``theta`` and ``l``) through the models' physics (``PurePursuitNp``, the numpy twin of
    the pure-pursuit block). Deterministic and picklable."""

    physics: PurePursuitNp
    track_angles_deg: tuple[float, ...]
    tie_m: float = 1e-6  # split_steering.label_tie_m
    last: dict[str, float] = field(default_factory=dict, init=False)

    @classmethod
    def from_physics(
        cls, params: Mapping[str, Any], track_angles_deg: tuple[float, ...], tie_m: float = 1e-6
    ) -> PursuitSteer:
        """From one resolved ``steering_physics`` entry (numbers, no ``auto``)."""
        pp = PurePursuitNp(
            wheelbase=float(params["wheelbase_m"]),
            steer_lock=float(params["steer_lock_rad"]),
            sign=float(params.get("sign", -1.0)),
            saturation=str(params.get("saturation", "clip")),
            min_lookahead=float(params.get("min_lookahead_m", 1.0)),
        )
        return cls(pp, tuple(track_angles_deg), tie_m)

    def __call__(self, obs: Observation) -> float:
        finders = obs.array[_TRACK0 : _TRACK0 + len(self.track_angles_deg)].reshape(1, -1)
        theta, lookahead = heuristic_labels(finders, self.track_angles_deg, self.tie_m)
        cmd = self.physics(theta.astype(np.float32), lookahead.astype(np.float32))
        self.last = {"theta": float(theta[0]), "lookahead": float(lookahead[0])}
        return float(cmd[0])


def describe(cfg: ControllerConfig) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(cfg)
