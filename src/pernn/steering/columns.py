"""Column names and units of the steering tables: the one place that maps the SCR-style CSV
headers (:mod:`pernn.torcs.scr`, the authors' exact names) to the canonical names used from the
ingested table on.

Canonical names are the SCR sensor names (units in :data:`pernn.torcs.scr.UNITS`); vector
sensors get a **1-based** suffix, as the CSV headers and the paper number them:
``track_1 .. track_19`` (range finder k at ``torcs.sensors.track_angles_deg[k - 1]``, metres,
-1 off track), ``opponents_1 .. opponents_36`` (sector k covers ``[-190 + 10 k, -180 + 10 k)``
degrees clockwise from the car's heading, metres, 200 = nobody), ``wheelSpinVel_1 .. _4``
(rad/s: front right, front left, rear right, rear left). The gear *sensor* is ``gear``, the
gear *command* ``gear_cmd``.

The paper's R_k and O_k (its scenario categories A, B, C) are these 1-based sensors:
``R_k = track_k`` and ``O_k = opponents_k`` (see :func:`paper_r` / :func:`paper_o`). With the
default finder fan, R_8 = -20 deg (left of straight ahead), R_10 = 0 deg, R_12 = +20 deg; O_8,
O_9, O_10 are the sectors [-110, -100), [-100, -90) and [-90, -80) deg, i.e. to the car's left.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from pernn.errors import ConfigError, DataError
from pernn.torcs import scr

# --- identifiers added by the ingest (one row per tick) ------------------------------------
SOURCE = "source"  # raw file the row came from (relative to its source folder)
FORMAT = "source_format"  # scr_csv | bridge
SCENARIO = "scenario"  # D1 (empty road) | D2 (traffic) | ...
TRACK = "track"
CATEGORY = "category"  # road | dirt | oval (TORCS's track folders)
EPISODE = "episode"  # episode number within (scenario, track)
EPISODE_ID = "episode_id"  # "<scenario>/<track>/<episode>", unique over the table
TICK = "tick"  # 0-based index of the row within its episode
TIME = "time_s"  # simulated race time, s (negative while the cars are held at the start)
LAP = "lap"  # laps completed at this tick
NOISE = "steer_noise_std"  # steering noise the expert's car drove with (labels stay clean)

ID_COLUMNS = (SOURCE, FORMAT, SCENARIO, TRACK, CATEGORY, EPISODE, EPISODE_ID, TICK)

ABSENT_ATTR = "absent_columns"
"""Key of ``table.attrs`` (kept in the parquet files): source folder -> the columns its logs did
not record (NaN in the table), as ingest_torcs found them; absent when every log has all."""

_VECTOR_PREFIX = {"opponents": "opponents", "track": "track", "wheelSpinVel": "wheelSpinVel"}
_ACTION_NAMES = {"accel": "accel", "brake": "brake", "clutch": "clutch", "gear": "gear_cmd"}


def _scr_names() -> list[str]:
    names: list[str] = []
    for sensor, (_, n) in scr.SENSORS.items():
        if n == 1:
            names.append(sensor)
        else:
            names += [f"{_VECTOR_PREFIX[sensor]}_{k}" for k in range(1, n + 1)]
    for action in scr.ACTIONS:
        names.append(_ACTION_NAMES.get(action, action))
    assert len(names) == scr.N_COLUMNS
    return names


SCR_NAMES: list[str] = _scr_names()
"""Canonical names of the 79 SCR-style columns, in the CSV (and bridge value-vector) order."""
CSV_TO_CANONICAL: dict[str, str] = dict(zip(scr.COLUMNS, SCR_NAMES, strict=True))
INDEX: dict[str, int] = {name: i for i, name in enumerate(SCR_NAMES)}
"""Canonical name -> position in the SCR row (= in :attr:`Observation.array`)."""

OPPONENTS = [f"opponents_{k}" for k in range(1, scr.N_OPPONENTS + 1)]
TRACK_FINDERS = [f"track_{k}" for k in range(1, scr.N_TRACK + 1)]
WHEEL_SPIN = [f"wheelSpinVel_{k}" for k in range(1, scr.N_WHEELS + 1)]
ANGLE, TRACK_POS, SPEED_X, DIST_RACED, DAMAGE = (
    "angle",
    "trackPos",
    "speedX",
    "distRaced",
    "damage",
)
STEER = "steer"  # the label: the expert's normalised steering command in [-1, 1], + = left

GROUPS: dict[str, list[str]] = {
    "opponents": OPPONENTS,
    "track": TRACK_FINDERS,
    "wheelSpinVel": WHEEL_SPIN,
}

# --- columns added by the feature stage ----------------------------------------------------
THETA_LABEL = "theta"  # heuristic heading of the look-ahead point, rad, + = right (finder sign)
LOOKAHEAD_LABEL = "lookahead"  # heuristic look-ahead distance, m
EMPTY_ROAD = "empty_road"  # 1 when no opponent is within range (all 36 sectors read 200 m)
SPLIT = "split"  # train | val | test | unused (by track, never by row)
SCENARIO_CATEGORY = "scenario_category"  # the paper's A, B, C or "" (see features.categorise)


def expand_features(spec: Sequence[str]) -> list[str]:
    """Feature names from params: a group name (``opponents``, ``track``, ``wheelSpinVel``)
    expands to its columns in sensor order, anything else must be a canonical column.

    >>> expand_features(["trackPos", "wheelSpinVel"])
    ['trackPos', 'wheelSpinVel_1', 'wheelSpinVel_2', 'wheelSpinVel_3', 'wheelSpinVel_4']
    """
    out: list[str] = []
    for item in spec:
        if item in GROUPS:
            out += GROUPS[item]
        elif item in INDEX:
            out.append(item)
        else:
            raise ConfigError(
                f"params.yaml: unknown steering feature {item!r}; use a sensor group "
                f"({', '.join(GROUPS)}) or a column ({', '.join(SCR_NAMES[:3])}, ...)"
            )
    dupes = sorted({c for c in out if out.count(c) > 1})
    if dupes:
        raise ConfigError(f"params.yaml: steering features listed twice: {dupes}")
    return out


def paper_r(k: int) -> str:
    """The paper's R_k: range finder k, 1-based (``R_10`` = ``track_10``, straight ahead)."""
    if not 1 <= k <= scr.N_TRACK:
        raise ValueError(f"R_k has k in 1..{scr.N_TRACK}, got {k}")
    return f"track_{k}"


def paper_o(k: int) -> str:
    """The paper's O_k: opponent sector k, 1-based (``O_9`` = ``opponents_9``)."""
    if not 1 <= k <= scr.N_OPPONENTS:
        raise ValueError(f"O_k has k in 1..{scr.N_OPPONENTS}, got {k}")
    return f"opponents_{k}"


def opponent_sector_deg(k: int) -> tuple[float, float]:
    """The angular span (degrees clockwise from the car's heading) of 1-based sector k.

    >>> opponent_sector_deg(9), opponent_sector_deg(19)
    ((-100.0, -90.0), (0.0, 10.0))
    """
    lo = -190.0 + 10.0 * k
    return lo, lo + 10.0


# --- foreign logs: column maps and columns some logs did not record ------------------------
def column_map(spec: Mapping[str, str], where: str) -> dict[str, str]:
    """A source's map ``{canonical name: column in the file}``, checked: the keys must be
    canonical SCR columns (:data:`SCR_NAMES`), no file column may feed two of them."""
    unknown = sorted(set(spec) - set(INDEX))
    if unknown:
        raise ConfigError(
            f"params.yaml: {where}: unknown names {unknown}; the keys are the canonical SCR "
            f"columns ({', '.join(SCR_NAMES[:3])}, track_1, ..., steer), the values the "
            "file's columns"
        )
    values = list(spec.values())
    twice = sorted({v for v in values if values.count(v) > 1})
    if twice:
        raise ConfigError(f"params.yaml: {where}: file columns mapped twice: {twice}")
    return {c: spec[c] for c in SCR_NAMES if c in spec}


def column_positions(spec: Sequence[str | None], where: str) -> list[str | None]:
    """A header-less source's fields, in order: a canonical column, a sensor group (its columns
    in sensor order, e.g. ``track`` = the 19 finders) or ``None`` (a field to skip).

    >>> column_positions(["steer", None, "wheelSpinVel"], "x")
    ['steer', None, 'wheelSpinVel_1', 'wheelSpinVel_2', 'wheelSpinVel_3', 'wheelSpinVel_4']
    """
    out: list[str | None] = []
    for item in spec:
        if item is None:
            out.append(None)
        elif item in GROUPS:
            out += GROUPS[item]
        elif item in INDEX:
            out.append(item)
        else:
            raise ConfigError(
                f"params.yaml: {where}: unknown name {item!r}; use a canonical SCR column "
                f"({', '.join(SCR_NAMES[:3])}, ...), a group ({', '.join(GROUPS)}) or null"
            )
    named = [c for c in out if c is not None]
    twice = sorted({c for c in named if named.count(c) > 1})
    if twice:
        raise ConfigError(f"params.yaml: {where}: columns listed twice: {twice}")
    return out


def compact(cols: Sequence[str]) -> str:
    """Column names for a message, a complete sensor group shortened.

    >>> compact(["angle", *TRACK_FINDERS, "rpm"])
    'angle, track_1..19, rpm'
    """
    out: list[str] = []
    done: set[str] = set()
    for c in cols:
        if c in done:
            continue
        group = next((g for g in GROUPS.values() if c in g and set(g) <= set(cols)), None)
        if group is not None:
            out.append(f"{group[0]}..{group[-1].rsplit('_', 1)[1]}")
            done |= set(group)
        else:
            out.append(c)
            done.add(c)
    return ", ".join(out)


def unrecorded(df: pd.DataFrame, cols: Sequence[str]) -> dict[str, list[str]]:
    """The columns of ``cols`` that some logs in ``df`` did not record: column -> where (the
    source folders ingest_torcs named in ``df.attrs``, else the files in which the column has no
    value at all). A column the table does not have is unrecorded everywhere."""
    absent: Mapping[str, Sequence[str]] = df.attrs.get(ABSENT_ATTR) or {}
    out: dict[str, list[str]] = {}
    for c in cols:
        if c not in df.columns:
            out[c] = ["the table (no such column)"]
    present = list(dict.fromkeys(c for c in cols if c in df.columns))
    if not present or not len(df):
        return out
    suspects = [c for c in present if df[c].hasnans]
    if not suspects:
        return out
    if SOURCE in df.columns:
        empty = df[suspects].isna().groupby(df[SOURCE].astype(str).to_numpy()).all()
    else:
        empty = df[suspects].isna().all().to_frame("the table").T
    for c in suspects:
        files = [str(f) for f in empty.index[empty[c].to_numpy()]]
        if files:
            sources = [s for s, missing in absent.items() if c in missing]
            out[c] = sources or files
    return {c: out[c] for c in cols if c in out}


def by_place(missing: Mapping[str, Sequence[str]]) -> list[str]:
    """Examples for a message from :func:`unrecorded`'s answer: the places, each with its
    columns when the places lack different ones."""
    where: dict[str, list[str]] = {}
    for c, places in missing.items():
        for place in places:
            where.setdefault(place, []).append(c)
    if len({tuple(cs) for cs in where.values()}) <= 1:
        return list(where)
    return [f"{place}: {compact(cs)}" for place, cs in where.items()]


def require_recorded(
    df: pd.DataFrame,
    needs: Mapping[str, Sequence[str]],
    stage: str,
    *,
    verb: str = "compute",
    expected: str = "logs that record them (map their columns in "
    "ingest_torcs.sources[].columns), or leave such logs out",
    file: str | None = None,
) -> None:
    """A :class:`DataError` when a column that ``stage`` needs was not recorded by some logs:
    ``needs`` maps what the stage computes (e.g. ``"the empty_road mask"``) to its columns.
    The message names what cannot be computed, the columns and the sources (or files)."""
    wanted = list(dict.fromkeys(c for cols in needs.values() for c in cols))
    missing = unrecorded(df, wanted)
    if not missing:
        return
    what = [name for name, cols in needs.items() if any(c in missing for c in cols)]
    raise DataError(
        file,
        f"{stage} cannot {verb} {', '.join(what)} without {compact(list(missing))}, which "
        "these logs did not record",
        examples=by_place(missing),
        expected=expected,
    )
