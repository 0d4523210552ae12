"""ingest_torcs: raw driving logs -> one canonical table (one row per 20 ms robot tick).

Two raw formats, both laid out ``<scenario>/<track>/episode-<k>.<ext>`` under a source folder:

- ``scr_csv``: the SCR-style CSV of the authors' data and of ``collect_torcs`` (79 columns with
  the authors' header names exactly, leading spaces included, or without them; a header-less
  file is mapped by position, a header that names other columns is refused unless the source
  has a column map). An optional ``manifest.csv`` (the collection's) gives each episode's
  steering-noise level.
- ``bridge``: the bridge's own tick logs (:func:`write_bridge_log`): the 79 SCR values with
  their canonical names plus the race time and laps the robot reports.

**Logs of other groups** (``scr_csv`` sources with ``columns``, params ``ingest_torcs``): other
names, another order, a subset of the columns, with or without a header.

- ``columns: {<canonical name>: <their column>, ...}`` (as ``flux_sites.<site>.columns``): a
  file with a header; every canonical column not in the map is looked up in the header by the
  authors' name, then by the canonical name, then by the authors' name without its leading
  spaces. Header columns nothing maps are ignored (and counted in the report).
- ``columns: [<canonical name, sensor group or null>, ...]``: one entry per field, by position
  (``track`` = the 19 finders, null = skip the field); a header line, if any, is skipped.
- ``scenario`` / ``track``: when the folder layout does not give them, the files sit one level
  (or, with both, zero levels) below the source folder. ``category``: the tracks' category
  when no manifest says it (else the installed TORCS track's).

A column a log lacks is **absent**: NaN in the table, never invented. The race time needs the
lap clock (``curLapTime``; ``lastLapTime`` from the first lap change on): without it ``time_s``
and ``lap`` are absent too. The report lists the absent columns per source
(``absent_columns``, only when there are), and so does ``table.attrs``
(:data:`~pernn.steering.columns.ABSENT_ATTR`, kept in the parquet), from which validate_torcs,
clean_torcs and split_steering name what they cannot compute (:func:`columns.require_recorded`).

File names: ``episode-<k>.<ext>`` is episode k; other names are numbered 0, 1, ... in name
order within their scenario and track. A ``<name>.part`` file is an episode the robot did not
close (it renames the log on a clean close): it is skipped with a warning and counted in the
report (``incomplete``). A file cut short without a ``.part`` name is refused, naming the line.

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
from pernn.errors import ConfigError, DataError, SimulatorError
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
    source: int = 0  # index into IngestConfig.sources


@dataclass(frozen=True)
class Layout:
    """How the files of one ``scr_csv`` source map to the canonical columns: ``None`` for
    both = the authors' 79 columns (strict); ``names`` = canonical -> header name (the rest by
    the authors' or canonical names); ``positions`` = a canonical name (or None) per field."""

    where: str  # "ingest_torcs.sources[<i>]", for messages
    names: Mapping[str, str] | None = None
    positions: Sequence[str | None] | None = None

    @staticmethod
    def of(source: SourceConfig, index: int) -> Layout:
        where = f"ingest_torcs.sources[{index}]"
        spec = source.columns
        if spec is None:
            return Layout(where)
        if source.format != "scr_csv":
            raise ConfigError(f"params.yaml: {where}.columns: only scr_csv sources have a map")
        if isinstance(spec, Mapping):
            return Layout(where, names=sc.column_map(spec, f"{where}.columns"))
        return Layout(where, positions=sc.column_positions(spec, f"{where}.columns"))


@dataclass(frozen=True)
class FileData:
    """One log as canonical columns, with how its header was read and what it lacked."""

    frame: pd.DataFrame
    kind: str  # exact | stripped | none | mapped | positional | bridge
    absent: tuple[str, ...] = ()  # canonical columns the log did not record (NaN)
    ignored: tuple[str, ...] = ()  # the log's columns nothing maps to


def _levels(source: SourceConfig) -> list[str]:
    """The folder levels below the source folder (those params do not fix)."""
    fixed = {"scenario": source.scenario, "track": source.track}
    return [level for level, value in fixed.items() if value is None]


def _layout_text(source: SourceConfig, ext: str) -> str:
    return "/".join([*(f"<{lv}>" for lv in _levels(source)), f"episode-<k>.{ext}"])


def find_files(source: SourceConfig, index: int = 0) -> list[RawFile]:
    """Every episode file of a source folder, sorted by path (``.part`` files excluded: see
    :func:`incomplete_files`)."""
    root = Path(source.path)
    if not root.is_dir():
        raise DataError(root, "raw log folder not found (did collect_torcs run?)")
    ext = "csv" if source.format == "scr_csv" else "parquet"
    levels = _levels(source)
    found = []
    numbered: dict[tuple[str, str], int] = {}
    for path in sorted(root.glob("/".join(["*"] * len(levels) + [f"*.{ext}"]))):
        rel = path.relative_to(root)
        if not path.is_file() or rel.name == "manifest.csv":
            continue
        at = dict(zip(levels, rel.parts[:-1], strict=True))
        scenario, track = source.scenario or at["scenario"], source.track or at["track"]
        m = EPISODE_FILE.search(path.name)
        if m is not None:
            episode = int(m.group(1))
        else:  # another name: numbered in name order within its scenario and track
            episode = numbered.get((scenario, track), 0)
            numbered[(scenario, track)] = episode + 1
        found.append(RawFile(path, str(rel), source.format, scenario, track, episode, index))
    if not found:
        n_part = len(incomplete_files(source))
        raise DataError(
            root,
            "no episode files" + (f" ({n_part} incomplete .part files skipped)" if n_part else ""),
            expected=_layout_text(source, ext),
        )
    return found


def incomplete_files(source: SourceConfig) -> list[Path]:
    """The ``<name>.part`` logs of a source: episodes the robot did not close (it renames its
    log on a clean close), at the depth of the episode files."""
    root = Path(source.path)
    pattern = "/".join(["*"] * len(_levels(source)) + ["*.part"])
    return [p for p in sorted(root.glob(pattern)) if p.is_file()] if root.is_dir() else []


def header_kind(raw: scr.RawCsv) -> str:
    """``exact`` (the authors' names, spaces included), ``stripped`` (same names without the
    leading spaces) or ``none`` (no header: mapped by position); anything else is refused."""
    names = raw.header
    if names is None:
        return "none"
    if names == scr.COLUMNS:
        return "exact"
    if [n.strip() for n in names] == scr.STRIPPED:
        return "stripped"
    known = set(scr.STRIPPED)
    unknown = [n for n in names if n.strip() not in known]
    missing = [c for c in scr.COLUMNS if c.strip() not in {n.strip() for n in names}]
    raise DataError(
        raw.path,
        "header does not name the SCR-style columns"
        + (f"; missing {missing[:5]}" if missing else "")
        + (f"; unknown {unknown[:5]}" if unknown else ""),
        expected=f"the {scr.N_COLUMNS} authors' header names (e.g. {scr.COLUMNS[:3]}), or a "
        "column map in ingest_torcs.sources[].columns",
    )


def race_time(
    cur_lap_time: NDArray[np.float64], last_lap_time: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Race time and laps completed from the lap clock: at each lap completion the lap time
    restarts (it drops) and ``lastLapTime`` holds the finished lap's time (NaN where unknown:
    the race time is then NaN from that lap on).

    >>> t, lap = race_time(np.array([-0.02, 0.0, 0.02, 0.01, 0.03]),
    ...                    np.array([0.0, 0.0, 0.0, 0.03, 0.03]))
    >>> t.round(3).tolist(), lap.tolist()
    ([-0.02, 0.0, 0.02, 0.04, 0.06], [0, 0, 0, 1, 1])
    """
    drop = np.r_[False, np.diff(cur_lap_time) < 0]
    offset = np.cumsum(np.where(drop, last_lap_time, 0.0))
    return cur_lap_time + offset, np.cumsum(drop).astype(np.int64)


def _strict(raw: scr.RawCsv) -> FileData:
    """The authors' 79 columns (exact or stripped header, or none)."""
    kind = header_kind(raw)
    if raw.n_fields != scr.N_COLUMNS:
        raise DataError(
            raw.path,
            f"rows have {raw.n_fields} fields",
            expected=f"{scr.N_COLUMNS} (the SCR-style layout), or a column map in "
            "ingest_torcs.sources[].columns",
        )
    frame = raw.values
    frame.columns = pd.Index(sc.SCR_NAMES)
    return FileData(frame, kind)


def _find(header: Sequence[str], name: str, path: Path) -> int | None:
    """The position of ``name`` in ``header`` (exactly, else without leading and trailing
    spaces); a name found twice is ambiguous."""
    for names, want in ((list(header), name), ([h.strip() for h in header], name.strip())):
        hits = [i for i, h in enumerate(names) if h == want]
        if len(hits) > 1:
            raise DataError(
                path,
                f"the header names {want!r} {len(hits)} times",
                expected="each column once (map the ones meant in ingest_torcs.sources[].columns)",
            )
        if hits:
            return hits[0]
    return None


def _by_name(raw: scr.RawCsv, layout: Layout) -> dict[str, int]:
    """canonical column -> field position, from a header and the source's map."""
    header = raw.header
    if header is None:
        raise DataError(
            raw.path,
            f"no header line: the column names of {layout.where}.columns cannot be found",
            expected="a header, or columns as a list of canonical names by position",
        )
    if len(header) != raw.n_fields:
        raise DataError(
            raw.path,
            f"the header names {len(header)} columns, the rows have {raw.n_fields} fields",
            expected="one header name per field",
        )
    names = layout.names or {}
    found: dict[str, int] = {}
    for canonical, theirs in names.items():
        i = _find(header, theirs, raw.path)
        if i is None:
            raise DataError(
                raw.path,
                f"column {theirs!r} ({layout.where}.columns.{canonical}) is not in the header",
                expected=f"one of the header's columns: {', '.join(header[:8])}, ...",
            )
        found[canonical] = i
    used = set(found.values())
    for canonical, authors in zip(sc.SCR_NAMES, scr.COLUMNS, strict=True):
        if canonical in found:
            continue
        exact = [i for i, h in enumerate(header) if h in (authors, canonical) and i not in used]
        i = exact[0] if len(exact) == 1 else _find(header, authors, raw.path)
        if i is not None and i not in used:
            found[canonical] = i
            used.add(i)
    return found


def _mapped(raw: scr.RawCsv, layout: Layout) -> FileData:
    """A foreign log through the source's column map (names or positions)."""
    if layout.positions is not None:
        if raw.n_fields != len(layout.positions):
            raise DataError(
                raw.path,
                f"rows have {raw.n_fields} fields, {layout.where}.columns lists "
                f"{len(layout.positions)}",
                expected="one entry per field (null for a field to skip)",
            )
        found = {c: i for i, c in enumerate(layout.positions) if c is not None}
        kind, ignored = "positional", []
    else:
        found = _by_name(raw, layout)
        kind = "mapped"
        used = set(found.values())
        ignored = [h for i, h in enumerate(raw.header or []) if i not in used]
    values = np.full((len(raw.values), scr.N_COLUMNS), np.nan)
    for canonical, i in found.items():
        values[:, sc.INDEX[canonical]] = raw.values[i].to_numpy(dtype=np.float64)
    frame = pd.DataFrame(values, columns=sc.SCR_NAMES)
    absent = tuple(c for c in sc.SCR_NAMES if c not in found)
    return FileData(frame, kind, absent, tuple(ignored))


def read_scr_file(f: RawFile, layout: Layout | None = None) -> FileData:
    """One SCR-style CSV as canonical columns plus ``time_s`` and ``lap`` (first)."""
    raw = scr.read_raw(f.path)
    layout = layout or Layout("ingest_torcs.sources[]")
    data = (
        _strict(raw) if layout.names is None and layout.positions is None else _mapped(raw, layout)
    )
    frame = data.frame
    absent = data.absent
    if "curLapTime" in absent:  # no lap clock: no race time, no lap count
        t = np.full(len(frame), np.nan)
        lap: NDArray[Any] = np.full(len(frame), np.nan)
        absent = (*absent, sc.TIME, sc.LAP)
    else:
        t, lap = race_time(frame["curLapTime"].to_numpy(), frame["lastLapTime"].to_numpy())
    frame.insert(0, sc.TIME, t)
    frame.insert(1, sc.LAP, lap)
    return FileData(frame, data.kind, absent, data.ignored)


def read_bridge_file(f: RawFile) -> FileData:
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
    return FileData(frame, "bridge")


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
    counts per scenario and header kind; absent and ignored columns per source, skipped
    incomplete files, when there are). A track's category comes from the manifest beside the
    logs, else from the source's ``category``, else from ``categories``, else from the tracks
    installed under ``data_dir``."""
    categories = {**_categories(data_dir), **(categories or {})}
    layouts = [Layout.of(source, i) for i, source in enumerate(cfg.sources)]
    jobs: list[tuple[RawFile, Mapping[str, Any]]] = []
    incomplete: list[str] = []
    for i, source in enumerate(cfg.sources):
        manifest = _manifest(Path(source.path)) if source.format == "scr_csv" else {}
        jobs += [(f, manifest.get(f.relpath, {})) for f in find_files(source, i)]
        for path in incomplete_files(source):
            log.warning("%s: an incomplete episode (the robot did not close it): skipped", path)
            incomplete.append(str(path))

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
        given = cfg.sources[f.source].category
        listed = str(meta.get("category") or "")
        if given and listed and listed != given:
            raise DataError(
                f.path,
                f"the manifest says category {listed!r}, "
                f"ingest_torcs.sources[{f.source}].category {given!r}",
                expected="one category per track",
            )
        category = listed or given or categories.get(f.track, "")
        if not category:
            raise DataError(
                f.path,
                f"unknown track category for {f.track!r}",
                expected="a manifest.csv beside the logs, an installed TORCS track or "
                f"ingest_torcs.sources[{f.source}].category",
            )
        return category

    def read(job: tuple[RawFile, Mapping[str, Any]]) -> FileData:
        f, _ = job
        if f.format == "scr_csv":
            return read_scr_file(f, layouts[f.source])
        return read_bridge_file(f)

    with ThreadPoolExecutor(max(1, cfg.workers)) as pool:
        results = list(pool.map(read, jobs))
    lengths = np.array([len(r.frame) for r in results])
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
    values = pd.concat([r.frame for r in results], ignore_index=True)
    table = pd.concat([id_cols, values], axis=1)
    headers = pd.Series([r.kind for r in results]).value_counts()
    report = summary(table, {str(k): int(v) for k, v in headers.items()})
    absent = _per_source(cfg, jobs, results, "absent", [*sc.SCR_NAMES, sc.TIME, sc.LAP])
    ignored = _per_source(cfg, jobs, results, "ignored")
    if absent:
        report["absent_columns"] = absent
        table.attrs[sc.ABSENT_ATTR] = absent
        for folder, cols in absent.items():
            log.warning("%s: the logs do not record %s (left missing)", folder, sc.compact(cols))
    if ignored:
        report["ignored_columns"] = ignored
    if incomplete:
        report["incomplete"] = {"files": len(incomplete), "skipped": incomplete}
    log.info(
        "ingested %d files, %d rows (%s)",
        report["files"],
        report["rows"],
        ", ".join(f"{k}: {v['rows']}" for k, v in report["by_scenario"].items()),
    )
    return table, report


def _per_source(
    cfg: IngestConfig,
    jobs: Sequence[tuple[RawFile, Any]],
    results: Sequence[FileData],
    field: str,
    order: Sequence[str] | None = None,
) -> dict[str, list[str]]:
    """source folder -> the columns (absent or ignored) of any of its files, in ``order``."""
    out: dict[str, list[str]] = {}
    for (f, _), r in zip(jobs, results, strict=True):
        cols = getattr(r, field)
        if cols:
            key = str(cfg.sources[f.source].path)
            out[key] = list(dict.fromkeys([*out.get(key, []), *cols]))
    if order is not None:
        rank = {c: i for i, c in enumerate(order)}
        out = {k: sorted(v, key=lambda c: rank.get(c, len(rank))) for k, v in out.items()}
    return out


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
