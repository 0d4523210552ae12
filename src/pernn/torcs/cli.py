"""``pernn torcs ...``: set up TORCS, list tracks, drive one episode, serve SCR clients, run the
collection."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from pernn.errors import PernnError

app = typer.Typer(help="Real TORCS in the loop (docs/torcs.md).", no_args_is_help=True)


class PolicyName(StrEnum):
    expert = "expert"  # the hosted stock robot, recorded in C++ (host mode)
    centre = "centre"  # Python centre-line follower over the bridge
    steer_left = "steer-left"  # drives off the road to the left
    steer_right = "steer-right"


def _fail(exc: PernnError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(1)


@app.command()
def setup(
    keep_source: Annotated[bool, typer.Option(help="keep the 394 MB source tarball")] = False,
) -> None:
    """Headers, robot build, local TORCS dirs (idempotent; what `make torcs` runs)."""
    from pernn.logs import setup_logging
    from pernn.torcs.config import load_torcs_config
    from pernn.torcs.install import install

    setup_logging()
    try:
        lay = install(load_torcs_config(), keep_source=keep_source)
    except PernnError as exc:
        _fail(exc)
    typer.echo(f"TORCS ready: {lay.root}")


@app.command()
def tracks() -> None:
    """The installed tracks: category, length, width."""
    from pernn.torcs.config import load_torcs_config
    from pernn.torcs.tracks import installed_tracks, track_geometry

    cfg = load_torcs_config()
    try:
        found = installed_tracks(cfg.system.data_dir)
    except PernnError as exc:
        _fail(exc)
    typer.echo(f"{'track':14s} {'category':8s} {'length m':>9s} {'width m':>8s}  own grid")
    for name, info in found.items():
        g = track_geometry(info.xml)
        grid = "yes" if g.own_grid else ""
        typer.echo(f"{name:14s} {info.category:8s} {g.total_length:9.1f} {g.width:8.1f}  {grid}")
    typer.echo(f"{len(found)} tracks")


@app.command()
def drive(
    track: Annotated[str, typer.Argument(help="a track name (see `pernn torcs tracks`)")],
    policy: Annotated[PolicyName, typer.Option(help="who drives")] = PolicyName.expert,
    scenario: Annotated[
        str, typer.Option(help="empty, traffic, or a params scenario (D1, D2)")
    ] = "empty",
    seed: int = 0,
    max_distance: Annotated[float | None, typer.Option(help="end after this many m")] = None,
    max_time: Annotated[float | None, typer.Option(help="end after this race time, s")] = None,
    speed: Annotated[float, typer.Option(help="target of the Python policies, km/h")] = 80.0,
    csv: Annotated[Path | None, typer.Option(help="write the SCR-style log here")] = None,
    protocol: Annotated[
        str, typer.Option(help="how a Python policy talks to the robot: binary or scr")
    ] = "binary",
) -> None:
    """Drive one episode and print how it ended (exit 1 when the episode failed)."""
    from pernn.logs import setup_logging
    from pernn.torcs import policies
    from pernn.torcs.episode import run_episode, run_expert

    setup_logging()
    try:
        if policy is PolicyName.expert:
            ep = run_expert(
                track, scenario, seed, log_csv=csv, max_distance=max_distance, max_time=max_time
            )
        else:
            pol: dict[PolicyName, policies.Policy] = {
                PolicyName.centre: policies.CentreLine(speed),
                PolicyName.steer_left: policies.SteerHard(1.0),
                PolicyName.steer_right: policies.SteerHard(-1.0),
            }
            ep = run_episode(
                track,
                pol[policy],
                scenario,
                seed,
                max_distance,
                max_time,
                log_csv=csv,
                protocol=protocol,
            )
    except PernnError as exc:
        _fail(exc)
    for key, value in ep.manifest_row().items():
        typer.echo(f"{key:18s} {value}")
    typer.echo(f"{'ticks_per_s':18s} {ep.ticks_per_s:.0f}")
    if ep.failed:
        typer.echo(f"error: the episode failed: {ep.reason}", err=True)
        raise typer.Exit(1)


@app.command()
def serve(
    track: Annotated[str, typer.Option(help="a track name (see `pernn torcs tracks`)")],
    port: Annotated[int, typer.Option(help="UDP port on 127.0.0.1 (SCR: 3001)")] = 3001,
    laps: Annotated[int, typer.Option(help="laps of the race")] = 1,
    opponents: Annotated[
        str | None, typer.Option(help="stock robots, e.g. 'berniw 4, berniw 5'")
    ] = None,
    realtime: Annotated[
        bool, typer.Option(help="SCR's real-time mode: a late action -> the last one again")
    ] = False,
    tick_timeout: Annotated[float, typer.Option(help="real-time wait per tick, s")] = 0.01,
    client_timeout: Annotated[
        float, typer.Option(help="client silence that ends the race, s")
    ] = 10.0,
    max_time: Annotated[float | None, typer.Option(help="end after this race time, s")] = None,
    episodes: Annotated[
        int | None, typer.Option(help="races to serve at most (restarts included)")
    ] = None,
    log_dir: Annotated[
        Path | None, typer.Option(help="write each race's SCR-style CSV log here")
    ] = None,
) -> None:
    """Headless TORCS with an SCR-served car: any SCR client (snakeoil, gym_torcs) drives it.

    Synchronous by default (the simulator waits for each action: a client sees every tick and
    a run is deterministic). A client's meta 1 restarts the race; Ctrl-C stops everything."""
    from pernn.logs import setup_logging
    from pernn.torcs import serve as serve_mod

    setup_logging()
    try:
        opts = serve_mod.ServeOptions(
            track=track,
            port=port,
            laps=laps,
            opponents=serve_mod.parse_opponents(opponents),
            realtime=realtime,
            tick_timeout_s=tick_timeout,
            client_timeout_s=client_timeout,
            max_time_s=max_time,
            episodes=episodes,
            log_dir=log_dir,
        )
        races = serve_mod.serve(opts, on_ready=lambda m: typer.echo(m))
    except PernnError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        typer.echo("stopped (Ctrl-C); the simulator is stopped too", err=True)
        raise typer.Exit(130) from None
    typer.echo(serve_mod.describe(races))
    if races[-1].failed:
        typer.echo(f"error: {races[-1].reason}", err=True)
        raise typer.Exit(1)


@app.command()
def collect(
    out_dir: Annotated[Path | None, typer.Option(help="default: collect_torcs.out_dir")] = None,
    report: Annotated[Path | None, typer.Option(help="also write the summary JSON")] = None,
) -> None:
    """Run the D1/D2 expert collection (the collect_torcs stage)."""
    from pernn import io
    from pernn.logs import setup_logging
    from pernn.torcs import collect as collect_mod
    from pernn.torcs.config import load_collect_config, load_torcs_config

    setup_logging()
    try:
        manifest = collect_mod.collect(load_collect_config(), load_torcs_config(), out_dir)
    except PernnError as exc:
        _fail(exc)
    summary = collect_mod.summary(manifest, manifest.attrs.get("wall_s"))
    if report is not None:
        io.write_json(summary, report)
    typer.echo(collect_mod.expert_table(manifest).to_string(index=False))
    typer.echo(
        f"{summary['episodes']} episodes, {summary['ticks']} ticks, {summary['failed']} failed"
    )
