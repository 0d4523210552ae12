"""The hosted expert faulting inside its own code ends the episode with a status, not a dead
simulator.

berniw segfaults (inside berniw.so, in its drive function) on some states a policy can bring
the car into and berniw itself never does: here a DAgger round-2 PERNN spun the car across
aalborg into the wall, where it stood still for 2 s. The fixture is that episode's applied
actions, one row per tick (``steer, accel, brake, gear``), recorded from the live harness on
2026-12-17; TORCS is deterministic on one machine, so replaying them with berniw hosted reaches
the same state and the same fault at the same tick.

On a CPU whose floating-point path differs from the recording machine's (libm picks other
code, e.g. without FMA), the replayed trajectory can drift from the recorded one, and the car
then never reaches the state berniw faults in. The test checks the trajectory against
checkpoints recorded with the actions and skips, saying where it drifted, instead of failing
for a reason that is not the guard's."""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

import pytest

from pernn.config import load_params
from pernn.steering.config import LiveScenarioConfig
from pernn.steering.live import live_scenario
from pernn.steering.stages import torcs_config
from pernn.torcs.bridge import Status
from pernn.torcs.episode import run_episode
from pernn.torcs.policies import Action, Observation

pytestmark = pytest.mark.torcs

ACTIONS = Path(__file__).parents[2] / "fixtures" / "torcs" / "berniw_fault_aalborg.csv.gz"
FAULT_TICK = 1726  # 0-based: the tick berniw faults in (never logged)
# the recorded run: tick -> (DistanceCovered in m, TrackPosition)
CHECKPOINTS = {
    250: (53.43774, -0.433261),
    500: (221.81388, -0.342505),
    1000: (402.12531, -0.383698),
    1500: (556.50299, -0.730292),
    1725: (582.09369, 0.939808),
}


def drift(ep) -> str | None:
    """Where the replay left the recorded trajectory (None: it did not, or no ticks)."""
    if ep.values is None:
        return None
    frame = ep.scr_frame()
    for tick, (dist, pos) in CHECKPOINTS.items():
        if tick >= len(frame):
            return f"the episode ended at tick {len(frame)}, before checkpoint {tick}"
        d = float(frame[" DistanceCovered"].iloc[tick])
        p = float(frame["TrackPosition"].iloc[tick])
        if abs(d - dist) > 0.01 or abs(p - pos) > 1e-3:
            return f"at tick {tick}: {d:.5f} m, trackPos {p:.6f} (recorded {dist} m, {pos})"
    return None


class Replay:
    def __init__(self, rows: list[dict[str, str]]) -> None:
        self.rows, self.i = rows, 0

    def __call__(self, obs: Observation) -> Action:
        r = self.rows[min(self.i, len(self.rows) - 1)]
        self.i += 1
        return Action(float(r["steer"]), float(r["accel"]), float(r["brake"]), gear=int(r["gear"]))


def test_a_faulting_hosted_expert_ends_the_episode_with_its_ticks_kept():
    with gzip.open(ACTIONS, "rt") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == FAULT_TICK
    tcfg = torcs_config(load_params())  # the steering study's car, sensors and expert
    data_dir = str(tcfg.system.data_dir)
    scen = live_scenario("empty", LiveScenarioConfig(), "aalborg", 3000.0, data_dir)
    ep = run_episode(
        "aalborg", Replay(rows), scen, seed=2000, max_distance=3000, max_time=600,
        expert=True, cfg=tcfg,
    )  # fmt: skip
    if ep.status != Status.EXPERT_CRASHED and (where := drift(ep)) is not None:
        pytest.skip(
            f"the replay drifted from the recorded trajectory {where}: this CPU's floating-point "
            "path differs from the recording machine's, the faulting state is not reached"
        )
    assert drift(ep) is None  # the recorded trajectory, up to the fault
    assert ep.status == Status.EXPERT_CRASHED, (ep.status, ep.reason)
    assert f"faulted (signal 11) at tick {FAULT_TICK}" in ep.reason
    assert not ep.failed  # an ending with a status, not a dead simulator
    assert ep.values is not None and len(ep.values) == FAULT_TICK == ep.ticks
