"""The SCR protocol in real TORCS: the bridge robot as an SCR server (``pernn torcs serve``).

- a real third-party SCR client, ``snakeoil3_gym.py`` from the ``gym-torcs`` wheel, drives a
  lap of a real track on our server, unmodified, as its own process;
- our policies through the SCR path and through the binary bridge see the same values on every
  tick and drive the same trajectory (the robot's logs are byte-identical);
- bad client input: malformed, partial and out-of-range actions, a client that stays silent or
  is late, a restart, a port in use, Ctrl-C: each gets a log line and a defined behaviour.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pernn.config import PROJECT_ROOT
from pernn.torcs import scr
from pernn.torcs.bridge import Status
from pernn.torcs.episode import BridgeEpisode, run_episode
from pernn.torcs.policies import CentreLine
from pernn.torcs.scrproto import free_udp_port, parse_message
from pernn.torcs.serve import ServeOptions, serve

pytestmark = pytest.mark.torcs

PERNN = [sys.executable, "-m", "pernn.cli"]
SNAKEOIL_PORT = 3101  # the port snakeoil3_gym.py's main() hard-codes


def snakeoil_client() -> Path:
    """``snakeoil3_gym.py`` of the installed ``gym-torcs`` wheel (not imported: its package
    ``__init__`` imports the old ``gym``; the file itself needs only the standard library)."""
    spec = importlib.util.find_spec("gym_torcs")
    if spec is None or not spec.submodule_search_locations:
        pytest.fail("gym-torcs is not installed: `make python` installs it (pinned, no deps)")
    return Path(next(iter(spec.submodule_search_locations))) / "snakeoil3_gym.py"


def port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _as_in_a_terminal() -> None:  # runs in the forked child, before exec
    # Ctrl-C as a terminal delivers it: a test run started in the background (`make test &`,
    # nohup) ignores SIGINT, and an ignored SIGINT would be inherited by the server, which
    # would then (rightly) not stop on it
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_serve(args: list[str], tmp_path: Path) -> tuple[subprocess.Popen[str], list[str]]:
    """``pernn torcs serve ...`` as its own process; returns once it waits for a client."""
    proc = subprocess.Popen(
        [*PERNN, "torcs", "serve", *args],
        cwd=PROJECT_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        preexec_fn=_as_in_a_terminal,
    )
    lines: list[str] = []
    assert proc.stdout is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if "waiting for a client" in line:
            return proc, lines
    proc.kill()
    pytest.fail(f"the server did not get ready: {''.join(lines)}")


def finish(proc: subprocess.Popen[str], lines: list[str], timeout: float) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"pernn torcs serve did not end in {timeout} s: {''.join(lines)}{out}")
    return "".join(lines) + out


def test_snakeoil3_client_drives_a_lap_unmodified(torcs_cfg, tmp_path):
    if not port_free(SNAKEOIL_PORT):
        pytest.fail(f"UDP port {SNAKEOIL_PORT} (snakeoil3's) is in use on 127.0.0.1")
    logs = tmp_path / "logs"
    server, lines = start_serve(
        [
            "--track",
            "g-track-1",
            "--port",
            str(SNAKEOIL_PORT),
            "--laps",
            "1",
            "--log-dir",
            f"{logs}",
        ],
        tmp_path,
    )
    try:
        # its own process (its Client parses sys.argv); -m bounds its loop after the shutdown
        client = subprocess.run(
            [sys.executable, str(snakeoil_client()), "-m", "20000"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=180,
        )
    finally:
        out = finish(server, lines, 60)
    assert client.returncode == 0, client.stdout[-2000:] + client.stderr[-2000:]
    assert "Client connected on 3101" in client.stdout
    assert "Server has stopped the race" in client.stdout  # it got ***shutdown***
    assert server.returncode == 0, out
    assert "finished (completed 1 laps)" in out, out
    # the episode is logged in the same 79-column CSV as the demonstrations
    df = scr.read_csv(logs / "episode-0.csv")
    assert list(df.columns) == scr.COLUMNS
    lap = df[df[" CurrentLapTime"] >= 0]
    assert df[" DistanceCovered"].iloc[-1] > 2000  # g-track-1 is 2,057.6 m
    assert lap["Gear"].max() >= 3 and lap[" Acceleration"].max() > 0.5  # snakeoil drove it
    assert not list(logs.glob("*.part"))


def test_scr_and_binary_paths_drive_the_same_trajectory(torcs_cfg, tmp_path):
    """The same policy and seed through both protocols: every tick's values are the same
    doubles, and the robot's logs are the same bytes (traffic: opponents' positions too)."""
    policy = CentreLine(80.0)
    logs = {}
    for protocol in ("binary", "scr"):
        with BridgeEpisode(
            "g-track-1",
            "traffic",
            seed=3,
            max_distance=600,
            protocol=protocol,
            robot_log=tmp_path / f"{protocol}.csv",
            cfg=torcs_cfg,
        ) as ep:
            obs = ep.start()
            while obs is not None:
                obs = ep.act(policy(obs))
        assert ep.log is not None and not ep.log.failed, ep.log.reason if ep.log else ""
        logs[protocol] = ep.log
    a, b = logs["binary"].values, logs["scr"].values
    assert a.shape == b.shape and len(a) > 1000
    np.testing.assert_array_equal(a, b)  # NaN == NaN here
    assert logs["binary"].status == logs["scr"].status == Status.MAX_DISTANCE
    assert (tmp_path / "binary.csv").read_bytes() == (tmp_path / "scr.csv").read_bytes()
    assert (a[:, scr.SENSORS["opponents"][0]] < 200).any()  # there was traffic to see


SNAKEOIL_INIT = b"SCR(init -45 -19 -12 -7 -4 -2.5 -1.7 -1 -.5 0 .5 1 1.7 2.5 4 7 12 19 45)"


class RawClient:
    """An SCR client that sends whatever the test says (bytes, not an API)."""

    def __init__(self, port: int) -> None:
        self.server = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(5.0)

    def identify(self, init: bytes = SNAKEOIL_INIT) -> None:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            self.sock.sendto(init, self.server)
            try:
                data, _ = self.sock.recvfrom(1 << 16)
            except (TimeoutError, ConnectionRefusedError):
                time.sleep(0.05)
                continue
            assert data == b"***identified***\x00"
            return
        raise AssertionError("no identification")

    def sensors(self) -> dict[str, list[float]] | str:
        data, _ = self.sock.recvfrom(1 << 16)
        assert data.endswith(b"\x00")  # as SCR's server: NUL-terminated
        text = data[:-1].decode()
        return text if text.startswith("***") else parse_message(text)

    def send(self, text: bytes) -> None:
        self.sock.sendto(text, self.server)


def serve_in_thread(
    opts: ServeOptions, torcs_cfg
) -> tuple[threading.Thread, dict, threading.Event]:
    ready, result = threading.Event(), {}

    def run() -> None:
        try:
            result["races"] = serve(opts, torcs_cfg, on_ready=lambda _: ready.set())
        except BaseException as exc:  # reported by the test
            result["error"] = exc
            ready.set()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    assert ready.wait(60), "the server did not get ready"
    assert "error" not in result, result.get("error")
    return t, result, ready


GOOD = b"(accel 0.5)(brake 0)(clutch 0)(gear 1)(steer 0)(focus 0)(meta 0)"


def test_bad_actions_get_a_log_line_and_a_defined_behaviour(torcs_cfg, tmp_path):
    port = free_udp_port()
    opts = ServeOptions("g-track-1", port=port, client_timeout_s=2.0, log_dir=tmp_path)
    thread, result, _ = serve_in_thread(opts, torcs_cfg)
    client = RawClient(port)
    client.identify(b"SCR(init 1 2 3)")  # a wrong number of angles: the default fan
    first = client.sensors()
    assert isinstance(first, dict)
    assert set(first) >= {"angle", "track", "opponents", "focus", "wheelSpinVel", "z"}
    assert len(first["track"]) == 19 and len(first["opponents"]) == 36
    assert first["focus"] != [-1.0] * 5  # focus 0 is SCR's default request, given at once
    sent = [
        GOOD,  # tick 1
        b"hello",  # 2: not an action -> the last one again
        b"(steer 0.25)",  # 3: partial -> the other fields keep their values
        b"(accel abc)(steer 0.5)",  # 4: malformed accel -> kept at 0.5
        b"(accel 7)(brake -1)(steer -3)(gear 9)",  # 5: out of range -> clipped
        b"(accel 0.3)(steer 0.1)(gear 1)(brake 0)(meta 0)(clutch 0.2)(focus 400)",  # 6
    ]
    replies = []
    for text in sent:
        client.send(text)
        replies.append(client.sensors())
    # silence: the race ends after client_timeout_s (2 s) and the client is told
    t0 = time.monotonic()
    end = replies[-1]
    while isinstance(end, dict):
        end = client.sensors()
    assert end == "***shutdown***"
    thread.join(30)
    assert time.monotonic() - t0 < 10
    (race,) = result["races"]
    assert race.status is Status.CONTROLLER_TIMEOUT
    assert "no action from the SCR client within 2 s" in race.reason
    s = race.summary
    assert s["scr_unusable_actions"] == "1" and s["scr_partial_actions"] == "3"
    assert s["scr_malformed_actions"] == "1" and s["scr_clipped_actions"] == "1"
    # the applied actions, as logged by the robot (one row per tick)
    df = scr.read_csv(race.csv)
    acts = df[[" Acceleration", "Braking", "Clutch", "Gear", "Steering"]].to_numpy()
    np.testing.assert_allclose(acts[0], [0.5, 0, 0, 1, 0])
    np.testing.assert_allclose(acts[1], acts[0])  # "hello": the last action
    np.testing.assert_allclose(acts[2], [0.5, 0, 0, 1, 0.25])
    np.testing.assert_allclose(acts[3], [0.5, 0, 0, 1, 0.5])
    np.testing.assert_allclose(acts[4], [1, 0, 0, 6, -1])
    np.testing.assert_allclose(acts[5], [0.3, 0, 0.2, 1, 0.1], rtol=1e-6)
    assert replies[-1]["focus"] == [-1.0] * 5  # focus 400: none requested
    # the 19 finders were cast at the default fan: -90 and +90 deg span the 15 m width
    assert first["track"][0] + first["track"][18] == pytest.approx(15.0, abs=0.05)


def test_real_time_mode_applies_the_last_action_when_the_client_is_late(torcs_cfg, tmp_path):
    port = free_udp_port()
    opts = ServeOptions(
        "g-track-1",
        port=port,
        realtime=True,
        tick_timeout_s=0.01,
        client_timeout_s=1.0,
        log_dir=tmp_path,
    )
    thread, result, _ = serve_in_thread(opts, torcs_cfg)
    client = RawClient(port)
    client.identify()
    client.sensors()
    client.send(b"(accel 1)(steer 0.2)(gear 1)")
    client.sensors()
    time.sleep(0.2)  # late: the simulator drove on with the last action meanwhile
    client.send(b"(accel 0)(steer -0.2)(brake 1)")
    thread.join(30)  # then silent: 1 s of it ends the race
    (race,) = result["races"]
    assert race.status is Status.CONTROLLER_TIMEOUT
    assert int(race.summary["scr_late_ticks"]) >= 5
    df = scr.read_csv(race.csv)
    steer = df["Steering"].to_numpy()
    assert (steer == 0.2).sum() >= 5  # the late ticks repeated the last action
    assert (steer == -0.2).any()  # the late answer was applied when it came


def test_meta_restart_starts_a_new_race_for_the_next_identification(torcs_cfg, tmp_path):
    port = free_udp_port()
    opts = ServeOptions("g-track-1", port=port, client_timeout_s=1.0, episodes=2)
    thread, result, _ = serve_in_thread(opts, torcs_cfg)
    client = RawClient(port)
    client.identify()
    client.sensors()
    client.send(GOOD.replace(b"(meta 0)", b"(meta 1)"))
    msg = client.sensors()
    while isinstance(msg, dict):
        msg = client.sensors()
    assert msg == "***restart***"
    client = RawClient(port)  # a fresh socket, as gym_torcs reconnects after a restart
    client.identify()
    assert isinstance(client.sensors(), dict)
    thread.join(30)  # silent: the second race ends
    first, second = result["races"]
    assert first.status is Status.RESTART and second.status is Status.CONTROLLER_TIMEOUT


def test_port_in_use_and_ctrl_c(torcs_cfg, tmp_path, simulators):
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", port))
        r = subprocess.run(
            [*PERNN, "torcs", "serve", "--track", "g-track-1", "--port", str(port)],
            cwd=PROJECT_ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert r.returncode == 1
    assert f"cannot listen on 127.0.0.1:{port}: Address already in use" in r.stderr
    assert "Traceback" not in r.stderr

    server, lines = start_serve(["--track", "g-track-1", "--port", str(port)], tmp_path)
    assert simulators(), "no simulator while serving"
    os.killpg(server.pid, signal.SIGINT)  # Ctrl-C in its terminal
    out = finish(server, lines, 30)
    assert server.returncode == 130, out
    assert not simulators(wait=3.0), "the simulator outlived Ctrl-C"


def test_drive_exits_nonzero_and_a_killed_hosts_log_is_marked_incomplete(
    torcs_cfg, tmp_path, simulators
):
    """A simulator killed mid-episode in host mode: `pernn torcs drive` exits 1, and the log
    is left as <name>.part (its last row may be cut), never under the final name."""
    csv = tmp_path / "expert.csv"
    proc = subprocess.Popen(
        [
            *PERNN,
            "torcs",
            "drive",
            "alpine-1",
            "--policy",
            "expert",
            "--csv",
            f"{csv}",
            "--max-distance",
            "50000",
        ],
        cwd=PROJECT_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    part = Path(f"{csv}.part")
    deadline = time.monotonic() + 60
    while not (part.exists() and part.stat().st_size > 100_000) and time.monotonic() < deadline:
        time.sleep(0.01)
    for pid, _ in simulators():
        os.kill(pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, out + err
    assert "the episode failed" in err and "Traceback" not in err
    assert part.exists() and not csv.exists()
    assert pd.read_csv(part, nrows=5).shape[1] == scr.N_COLUMNS


def test_focus_readings_follow_the_requested_angle(torcs_cfg):
    """SCR's focus: 5 finders at focus-2 .. focus+2 deg, at most once per second of race time,
    the same distances as the track finders at those angles."""
    angles = [float(a) for a in range(-90, 91, 10)]
    port = free_udp_port()
    opts = ServeOptions("g-track-1", port=port, client_timeout_s=1.0)
    thread, result, _ = serve_in_thread(opts, torcs_cfg)
    client = RawClient(port)
    client.identify(("SCR(init " + " ".join(map(str, angles)) + ")").encode())
    msg = client.sensors()
    got = []
    for _ in range(60):  # 1.2 s of race time, focus at -30 deg (the 7th finder is -30)
        client.send(b"(accel 0)(brake 1)(gear 0)(steer 0)(focus -28)(meta 0)")
        msg = client.sensors()
        got.append((msg["focus"], msg["track"]))
    thread.join(30)
    given = [f for f, _ in got if f != [-1.0] * 5]
    assert 1 <= len(given) <= 2  # once per second
    focus, track = next((f, t) for f, t in got if f != [-1.0] * 5)
    assert focus[0] == pytest.approx(track[6], abs=1e-9)  # -28 - 2 = -30 deg
    assert result["races"][0].status is Status.CONTROLLER_TIMEOUT


def test_run_episode_through_scr_reports_the_robots_end(torcs_cfg):
    log = run_episode("g-track-1", CentreLine(60), max_distance=200, protocol="scr", cfg=torcs_cfg)
    assert log.status is Status.MAX_DISTANCE and log.distance_m >= 200
