"""Expert demonstrations: D1 (empty road) and D2 (traffic) on every installed track.

Each episode is one TORCS race in which the bridge robot hosts the stock expert (params
``torcs.expert``, berniw 3 by default) and writes the SCR-style CSV itself, at simulator speed.
Output (one DVC output folder, built in a temporary sibling and swapped in when complete)::

    <out_dir>/<scenario>/<track>/episode-<k>.csv    one file per episode (79 SCR columns)
    <out_dir>/manifest.csv                          one row per episode: status, reason, ...

Both are deterministic (berniw and the simulator are; the noise and traffic come from the seed),
so a rerun reproduces the same files; wall times go to the metrics report only.

Episode ``k`` of a scenario uses seed ``collect_torcs.seed + k``; the seed draws the traffic
(how many opponents, which, and our grid slot) and the steering noise of the noisy episodes.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from pernn import io
from pernn.errors import ConfigError, SimulatorError
from pernn.torcs.config import CollectConfig, TorcsConfig
from pernn.torcs.episode import EpisodeLog, run_expert
from pernn.torcs.install import check_installed
from pernn.torcs.race import Scenario
from pernn.torcs.tracks import TrackInfo, installed_tracks, track_geometry

log = logging.getLogger(__name__)

MANIFEST = "manifest.csv"


@dataclass(frozen=True)
class Job:
    scenario: Scenario
    track: TrackInfo
    episode: int
    seed: int
    relpath: Path  # CSV path relative to the output folder
    cost: float  # rough wall-time estimate, for scheduling the longest first


def plan(cfg: CollectConfig, tcfg: TorcsConfig) -> list[Job]:
    """Every (scenario, track, episode) of the collection, longest first."""
    tracks = installed_tracks(tcfg.system.data_dir)
    if cfg.tracks != "all":
        unknown = sorted(set(cfg.tracks) - set(tracks))
        if unknown:
            raise SimulatorError(
                f"collect_torcs.tracks: unknown track(s) {unknown}; installed: {', '.join(tracks)}"
            )
        tracks = {name: tracks[name] for name in cfg.tracks}
    if not cfg.scenarios:
        raise ConfigError("collect_torcs.scenarios is empty")
    jobs = []
    for name, sc_cfg in cfg.scenarios.items():
        scenario = Scenario.from_config(name, sc_cfg)
        for track in tracks.values():
            length = track_geometry(track.xml).total_length
            for k in range(sc_cfg.episodes):
                cost = length * scenario.laps * (1 + sum(scenario.opponents) / 2)
                rel = Path(name) / track.name / f"episode-{k:03d}.csv"
                jobs.append(Job(scenario, track, k, cfg.seed + k, rel, cost))
    return sorted(jobs, key=lambda j: -j.cost)


def run_job(job: Job, out_dir: Path, cfg: CollectConfig, tcfg: TorcsConfig) -> EpisodeLog:
    csv = out_dir / job.relpath
    csv.parent.mkdir(parents=True, exist_ok=True)
    ep = run_expert(
        job.track.name,
        job.scenario,
        job.seed,
        episode=job.episode,
        log_csv=csv,
        max_time=cfg.max_time_s,
        cfg=tcfg,
    )
    if ep.failed and csv.exists():  # never leave a truncated log in the raw data
        csv.unlink()
        ep.csv = None
    else:
        ep.csv = job.relpath if csv.exists() else None
    return ep


def collect(
    cfg: CollectConfig, tcfg: TorcsConfig, out_dir: Path | None = None, progress: bool = True
) -> pd.DataFrame:
    """Run the whole collection into ``out_dir`` (atomically); return the manifest."""
    out_dir = Path(out_dir or cfg.out_dir)
    check_installed(tcfg)
    tcfg = dataclasses.replace(
        tcfg,
        termination=dataclasses.replace(tcfg.termination, offtrack_ticks=cfg.offtrack_ticks),
    )
    jobs = plan(cfg, tcfg)
    log.info(
        "collecting %d episodes (%s) on %d tracks with %d workers",
        len(jobs),
        ", ".join(f"{n}: {s.episodes}/track" for n, s in cfg.scenarios.items()),
        len({j.track.name for j in jobs}),
        cfg.workers,
    )
    t0 = time.monotonic()
    rows: list[dict[str, Any]] = []
    with io.atomic_dir(out_dir) as tmp:
        with ThreadPoolExecutor(max_workers=max(1, cfg.workers)) as pool:
            futures = [pool.submit(run_job, job, tmp, cfg, tcfg) for job in jobs]
            bar = tqdm(
                total=len(jobs),
                desc="collect_torcs",
                unit="ep",
                disable=not progress,
                mininterval=2,
            )
            for fut in as_completed(futures):
                ep = fut.result()
                row = ep.manifest_row()
                row["file"] = "" if ep.csv is None else str(ep.csv)
                del row["wall_s"]  # keep the raw data deterministic: timings go to the report
                rows.append(row)
                bar.update(1)
                bar.set_postfix_str(f"{ep.scenario} {ep.track} {ep.status.label}")
            bar.close()
        manifest = order_manifest(pd.DataFrame(rows))
        failed = manifest[manifest["status"] == "failed"]
        if len(failed) > cfg.max_failed:
            raise SimulatorError(
                f"{len(failed)} episodes failed (max_failed {cfg.max_failed}), e.g. "
                + "; ".join(f"{r.track}: {r.reason}" for r in failed.head(3).itertuples())
            )
        io.write_csv(manifest, tmp / MANIFEST, index=False)
    wall = time.monotonic() - t0
    ticks = int(manifest["ticks"].sum())
    log.info(
        "collected %d episodes, %d ticks in %.1f s (%.0f ticks/s); %d failed",
        len(manifest),
        ticks,
        wall,
        ticks / wall if wall else math.nan,
        len(failed),
    )
    manifest.attrs["wall_s"] = wall
    return manifest


def order_manifest(df: pd.DataFrame) -> pd.DataFrame:
    return df.sort_values(["scenario", "track", "episode"]).reset_index(drop=True)


def expert_clean(df: pd.DataFrame) -> pd.Series:
    """Per row: finished every lap without a single tick off the main track."""
    return (
        (df["status"] == "finished")
        & (df["laps"] >= df["laps_target"])
        & (df["offtrack_ticks"] == 0)
    )


def summary(manifest: pd.DataFrame, wall_s: float | None = None) -> dict[str, Any]:
    """Metrics for ``reports/collect_torcs.json``: counts by status and the expert's record on
    its noise-free episodes."""
    out: dict[str, Any] = {
        "episodes": len(manifest),
        "ticks": int(manifest["ticks"].sum()),
        "failed": int((manifest["status"] == "failed").sum()),
    }
    if wall_s:
        out["wall_s"] = round(wall_s, 2)
        out["ticks_per_s"] = round(out["ticks"] / wall_s, 1)
    for name, grp in manifest.groupby("scenario"):
        clean_runs = grp[grp["steer_noise_std"] == 0]
        per_track = clean_runs.groupby("track").apply(lambda g: bool(expert_clean(g).all()))
        out[str(name)] = {
            "episodes": len(grp),
            "ticks": int(grp["ticks"].sum()),
            "by_status": {str(k): int(v) for k, v in grp["status"].value_counts().items()},
            "expert_clean_tracks": int(per_track.sum()),
            "tracks": int(grp["track"].nunique()),
            "damage_total": float(grp["damage"].sum()),
        }
    return out


def expert_table(manifest: pd.DataFrame, scenario: str = "D1") -> pd.DataFrame:
    """The expert's noise-free results per track (for docs/torcs.md)."""
    df = manifest[(manifest["scenario"] == scenario) & (manifest["steer_noise_std"] == 0)]
    cols = ["track", "category", "laps", "laps_target", "status", "offtrack_ticks"]
    cols += ["max_abs_track_pos", "damage", "time_s", "distance_m"]
    return df.groupby("track", as_index=False).first()[cols]
