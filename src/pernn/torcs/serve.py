"""``pernn torcs serve``: headless TORCS with one SCR-served car, for any SCR client.

The bridge robot runs in SCR mode (``torcs/robot/scrserver.h``) on 127.0.0.1:<port> and waits
for a client's ``SCR(init ...)``; from then on it is the SCR championship's server for that
car: the sensor message every 20 ms robot tick, the client's action applied, ``***shutdown***``
when the race is over. A client's ``meta 1`` restarts: the robot answers ``***restart***`` and
a new race (the same track and field) waits for the client's next identification.

As in SCR, leaving the track does not end a race (the client decides; SCR clients restart with
``meta 1``). It ends when the laps are done, when the client stays silent for
``client_timeout_s`` (a client that stopped), on Ctrl-C, or at ``max_time_s`` of race time. The
simulator runs in its own process group and dies with this process, so none is left behind.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pernn.errors import ConfigError
from pernn.torcs.bridge import (
    SimulatorFailedError,
    Status,
    TorcsProcess,
    prepare,
    read_summary,
    run_dir,
    settings_from_config,
    unique_race_name,
)
from pernn.torcs.config import TorcsConfig, load_torcs_config
from pernn.torcs.episode import episode_status
from pernn.torcs.install import Layout, check_installed
from pernn.torcs.race import OUR_CAR, Driver, Race
from pernn.torcs.tracks import get_track

log = logging.getLogger(__name__)

READY = "pernnbot: scr: waiting for a client"
NO_END = 1e9  # |trackPos| limit that never ends an episode (SCR does not end on leaving the track)


def parse_opponents(text: str | None) -> tuple[Driver, ...]:
    """``"berniw 4, bt 1"`` -> drivers (module and index of stock robots)."""
    if not text:
        return ()
    out = []
    for part in text.split(","):
        bits = part.split()
        if len(bits) != 2 or not bits[1].isdigit():
            raise ConfigError(
                f"--opponents: {part.strip()!r} is not '<robot module> <index>' (e.g. 'berniw 4')"
            )
        out.append(Driver(bits[0], int(bits[1])))
    if len(set(out)) != len(out):
        raise ConfigError(f"--opponents: a driver appears twice in {text!r}")
    return tuple(out)


@dataclass(frozen=True)
class ServeOptions:
    track: str
    port: int = 3001
    laps: int = 1
    opponents: tuple[Driver, ...] = ()
    realtime: bool = False  # SCR's real-time behaviour: wait tick_timeout_s, then last action
    tick_timeout_s: float = 0.01
    client_timeout_s: float = 10.0  # silence that ends the race (the client has stopped)
    max_time_s: float | None = None
    episodes: int | None = None  # races to serve at most (None: until one ends without restart)
    log_dir: Path | None = None  # SCR-style CSV per race: <log_dir>/episode-<k>.csv

    def __post_init__(self) -> None:
        if not 1024 <= self.port < 65536:
            raise ConfigError(f"--port {self.port}: use a port in 1024..65535 (SCR uses 3001+)")
        if self.laps < 1:
            raise ConfigError(f"--laps {self.laps}: at least 1")
        if self.client_timeout_s <= 0 or self.tick_timeout_s <= 0:
            raise ConfigError("timeouts must be > 0 s")


@dataclass
class ServedRace:
    index: int
    status: Status
    reason: str
    summary: dict[str, str] = field(default_factory=dict)
    csv: Path | None = None

    @property
    def failed(self) -> bool:
        return self.status in (Status.FAILED, Status.CONFIG_ERROR, Status.NON_FINITE)


def serve(
    opts: ServeOptions,
    cfg: TorcsConfig | None = None,
    on_ready: Callable[[str], None] | None = None,
) -> list[ServedRace]:
    """Serve races until one ends without a restart (or ``opts.episodes`` were served)."""
    cfg = cfg or load_torcs_config()
    lay = check_installed(cfg)
    info = get_track(opts.track, cfg.system.data_dir)
    if opts.log_dir is not None:
        opts.log_dir.mkdir(parents=True, exist_ok=True)
    races: list[ServedRace] = []
    while opts.episodes is None or len(races) < opts.episodes:
        k = len(races)
        race = Race(
            unique_race_name("scr", opts.track, k),
            info,
            opts.laps,
            (OUR_CAR, *opts.opponents),
            cfg.grid,
        )
        served = _serve_one(opts, cfg, lay, race, k, on_ready)
        races.append(served)
        log.info("race %d: %s (%s)", k, served.status.label, served.reason)
        if served.status != Status.RESTART:
            break
    return races


def _serve_one(
    opts: ServeOptions,
    cfg: TorcsConfig,
    lay: Layout,
    race: Race,
    k: int,
    on_ready: Callable[[str], None] | None,
) -> ServedRace:
    csv = None if opts.log_dir is None else opts.log_dir / f"episode-{k}.csv"
    with run_dir(cfg, race) as rd:
        settings = settings_from_config(
            cfg,
            rd.summary,
            scr_port=opts.port,
            scr_realtime=opts.realtime,
            scr_tick_timeout_s=opts.tick_timeout_s,
            scr_wait_s=0.0,
            controller_timeout_s=opts.client_timeout_s,
            offtrack_trackpos=NO_END,
            stuck_seconds=0.0,
            max_time_s=opts.max_time_s,
            log_csv=csv,
        )
        prepare(rd, lay, race, cfg.car, settings)
        with TorcsProcess(cfg, lay, rd) as proc:
            proc.start()
            _wait_ready(proc, cfg.timeouts.startup_s)
            if on_ready is not None:
                on_ready(
                    f"SCR server on 127.0.0.1:{opts.port}, track {race.track.name}, "
                    f"{opts.laps} lap(s), {len(race.opponents)} opponent(s), "
                    f"{'real time' if opts.realtime else 'synchronous'}: waiting for a client"
                )
            while proc.poll() is None:
                time.sleep(0.05)
            try:
                status, reason = episode_status(proc, rd.summary, None)
            except SimulatorFailedError as exc:
                status, reason = Status.FAILED, str(exc)
                rd.keep = True
            summary = read_summary(rd.summary)
    return ServedRace(
        k, status, reason, summary, csv if csv is not None and csv.exists() else None
    )


def _wait_ready(proc: TorcsProcess, timeout_s: float) -> None:
    """Until the robot listens (its console says so); SimulatorFailedError if the simulator
    ends or stays silent first (a port in use, a bad setting: the robot says which)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        text = proc.rd.console.read_text(errors="replace") if proc.rd.console.exists() else ""
        if READY in text:
            return
        if "config error" in text or proc.poll() is not None:
            time.sleep(0.2)  # let it write its reason
            proc.kill()
            raise SimulatorFailedError(f"the SCR server did not start: {proc.console_tail(3)}")
        time.sleep(0.02)
    proc.kill()
    raise SimulatorFailedError(f"the SCR server did not start within {timeout_s:g} s")


def describe(races: Sequence[ServedRace]) -> str:
    lines = []
    for r in races:
        s = r.summary
        lines.append(
            f"race {r.index}: {r.status.label} ({r.reason}); laps {s.get('laps', '?')}, "
            f"distRaced {s.get('dist_raced', '?')} m, ticks {s.get('ticks', '?')}, "
            f"damage {s.get('damage', '?')}" + (f", log {r.csv}" if r.csv else "")
        )
    return "\n".join(lines)
