"""Failure injection: a simulator killed, frozen or crashing mid-episode is detected, its process
group is killed and the episode is recorded as failed; nothing outlives a failure (the autouse
``no_orphans`` fixture checks after every test, these tests check the specific processes)."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pernn.errors import SimulatorError
from pernn.torcs.bridge import Status
from pernn.torcs.config import GridConfig, TorcsConfig
from pernn.torcs.episode import BridgeEpisode, run_episode, run_expert
from pernn.torcs.install import check_installed
from pernn.torcs.policies import CentreLine
from pernn.torcs.race import Scenario

pytestmark = pytest.mark.torcs


def alive(pid: int, grace_s: float = 2.0) -> bool:
    """The process still runs after ``grace_s`` (SIGKILL is delivered asynchronously)."""
    deadline = time.monotonic() + grace_s
    while True:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return False
        if state == "Z":
            return False
        if time.monotonic() > deadline:
            return True
        time.sleep(0.02)


def with_timeouts(cfg: TorcsConfig, **kw: float) -> TorcsConfig:
    return dataclasses.replace(cfg, timeouts=dataclasses.replace(cfg.timeouts, **kw))


def drive_then(cfg: TorcsConfig, ticks: int, action):
    """Drive ``ticks`` ticks, call ``action(pid)``, keep driving; the episode log."""
    policy = CentreLine(60)
    with BridgeEpisode("g-track-1", cfg=cfg) as ep:
        obs = ep.start()
        pid = ep._proc.pid
        n = 0
        while obs is not None:
            n += 1
            if n == ticks:
                action(pid)
            obs = ep.act(policy(obs))
    return ep.log, pid


def test_simulator_killed_mid_episode(torcs_cfg):
    t0 = time.monotonic()
    log, pid = drive_then(torcs_cfg, 200, lambda pid: os.kill(pid, signal.SIGKILL))
    assert log.status is Status.FAILED and log.failed
    assert "died mid-episode" in log.reason and "SIGKILL" in log.reason
    assert log.ticks == 200 and log.values.shape[0] == 200  # what came before is kept
    assert log.kept_run_dir is not None and (log.kept_run_dir / "torcs.log").exists()
    assert not alive(pid)
    assert time.monotonic() - t0 < 5


def test_frozen_simulator_is_detected_and_killed(torcs_cfg):
    cfg = with_timeouts(torcs_cfg, tick_s=1.0)
    t0 = time.monotonic()
    log, pid = drive_then(cfg, 100, lambda pid: os.kill(pid, signal.SIGSTOP))
    assert log.status is Status.FAILED and "hung" in log.reason
    assert 1.0 <= time.monotonic() - t0 < 6
    assert not alive(pid)


def test_policy_error_kills_the_simulator(torcs_cfg):
    seen = {}

    def bad_policy(obs):
        if obs["time"] > 1.0:
            raise ZeroDivisionError("policy bug")
        return CentreLine()(obs)

    with pytest.raises(ZeroDivisionError), BridgeEpisode("g-track-1", cfg=torcs_cfg) as ep:
        obs = ep.start()
        seen["pid"] = ep._proc.pid
        while obs is not None:
            obs = ep.act(bad_policy(obs))
    assert ep.log is not None and ep.log.status is Status.FAILED
    assert "aborted by ZeroDivisionError" in ep.log.reason
    assert not alive(seen["pid"])


def fake_simulator(tmp_path: Path, body: str) -> Path:
    """A stand-in for torcs-bin: a shell script that records its pid and its child's pid."""
    script = tmp_path / "torcs-bin"
    script.write_text(f"#!/bin/bash\necho $$ > {tmp_path}/pid\n{body}\n")
    script.chmod(0o755)
    return script


def test_hung_simulator_and_its_children_are_killed_by_process_group(torcs_cfg, tmp_path):
    fake = fake_simulator(tmp_path, f"sleep 300 & echo $! > {tmp_path}/child\nsleep 300")
    cfg = dataclasses.replace(
        with_timeouts(torcs_cfg, episode_s=1.0, startup_s=1.0),
        system=dataclasses.replace(torcs_cfg.system, torcs_bin=fake),
    )
    t0 = time.monotonic()
    expert = run_expert("g-track-1", cfg=cfg)  # host mode: waits for the exit
    assert expert.status is Status.FAILED and "hung" in expert.reason
    bridge = run_episode("g-track-1", CentreLine(), cfg=cfg)  # bridge: waits for a message
    assert bridge.status is Status.FAILED and "hung" in bridge.reason
    assert time.monotonic() - t0 < 8
    for name in ("pid", "child"):
        pid = int((tmp_path / name).read_text())
        assert not alive(pid), f"{name} {pid} survived"


def test_crashing_simulator(torcs_cfg, tmp_path):
    fake = fake_simulator(tmp_path, "echo 'Segmentation fault' >&2\nexit 139")
    cfg = dataclasses.replace(
        torcs_cfg, system=dataclasses.replace(torcs_cfg.system, torcs_bin=fake)
    )
    log = run_episode("g-track-1", CentreLine(), cfg=cfg)
    assert log.status is Status.FAILED
    assert "exit code 139" in log.reason and "Segmentation fault" in log.reason
    log = run_expert("g-track-1", cfg=cfg)
    assert log.status is Status.FAILED and "without a robot summary" in log.reason


def test_simulator_dies_with_its_python_parent(torcs_cfg, tmp_path):
    """SIGKILL the Python process that drives an episode: the simulator follows it."""
    code = textwrap.dedent(
        """
        import time
        from pernn.torcs.episode import BridgeEpisode
        with BridgeEpisode("g-track-1") as ep:
            obs = ep.start()
            print(ep._proc.pid, flush=True)
            time.sleep(300)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env=dict(
            os.environ, PERNN_PARAMS=str(Path(__file__).resolve().parents[3] / "params.yaml")
        ),
    )
    try:
        pid = int(proc.stdout.readline())
        assert alive(pid, grace_s=0.0)
        proc.kill()
        proc.wait(10)
        assert not alive(pid, grace_s=3.0)
    finally:
        proc.kill()
        proc.wait()


def test_clear_errors_when_not_installed_or_unknown_track(torcs_cfg, tmp_path):
    missing = dataclasses.replace(
        torcs_cfg, system=dataclasses.replace(torcs_cfg.system, torcs_bin=tmp_path / "nope")
    )
    with pytest.raises(SimulatorError, match="TORCS is not installed"):
        check_installed(missing)
    with pytest.raises(SimulatorError, match="robot is not installed"):
        check_installed(dataclasses.replace(torcs_cfg, local_dir=tmp_path))
    with pytest.raises(SimulatorError, match=r"unknown TORCS track 'monza'.*aalborg.*wheel-2"):
        run_episode("monza", CentreLine(), cfg=torcs_cfg)


def test_cars_spawned_inside_each_other(torcs_cfg):
    """A 1 m same-lane gap (GridConfig refuses it; forced here) puts two cars into each other:
    TORCS produces NaN states (dirt-1) or segfaults (g-track-1). Both end cleanly."""
    grid = GridConfig()
    object.__setattr__(grid, "spacing_m", 1.0)
    cfg = dataclasses.replace(with_timeouts(torcs_cfg, episode_s=20, tick_s=5), grid=grid)
    overlap = Scenario("overlap", laps=1, opponents=(1, 1), opponent_indices=(4,))
    nan = run_expert("dirt-1", overlap, 0, cfg=cfg)
    assert nan.status is Status.NON_FINITE and nan.reason == "non-finite car position or speed"
    crash = run_episode("g-track-1", CentreLine(), overlap, 0, cfg=cfg)  # either outcome
    assert crash.status in (Status.FAILED, Status.NON_FINITE)
    if crash.status is Status.FAILED:
        assert "died mid-episode (killed by signal SIGSEGV)" in crash.reason
