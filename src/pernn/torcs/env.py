"""A Gymnasium environment over real TORCS: one simulator process per episode.

- observation: a ``Dict`` of the SCR sensors (float32 boxes: ``track`` (19,), ``opponents``
  (36,), ``wheelSpinVel`` (4,), the rest (1,)), see :data:`pernn.torcs.scr.SENSORS`;
- action: ``Box([-1, 0, 0], [1, 1, 1])`` = (steer, accel, brake) with automatic gears, or any
  :class:`pernn.torcs.policies.Action` / mapping for full control (gear, clutch, meta);
- reward: metres of progress along the track in the step (``distRaced`` difference);
- ``terminated``: finished, left the track, damaged, stuck, non-finite state, stopped;
  ``truncated``: distance or time limit, restart request, a failed simulator.

``info`` carries ``status``, ``reason`` and, at the end, the :class:`EpisodeLog` (``log``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from pernn.torcs import scr
from pernn.torcs.bridge import Status
from pernn.torcs.config import TorcsConfig
from pernn.torcs.episode import BridgeEpisode, EpisodeLog
from pernn.torcs.policies import Observation
from pernn.torcs.race import Scenario

_BOUNDS: dict[str, tuple[float, float]] = {
    "angle": (-np.pi, np.pi),
    "curLapTime": (-np.inf, np.inf),
    "damage": (0.0, np.inf),
    "distFromStart": (0.0, np.inf),
    "distRaced": (-np.inf, np.inf),
    "fuel": (0.0, np.inf),
    "gear": (-1.0, 7.0),
    "lastLapTime": (0.0, np.inf),
    "opponents": (0.0, 200.0),
    "racePos": (1.0, np.inf),
    "rpm": (0.0, np.inf),
    "speedX": (-np.inf, np.inf),
    "speedY": (-np.inf, np.inf),
    "speedZ": (-np.inf, np.inf),
    "track": (-1.0, 200.0),
    "trackPos": (-np.inf, np.inf),
    "wheelSpinVel": (-np.inf, np.inf),
    "z": (-np.inf, np.inf),
}
TERMINAL = {
    Status.FINISHED,
    Status.LEFT_TRACK,
    Status.DAMAGED,
    Status.STUCK,
    Status.NON_FINITE,
    Status.STOPPED,
    Status.RACE_ENDED,
}


def observation_space(range_m: float = 200.0) -> spaces.Dict:
    boxes: dict[str, spaces.Space[Any]] = {}
    for name, (_, n) in scr.SENSORS.items():
        lo, hi = _BOUNDS[name]
        if name in ("track", "opponents"):
            hi = range_m
        boxes[name] = spaces.Box(lo, hi, shape=(n,), dtype=np.float32)
    return spaces.Dict(boxes)


def to_dict(values: NDArray[np.float64]) -> dict[str, NDArray[np.float32]]:
    """The Dict-space observation for one value vector."""
    v = values.astype(np.float32)
    return {name: v[i : i + n] for name, (i, n) in scr.SENSORS.items()}


class TorcsEnv(gym.Env[dict[str, NDArray[np.float32]], Any]):
    """``TorcsEnv("g-track-1")``: reset starts a fresh race, step drives one 20 ms tick."""

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium's API)

    def __init__(
        self,
        track: str,
        scenario: str | Scenario = "empty",
        *,
        max_distance: float | None = None,
        max_time: float | None = None,
        expert: bool = False,
        cfg: TorcsConfig | None = None,
    ) -> None:
        from pernn.torcs.config import load_torcs_config

        self.track, self.scenario = track, scenario
        self.max_distance, self.max_time, self.expert = max_distance, max_time, expert
        self.cfg = cfg or load_torcs_config()
        self.observation_space = observation_space(self.cfg.sensors.range_m)  # type: ignore[assignment]
        self.action_space = spaces.Box(
            np.array([-1.0, 0.0, 0.0], np.float32), np.array([1.0, 1.0, 1.0], np.float32)
        )
        self._episode: BridgeEpisode | None = None
        self._obs: Observation | None = None
        self._episodes = 0
        self.last_log: EpisodeLog | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        super().reset(seed=seed)
        self._close_episode()
        ep_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else seed
        self._episode = BridgeEpisode(
            self.track,
            self.scenario,
            ep_seed,
            self.max_distance,
            self.max_time,
            expert=self.expert,
            episode=self._episodes,
            cfg=self.cfg,
        ).__enter__()
        self._episodes += 1
        obs = self._episode.start()
        if obs is None:
            log = self._episode.log
            raise RuntimeError(f"TORCS did not start: {log.reason if log else 'unknown'}")
        self._obs = obs
        return to_dict(obs.array), {"status": Status.RUNNING.label, "expert": obs.expert}

    def step(
        self, action: Any
    ) -> tuple[dict[str, NDArray[np.float32]], float, bool, bool, dict[str, Any]]:
        if self._episode is None or self._obs is None:
            raise RuntimeError("call reset() first")
        before = self._obs.array[4]
        if isinstance(action, np.ndarray) and action.shape == (3,):
            action = [float(action[0]), float(action[1]), float(action[2])]
        nxt = self._episode.act(action)
        if nxt is not None:
            self._obs = nxt
            reward = float(nxt.array[4] - before)
            return (
                to_dict(nxt.array),
                reward,
                False,
                False,
                {"status": "running", "expert": nxt.expert},
            )
        log = self._episode.log
        assert log is not None
        final = self._episode.final if self._episode.final is not None else self._obs.array
        reward = float(final[4] - before) if np.isfinite(final[4]) else 0.0
        terminated = log.status in TERMINAL
        self.last_log = log
        info = {"status": log.status.label, "reason": log.reason, "log": log}
        self._close_episode()
        return to_dict(final), reward, terminated, not terminated, info

    def _close_episode(self) -> None:
        if self._episode is not None:
            self._episode.__exit__(None, None, None)
            self._episode = None
            self._obs = None

    def close(self) -> None:
        self._close_episode()
        super().close()
