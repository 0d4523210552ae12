"""ingest_torcs: raw driving logs -> one canonical table (one row per 20 ms robot tick).

Two raw formats, both laid out ``<scenario>/<track>/episode-<k>.<ext>`` under a source folder:

- ``scr_csv``: the SCR-style CSV of the authors' data and of ``collect_torcs`` (79 columns with
  the authors' header names exactly, leading spaces included; a header-less file is mapped by
  position, a header that names other columns is refused). An optional ``manifest.csv`` (the
  collection's) gives each episode's steering-noise level.
- ``bridge``: the bridge's own tick logs (:func:`write_bridge_log`): the 79 SCR values with
  their canonical names plus the race time and laps the robot reports.

The table has the identifiers of :data:`pernn.steering.columns.ID_COLUMNS`, ``time_s`` (race
time, s; for CSVs, which only have the lap time, ``curLapTime`` plus the completed laps' times),
``lap``, ``steer_noise_std`` and the 79 canonical SCR columns (:data:`columns.SCR_NAMES`).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import io
from pernn.errors import DataError, SimulatorError
from pernn.steering import columns as sc
from pernn.steering.config import IngestConfig, SourceConfig
from pernn.torcs import scr
from pernn.torcs.bridge import V_LAPS, V_PREV_APPLIED, V_TIME
from pernn.torcs.episode import EpisodeLog

log = logging.getLogger(__name__)

EPISODE_FILE = re.compile(r"episode-(\d+)\.(csv|parquet)$")
BRIDGE_EXTRAS = ["time_s", "lap", "pos_x", "pos_y", "yaw"] + [
    f"applied_{n}" for n in sc.SCR_NAMES[74:79]
]
"""Columns of a bridge log after the 79 SCR values (the robot's extra values, in order)."""


@dataclass(frozen=True)
class RawFile:
    path: Path
    relpath: str
    format: str
    scenario: str
    track: str
    episode: int


def find_files(source: SourceConfig) -> list[RawFile]:
    """Every episode file of a source folder, sorted (scenario, track, episode)."""
    root = Path(source.path)
    if not root.is_dir():
        raise DataError(root, "raw log folder not found (did collect_torcs run?)")
    ext = "csv" if source.format == "scr_csv" else "parquet"
    found = []
    for path in sorted(root.glob(f"*/*/episode-*.{ext}")):
        m = EPISODE_FILE.search(path.name)
        if m is None:
            continue
        rel = path.relative_to(root)
        found.append(
            RawFile(path, str(rel), source.format, rel.parts[0], rel.parts[1], int(m.group(1)))
        )
    if not found:
        raise DataError(root, "no episode files", expected=f"<scenario>/<track>/episode-<k>.{ext}")
    return found


def header_kind(path: Path) -> str:
    """``exact`` (the authors' names, spaces included), ``stripped`` (same names without the
    leading spaces) or ``none`` (no header: mapped by position); anything else is refused."""
    with open(path, encoding="utf-8") as fh:
        first = fh.readline().rstrip("\r\n")
    names = first.split(",")
    if names == scr.COLUMNS:
        return "exact"
    if [n.strip() for n in names] == [c.strip() for c in scr.COLUMNS]:
        return "stripped"
    try:
        [float(v) for v in names]
    except ValueError:
        known = {c.strip() for c in scr.COLUMNS}
        unknown = [n for n in names if n.strip() not in known]
        missing = [c for c in scr.COLUMNS if c.strip() not in {n.strip() for n in names}]
        raise DataError(
            path,
            "header does not name the SCR-style columns"
            + (f"; missing {missing[:5]}" if missing else "")
            + (f"; unknown {unknown[:5]}" if unknown else ""),
            expected=f"the {scr.N_COLUMNS} authors' header names (e.g. {scr.COLUMNS[:3]})",
        ) from None
    return "none"


def race_time(
    cur_lap_time: NDArray[np.float64], last_lap_time: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Race time and laps completed from the lap clock: at each lap completion the lap time
    restarts (it drops) and ``lastLapTime`` holds the finished lap's time.

    >>> t, lap = race_time(np.array([-0.02, 0.0, 0.02, 0.01, 0.03]),
    ...                    np.array([0.0, 0.0, 0.0, 0.03, 0.03]))
    >>> t.round(3).tolist(), lap.tolist()
    ([-0.02, 0.0, 0.02, 0.04, 0.06], [0, 0, 0, 1, 1])
    """
    drop = np.r_[False, np.diff(cur_lap_time) < 0]
    offset = np.cumsum(np.where(drop, last_lap_time, 0.0))
    return cur_lap_time + offset, np.cumsum(drop).astype(np.int64)


def read_scr_file(f: RawFile) -> tuple[pd.DataFrame, str]:
    kind = header_kind(f.path)
    raw = scr.read_csv(f.path)
    frame = raw.rename(columns=sc.CSV_TO_CANONICAL)
    t, lap = race_time(frame["curLapTime"].to_numpy(), frame["lastLapTime"].to_numpy())
    frame.insert(0, sc.TIME, t)
    frame.insert(1, sc.LAP, lap)
    return frame, kind


def read_bridge_file(f: RawFile) -> tuple[pd.DataFrame, str]:
    df = io.read_parquet(f.path)
    need = [*sc.SCR_NAMES, "time_s", "lap"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise DataError(
            f.path,
            f"bridge log lacks {len(missing)} columns, e.g. {missing[:5]}",
            expected="a log written by write_bridge_log",
        )
    frame = df[[sc.TIME, sc.LAP, *sc.SCR_NAMES]].astype(np.float64)
    frame[sc.LAP] = frame[sc.LAP].fillna(0).astype(np.int64)
    return frame, "bridge"


def bridge_frame(values: NDArray[np.float64]) -> pd.DataFrame:
    """A bridge tick array (n, 89) as a frame with :data:`columns.SCR_NAMES` + extras."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != V_PREV_APPLIED + 5:
        raise DataError(None, f"bridge values need {V_PREV_APPLIED + 5} columns, got {arr.shape}")
    assert V_TIME == scr.N_COLUMNS and V_LAPS == V_TIME + 1
    return pd.DataFrame(arr, columns=[*sc.SCR_NAMES, *BRIDGE_EXTRAS])


def write_bridge_log(ep: EpisodeLog, path: str | Path) -> Path:
    """Save a bridge episode's ticks (``EpisodeLog.values``) as a bridge log."""
    if ep.values is None:
        raise ValueError("this episode kept no ticks (host mode writes an SCR CSV instead)")
    return io.write_parquet(bridge_frame(ep.values), path)


def _manifest(root: Path) -> dict[str, Mapping[str, Any]]:
    path = root / "manifest.csv"
    if not path.exists():
        return {}
    df = pd.read_csv(path, keep_default_na=False)
    need = {"file", "category", "steer_noise_std"}
    if not need <= set(df.columns):
        raise DataError(path, f"manifest lacks {sorted(need - set(df.columns))}")
    return {str(r["file"]): r for r in df.to_dict("records") if r["file"]}


def _categories(data_dir: Path | None) -> dict[str, str]:
    if data_dir is None:
        return {}
    from pernn.torcs.tracks import installed_tracks

    try:
        return {name: t.category for name, t in installed_tracks(data_dir).items()}
    except SimulatorError:  # no TORCS here: categories must come from a manifest
        return {}


def ingest(
    cfg: IngestConfig,
    data_dir: Path | None = None,
    categories: Mapping[str, str] | None = None,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read every source into the canonical table; return it with a report (file and row
    counts per scenario and header kind). A track's category comes from the manifest beside
    the logs, else from ``categories``, else from the tracks installed under ``data_dir``."""
    categories = {**_categories(data_dir), **(categories or {})}
    jobs: list[tuple[RawFile, Mapping[str, Any]]] = []
    for source in cfg.sources:
        manifest = _manifest(Path(source.path)) if source.format == "scr_csv" else {}
        jobs += [(f, manifest.get(f.relpath, {})) for f in find_files(source)]

    files = pd.Series([f.relpath for f, _ in jobs])
    ids = pd.Series([f"{f.scenario}/{f.track}/{f.episode:03d}" for f, _ in jobs])
    clash = ids[ids.duplicated(keep=False)]
    if len(clash):
        raise DataError(
            None,
            "the same episode id comes from several files",
            column=sc.EPISODE_ID,
            examples=[
                f"{i} ({f})" for i, f in zip(clash[:4], files[clash.index[:4]], strict=True)
            ],
            expected="one file per <scenario>/<track>/episode-<k> over all sources",
        )

    def category_of(f: RawFile, meta: Mapping[str, Any]) -> str:
        category = str(meta.get("category") or categories.get(f.track, ""))
        if not category:
            raise DataError(
                f.path,
                f"unknown track category for {f.track!r}",
                expected="a manifest.csv beside the logs or an installed TORCS track",
            )
        return category

    def read(job: tuple[RawFile, Mapping[str, Any]]) -> tuple[pd.DataFrame, str]:
        f, _ = job
        return read_scr_file(f) if f.format == "scr_csv" else read_bridge_file(f)

    with ThreadPoolExecutor(max(1, cfg.workers)) as pool:
        results = list(pool.map(read, jobs))
    lengths = np.array([len(frame) for frame, _ in results])
    per_file = pd.DataFrame(
        {
            sc.SOURCE: [f.relpath for f, _ in jobs],
            sc.FORMAT: [f.format for f, _ in jobs],
            sc.SCENARIO: [f.scenario for f, _ in jobs],
            sc.TRACK: [f.track for f, _ in jobs],
            sc.CATEGORY: [category_of(f, m) for f, m in jobs],
            sc.EPISODE: np.array([f.episode for f, _ in jobs], dtype=np.int32),
            sc.EPISODE_ID: ids.to_list(),
            sc.NOISE: [_number(m.get("steer_noise_std")) for _, m in jobs],
        }
    )
    for col in (sc.SOURCE, sc.FORMAT, sc.SCENARIO, sc.TRACK, sc.CATEGORY, sc.EPISODE_ID):
        per_file[col] = per_file[col].astype("category")
    rows = np.repeat(np.arange(len(jobs)), lengths)
    id_cols = per_file.iloc[rows].reset_index(drop=True)
    id_cols.insert(
        id_cols.columns.get_loc(sc.EPISODE_ID) + 1,
        sc.TICK,
        np.concatenate([np.arange(n, dtype=np.int32) for n in lengths]),
    )
    values = pd.concat([frame for frame, _ in results], ignore_index=True)
    table = pd.concat([id_cols, values], axis=1)
    headers = pd.Series([kind for _, kind in results]).value_counts()
    report = summary(table, {str(k): int(v) for k, v in headers.items()})
    log.info(
        "ingested %d files, %d rows (%s)",
        report["files"],
        report["rows"],
        ", ".join(f"{k}: {v['rows']}" for k, v in report["by_scenario"].items()),
    )
    return table, report


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def summary(table: pd.DataFrame, headers: Mapping[str, int]) -> dict[str, Any]:
    ids = table[[sc.SCENARIO, sc.TRACK, sc.CATEGORY, sc.EPISODE_ID]]
    return {
        "files": int(table[sc.SOURCE].nunique()),
        "rows": len(table),
        "tracks": int(table[sc.TRACK].nunique()),
        "headers": dict(headers),
        "by_scenario": {
            str(k): {
                "rows": len(g),
                "episodes": int(g[sc.EPISODE_ID].nunique()),
                "tracks": int(g[sc.TRACK].nunique()),
            }
            for k, g in ids.groupby(sc.SCENARIO, observed=True)
        },
        "by_category": {
            str(k): int(g[sc.TRACK].nunique()) for k, g in ids.groupby(sc.CATEGORY, observed=True)
        },
    }


def run(cfg: IngestConfig, out: Path, data_dir: Path | None = None) -> dict[str, Any]:
    table, report = ingest(cfg, data_dir)
    io.write_parquet(table, out)
    return report


__all__: Sequence[str] = ["BRIDGE_EXTRAS", "ingest", "race_time", "write_bridge_log"]
