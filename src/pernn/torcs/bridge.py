"""The simulator side of an episode: run folders, the robot's settings file, one ``torcs-bin -r``
process per episode in its own process group, and the UDP protocol of the bridge robot.

Wire format (``torcs/robot/protocol.h``; little-endian, one datagram per 20 ms robot tick, on
127.0.0.1 only; Python binds a free port chosen by the OS and tells the robot):

- robot -> Python: ``"PNB1", uint32 seq, int32 event, int32 status, float64 values[89]``;
  ``values`` = the 79 SCR CSV columns (:mod:`pernn.torcs.scr`), then time, laps, x, y, yaw and
  the action applied at the previous tick;
- Python -> robot: ``"PNA1", uint32 seq, int32 meta, int32 gear, float64 steer, accel, brake,
  clutch``; meta 0 = drive, 1 = restart (SCR's meta), 2 = stop; gear 100 = automatic.

Failure handling: every process is started with ``start_new_session`` (its own process group)
and a parent-death signal, and is always reaped; a simulator that exceeds a timeout is killed
with its whole group (``os.killpg``), so no ``torcs-bin`` outlives its episode.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pernn.errors import SimulatorError
from pernn.torcs.config import TorcsConfig
from pernn.torcs.install import Layout
from pernn.torcs.race import Race, race_xml, robot_xml
from pernn.torcs.tracks import read_params_xml, section

log = logging.getLogger(__name__)

OBS_HEADER = struct.Struct("<4sIii")
ACTION = struct.Struct("<4sIii4d")
N_VALUES = 89
OBS_SIZE = OBS_HEADER.size + 8 * N_VALUES
OBS_MAGIC, ACT_MAGIC = b"PNB1", b"PNA1"
EVENT_OBS, EVENT_END = 0, 1
GEAR_AUTO = 100
META_DRIVE, META_RESTART, META_STOP = 0, 1, 2

# extra values after the 79 CSV columns
V_TIME, V_LAPS, V_POS_X, V_POS_Y, V_YAW, V_PREV_APPLIED = 79, 80, 81, 82, 83, 84


class Status(IntEnum):
    """Episode status codes (the robot's, plus FAILED for what only Python can see)."""

    RUNNING = 0
    FINISHED = 1
    LEFT_TRACK = 2
    DAMAGED = 3
    MAX_DISTANCE = 4
    MAX_TIME = 5
    STUCK = 6
    STOPPED = 7
    RESTART = 8
    NON_FINITE = 9
    CONTROLLER_TIMEOUT = 10
    RACE_ENDED = 11
    CONFIG_ERROR = 12
    EXPERT_CRASHED = 13  # the hosted robot faulted (caught); the episode ended there
    FAILED = 99  # the simulator crashed or hung and was killed

    @property
    def label(self) -> str:
        return _LABELS[self]


_LABELS = {
    Status.RUNNING: "running",
    Status.FINISHED: "finished",
    Status.LEFT_TRACK: "left track",
    Status.DAMAGED: "damaged",
    Status.MAX_DISTANCE: "max distance",
    Status.MAX_TIME: "max time",
    Status.STUCK: "stuck",
    Status.STOPPED: "stopped",
    Status.RESTART: "restart",
    Status.NON_FINITE: "non-finite state",
    Status.CONTROLLER_TIMEOUT: "controller timeout",
    Status.RACE_ENDED: "race ended",
    Status.CONFIG_ERROR: "config error",
    Status.EXPERT_CRASHED: "expert crashed",
    Status.FAILED: "failed",
}


class SimulatorFailedError(SimulatorError):
    """The simulator crashed, hung, or broke the protocol; the episode is recorded as failed."""


# ------------------------------------------------------------------------ robot settings


@dataclass(frozen=True)
class HostedExpert:
    """A stock robot the bridge robot runs and records."""

    lib: Path
    module: str
    index: int


@dataclass(frozen=True)
class RobotSettings:
    """The robot's per-episode settings file (``torcs/robot/config.h``)."""

    summary: Path
    port: int = 0
    host: HostedExpert | None = None
    scr_port: int = 0  # SCR server mode (torcs/robot/scrserver.h); exclusive with port
    scr_realtime: bool = False
    scr_tick_timeout_s: float = 0.01
    scr_wait_s: float = 0.0  # for the client's identification; 0 = for ever
    log_csv: Path | None = None
    track_angles_deg: tuple[float, ...] = tuple(float(a) for a in range(-90, 91, 10))
    range_m: float = 200.0
    offtrack_trackpos: float = 1.0
    offtrack_ticks: int = 1
    max_damage: float = 5000.0
    stuck_seconds: float = 20.0
    max_distance_m: float | None = None
    max_time_s: float | None = None
    controller_timeout_s: float = 10.0
    steer_noise_std: float = 0.0
    steer_noise_tau_s: float = 0.5
    seed: int = 0

    def text(self) -> str:
        """The file's text; paths are made absolute (the simulator runs in its data dir)."""
        lines = [
            f"summary = {self.summary.resolve()}",
            f"port = {self.port}",
            f"controller_timeout = {self.controller_timeout_s:g}",
            f"track_angles = {' '.join(f'{a:g}' for a in self.track_angles_deg)}",
            f"range = {self.range_m:g}",
            f"offtrack_trackpos = {self.offtrack_trackpos:g}",
            f"offtrack_ticks = {self.offtrack_ticks}",
            f"max_damage = {self.max_damage:g}",
            f"stuck_seconds = {self.stuck_seconds:g}",
            f"max_distance = {1e12 if self.max_distance_m is None else self.max_distance_m:g}",
            f"max_time = {1e12 if self.max_time_s is None else self.max_time_s:g}",
            f"steer_noise_std = {self.steer_noise_std:g}",
            f"steer_noise_tau = {self.steer_noise_tau_s:g}",
            f"seed = {self.seed}",
        ]
        if self.scr_port:
            lines += [
                f"scr_port = {self.scr_port}",
                f"scr_realtime = {int(self.scr_realtime)}",
                f"scr_tick_timeout = {self.scr_tick_timeout_s:g}",
                f"scr_wait = {self.scr_wait_s:g}",
            ]
        if self.log_csv is not None:
            lines.append(f"log_csv = {self.log_csv.resolve()}")
        if self.host is not None:
            lines += [
                f"host_lib = {self.host.lib.resolve()}",
                f"host_module = {self.host.module}",
                f"host_index = {self.host.index}",
            ]
        return "\n".join(lines) + "\n"


def settings_from_config(cfg: TorcsConfig, summary: Path, **overrides: object) -> RobotSettings:
    """Robot settings from params ``torcs:`` plus per-episode overrides."""
    t = cfg.termination
    base = RobotSettings(
        summary=summary,
        track_angles_deg=cfg.sensors.track_angles_deg,
        range_m=cfg.sensors.range_m,
        offtrack_trackpos=t.offtrack_trackpos,
        offtrack_ticks=t.offtrack_ticks,
        max_damage=t.max_damage,
        stuck_seconds=t.stuck_seconds,
        controller_timeout_s=cfg.timeouts.controller_s,
    )
    import dataclasses

    return dataclasses.replace(base, **overrides)  # type: ignore[arg-type]


def expert_from_config(cfg: TorcsConfig, lay: Layout) -> HostedExpert:
    lib = lay.lib / "drivers" / cfg.expert.module / f"{cfg.expert.module}.so"
    if not lib.exists():
        raise SimulatorError(f"expert robot {cfg.expert.module} not found: {lib}")
    return HostedExpert(lib, cfg.expert.module, cfg.expert.index)


def robot_car(data_dir: Path, module: str, index: int) -> str:
    """The car a stock robot drives at ``index`` (``drivers/<module>/<module>.xml``)."""
    xml = data_dir / "drivers" / module / f"{module}.xml"
    root = read_params_xml(xml)
    sec = section(root, f"Robots/index/{index}")
    car = None
    if sec is not None:
        for att in sec.findall("attstr"):
            if att.get("name") == "car name":
                car = att.get("val")
    if not car:
        raise SimulatorError(f"{xml}: robot {module} has no driver with index {index}")
    if not (data_dir / "cars" / car).is_dir():
        raise SimulatorError(f"robot {module} {index} drives {car}, which is not installed")
    return car


# ------------------------------------------------------------------------------ processes

_libc = ctypes.CDLL(None, use_errno=True)
_PR_SET_PDEATHSIG = 1


def _child_setup() -> None:  # pragma: no cover - runs in the forked child
    # die with the Python process (the robot also stops when its controller disappears)
    _libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


@dataclass
class RunDir:
    """One episode's folder: race file, robot settings, a fresh TORCS user dir, output."""

    path: Path
    race_name: str
    keep: bool = False  # set on failure: keep the folder for a post-mortem

    @property
    def race_file(self) -> Path:
        return self.path / f"{self.race_name}.xml"

    @property
    def settings_file(self) -> Path:
        return self.path / "pernnbot.cfg"

    @property
    def summary(self) -> Path:
        return self.path / "summary.txt"

    @property
    def home(self) -> Path:
        return self.path / "home"

    @property
    def console(self) -> Path:
        return self.path / "torcs.log"


def unique_race_name(*parts: object) -> str:
    clean = "-".join(str(p).replace(" ", "_").replace("/", "_") for p in parts)
    return f"{clean}-{uuid.uuid4().hex[:8]}"


RUNS_ENV = "PERNN_TORCS_RUNS"


def runs_root(cfg: TorcsConfig) -> Path:
    """Where episodes' run folders go: ``$PERNN_TORCS_RUNS`` if set (the test session sets its
    own, so tests never touch the folders of a pipeline running beside them), else
    ``<local_dir>/runs``."""
    env = os.environ.get(RUNS_ENV)
    return Path(env) if env else cfg.local_dir / "runs"


@contextlib.contextmanager
def run_dir(cfg: TorcsConfig, race: Race, keep: bool = False) -> Iterator[RunDir]:
    """A fresh folder under :func:`runs_root`; removed afterwards unless the episode failed
    (and ``keep_failed_runs``) or ``keep``."""
    base = runs_root(cfg)
    base.mkdir(parents=True, exist_ok=True)
    path = Path(tempfile.mkdtemp(prefix=f"{race.name}.", dir=base))
    rd = RunDir(path, race.name)
    failed = False
    try:
        yield rd
    except BaseException:
        failed = True
        raise
    finally:
        failed = failed or rd.keep
        if keep or (failed and cfg.keep_failed_runs):
            log.info("run folder kept: %s", path)
        else:
            shutil.rmtree(path, ignore_errors=True)


def prepare(rd: RunDir, lay: Layout, race: Race, car: str, settings: RobotSettings) -> None:
    """Write the race file, the robot settings and a fresh copy of the user dir."""
    shutil.copytree(lay.home, rd.home, symlinks=True)
    (rd.home / "drivers" / "pernnbot").mkdir(parents=True, exist_ok=True)
    (rd.home / "drivers" / "pernnbot" / "pernnbot.xml").write_text(robot_xml(car))
    rd.race_file.write_text(race_xml(race))
    rd.settings_file.write_text(settings.text())


class TorcsProcess:
    """``torcs-bin -r`` for one episode, in its own process group; always reaped."""

    def __init__(self, cfg: TorcsConfig, lay: Layout, rd: RunDir) -> None:
        self.cfg, self.lay, self.rd = cfg, lay, rd
        self.proc: subprocess.Popen[bytes] | None = None
        self.started = 0.0

    def start(self) -> None:
        sysp = self.cfg.system
        env = dict(os.environ)
        env["LD_LIBRARY_PATH"] = ":".join(
            p for p in (str(sysp.lib_dir / "lib"), env.get("LD_LIBRARY_PATH", "")) if p
        )
        env["PERNNBOT_CONFIG"] = str(self.rd.settings_file)
        cmd = [
            str(sysp.torcs_bin),
            "-l",
            f"{self.rd.home}/",
            "-L",
            f"{self.lay.lib}/",
            "-D",
            f"{sysp.data_dir}/",
            "-r",
            str(self.rd.race_file),
        ]
        with open(self.rd.console, "wb") as out:
            self.proc = subprocess.Popen(
                cmd,
                cwd=sysp.data_dir,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=_child_setup,
            )
        self.started = time.monotonic()

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def poll(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def kill(self) -> None:
        """SIGKILL the whole process group, then reap the process."""
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=10)

    def wait(self, timeout: float) -> int:
        """Wait for the exit; past ``timeout`` kill the group and raise SimulatorFailedError."""
        assert self.proc is not None
        try:
            return self.proc.wait(timeout=max(timeout, 0.0))
        except subprocess.TimeoutExpired:
            self.kill()
            raise SimulatorFailedError(
                f"simulator hung: still running after {timeout:.0f} s; process group killed"
            ) from None

    def console_tail(self, n: int = 8) -> str:
        try:
            lines = self.rd.console.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(lines[-n:])

    def exit_reason(self) -> str:
        rc = self.poll()
        if rc is None:
            return "still running"
        if rc < 0:
            return f"killed by signal {signal.Signals(-rc).name}"
        return f"exit code {rc}"

    def __enter__(self) -> TorcsProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.kill()
        elif self.proc is not None:
            self.proc.wait()


def read_summary(path: Path) -> dict[str, str]:
    """The robot's ``key = value`` summary; empty when it was never written."""
    if not path.exists():
        return {}
    out: dict[str, str] = {}
    for line in path.read_text(errors="replace").splitlines():
        if "=" in line:
            k, v = line.split("=", 1)
            out[k.strip()] = v.strip()
    return out


# ---------------------------------------------------------------------------- the socket


@dataclass
class Message:
    seq: int
    event: int
    status: int
    values: NDArray[np.float64]  # a view into the receive buffer: copy before the next recv


@dataclass
class BridgeSocket:
    """The Python end of the bridge: a UDP socket bound to a free port on 127.0.0.1."""

    sock: socket.socket = field(init=False)
    peer: tuple[str, int] | None = field(init=False, default=None)
    _buf: bytearray = field(init=False)
    _view: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self._buf = bytearray(OBS_SIZE + 64)
        self._view = np.frombuffer(memoryview(self._buf)[OBS_HEADER.size : OBS_SIZE], dtype="<f8")

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def receive(self, timeout: float) -> Message | None:
        """One message, or None after ``timeout`` seconds of silence."""
        self.sock.settimeout(timeout)
        while True:
            try:
                n, addr = self.sock.recvfrom_into(self._buf)
            except TimeoutError:
                return None
            if self._buf[:4] != OBS_MAGIC:
                log.warning("dropped a foreign datagram (%d bytes) from %s", n, addr)
                continue
            if n != OBS_SIZE:
                raise SimulatorFailedError(
                    f"robot protocol mismatch: {n}-byte observation, expected {OBS_SIZE}; "
                    "rebuild the robot with `make torcs`"
                )
            self.peer = addr
            _, seq, event, status = OBS_HEADER.unpack_from(self._buf)
            return Message(seq, event, status, self._view)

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
        assert self.peer is not None
        self.sock.sendto(
            ACTION.pack(ACT_MAGIC, seq, meta, gear, steer, accel, brake, clutch), self.peer
        )

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> BridgeSocket:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
