"""The SCR sensor set and the SCR-style CSV layout of TORCS behaviour-cloning data.

This module is the one place that knows TORCS column names. The CSV has the 79 columns of the
PERNN authors' data (74 sensors, then 5 actions), with their header names exactly, leading spaces
included (``' CurrentLapTime'``, ``'Opponent_2'``, ...). Note the two gear columns: ``' Gear'``
is the sensor (the engaged gear), ``'Gear'`` the action (the gear command).

Sensor conventions are SCR's (see docs/torcs.md): angles in radians, + = the car points right
of the track axis; ``trackPos`` + = left of the centre line, +-1 at the main-track edges; range
finders in metres (-1 while off track), angles clockwise from -90 (left) to +90 (right) by
default; speeds in km/h in the car frame; ``rpm`` is TORCS' engine speed times 10.

Some SCR logs in the wild have no header, or a header naming fewer columns than each row has;
:func:`read_csv` then maps the columns by position. :func:`read_raw` reads any SCR-style CSV
(other column sets and orders too: the steering ingest maps them) and refuses, naming the file
and line, what is not one: binary files, empty files, a header without rows, a last row cut
short by a killed simulator, ragged rows, cells that are not numbers.
"""

from __future__ import annotations

import io
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn.errors import DataError
from pernn.io import atomic_path

log = logging.getLogger(__name__)

N_OPPONENTS = 36
N_TRACK = 19
N_WHEELS = 4

# SCR sensor name -> (first index, count) in the value vector (= the CSV column order)
SENSORS: dict[str, tuple[int, int]] = {
    "angle": (0, 1),
    "curLapTime": (1, 1),
    "damage": (2, 1),
    "distFromStart": (3, 1),
    "distRaced": (4, 1),
    "fuel": (5, 1),
    "gear": (6, 1),
    "lastLapTime": (7, 1),
    "opponents": (8, N_OPPONENTS),
    "racePos": (44, 1),
    "rpm": (45, 1),
    "speedX": (46, 1),
    "speedY": (47, 1),
    "speedZ": (48, 1),
    "track": (49, N_TRACK),
    "trackPos": (68, 1),
    "wheelSpinVel": (69, N_WHEELS),
    "z": (73, 1),
}
N_SENSORS = 74
ACTIONS: dict[str, int] = {"accel": 74, "brake": 75, "clutch": 76, "gear": 77, "steer": 78}
N_COLUMNS = 79

UNITS: dict[str, str] = {
    "angle": "rad",
    "curLapTime": "s",
    "damage": "TORCS damage points",
    "distFromStart": "m",
    "distRaced": "m",
    "fuel": "l",
    "gear": "-1 reverse, 0 neutral, 1..6",
    "lastLapTime": "s",
    "opponents": "m (200 = none in the 10 deg sector)",
    "racePos": "position in the race",
    "rpm": "engine rad/s x 10 (SCR)",
    "speedX": "km/h",
    "speedY": "km/h",
    "speedZ": "km/h",
    "track": "m (-1 off track)",
    "trackPos": "half-widths from the centre line, + = left",
    "wheelSpinVel": "rad/s (FR, FL, RR, RL)",
    "z": "m above the track surface",
}


def _columns() -> list[str]:
    cols = [
        "Angle",
        " CurrentLapTime",
        " Damage",
        " DistanceFromStart",
        " DistanceCovered",
        " FuelLevel",
        " Gear",
        " LastLapTime",
        " Opponent_1",
        *(f"Opponent_{i}" for i in range(2, N_OPPONENTS + 1)),
        "RacePosition",
        " RPM",
        " SpeedX",
        " SpeedY",
        " SpeedZ",
        " Track_1",
        *(f"Track_{i}" for i in range(2, N_TRACK + 1)),
        "TrackPosition",
        " WheelSpinVelocity_1",
        *(f"WheelSpinVelocity_{i}" for i in range(2, N_WHEELS + 1)),
        "Z",
        " Acceleration",
        "Braking",
        "Clutch",
        "Gear",
        "Steering",
    ]
    assert len(cols) == N_COLUMNS
    return cols


COLUMNS: list[str] = _columns()
"""The 79 header names of the authors' CSVs, in order, exactly (leading spaces included)."""
HEADER = ",".join(COLUMNS)
STRIPPED: list[str] = [c.strip() for c in COLUMNS]
"""The 79 names without their leading spaces (as some copies of the authors' logs have them)."""

# convenient handles on the exact names
ANGLE, TRACK_POS, SPEED_X, SPEED_Y, SPEED_Z, RPM = (
    "Angle",
    "TrackPosition",
    " SpeedX",
    " SpeedY",
    " SpeedZ",
    " RPM",
)
DIST_RACED, DAMAGE, CUR_LAP_TIME = " DistanceCovered", " Damage", " CurrentLapTime"
OPPONENTS: list[str] = COLUMNS[8:44]
TRACK: list[str] = COLUMNS[49:68]
WHEEL_SPIN: list[str] = COLUMNS[69:73]
ACCEL, BRAKE, CLUTCH, GEAR_CMD, STEER = COLUMNS[74:79]
GEAR_SENSOR = " Gear"

PAPER_FEATURES: list[str] = [
    *OPPONENTS,
    *TRACK,
    TRACK_POS,
    ANGLE,
    RPM,
    SPEED_X,
    SPEED_Y,
    SPEED_Z,
    *WHEEL_SPIN,
]
"""The 65 network inputs of the paper's steering models, in the authors' order."""

_INTEGER_COLUMNS = {6, 44, 77}  # gear sensor, race position, gear command


def format_rows(values: NDArray[np.float64]) -> str:
    """CSV body for an (n, 79) array, formatted as the robot writes it (``%.7g``, integers for
    the gears and the race position)."""
    fmt = ",".join("%d" if i in _INTEGER_COLUMNS else "%.7g" for i in range(N_COLUMNS))
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < N_COLUMNS:
        raise DataError(None, f"SCR rows need {N_COLUMNS} columns, got shape {arr.shape}")
    arr = arr[:, :N_COLUMNS].copy()
    ints = sorted(_INTEGER_COLUMNS)
    arr[:, ints] = np.nan_to_num(arr[:, ints])
    return "".join((fmt % tuple(row)) + "\n" for row in arr.tolist())


def write_csv(values: NDArray[np.float64] | pd.DataFrame, path: str | Path) -> Path:
    """Write an SCR-style CSV (header + rows) atomically."""
    arr = values[COLUMNS].to_numpy() if isinstance(values, pd.DataFrame) else values
    path = Path(path)
    with atomic_path(path, suffix=".csv") as tmp:
        tmp.write_text(HEADER + "\n" + format_rows(arr))
    return path


def read_csv(path: str | Path) -> pd.DataFrame:
    """Read an SCR-style CSV into a frame with exactly :data:`COLUMNS` (see :func:`read_raw`
    for what is refused).

    Files without a header, or whose header does not name the 79 columns, are mapped by
    position when every row has 79 fields."""
    raw = read_raw(path)
    if raw.n_fields != N_COLUMNS:
        raise DataError(
            raw.path,
            f"rows have {raw.n_fields} fields",
            expected=f"{N_COLUMNS} (the SCR-style layout)",
        )
    if raw.header is not None and [c.strip() for c in raw.header] != STRIPPED:
        log.warning(
            "%s: header does not match the SCR layout; mapping its %d columns by position",
            raw.path,
            N_COLUMNS,
        )
    df = raw.values
    df.columns = pd.Index(COLUMNS)
    return df


def _check_text(path: Path, buf: bytes) -> None:
    """A :class:`DataError` unless ``buf`` is UTF-8 text (SCR logs are ASCII)."""
    nul = buf.find(b"\x00")
    if nul >= 0:
        raise DataError(
            path, f"not a text file (a NUL byte at offset {nul})", expected="an SCR-style CSV"
        )
    try:
        buf.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(
            path,
            f"not a text file (byte 0x{buf[exc.start]:02x} at offset {exc.start} is not UTF-8)",
            expected="an SCR-style CSV",
        ) from None


def _lines(a: NDArray[np.uint8]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Start and end (the offset of its LF, or the end of ``a``) of every line of ``a``."""
    ends = np.flatnonzero(a == ord("\n"))
    if len(ends) == 0 or ends[-1] != len(a) - 1:
        ends = np.append(ends, len(a))
    starts = np.concatenate(([0], ends[:-1] + 1))
    return starts.astype(np.int64), ends.astype(np.int64)


def _per_line(mask: NDArray[np.bool_], ends: NDArray[np.int64]) -> NDArray[np.int64]:
    """How many bytes flagged in ``mask`` each line (ending at ``ends``) has."""
    return np.diff(np.searchsorted(np.flatnonzero(mask), ends), prepend=0).astype(np.int64)


@dataclass(frozen=True)
class RawCsv:
    """An SCR-style CSV as read: its header names as written (leading spaces kept; None when the
    file has none) and its rows as float64 by field position (columns ``0 .. n_fields - 1``)."""

    path: Path
    header: list[str] | None
    values: pd.DataFrame
    n_fields: int


def read_raw(path: str | Path, usecols: Sequence[int] | None = None) -> RawCsv:
    """Read any SCR-style CSV (comma-separated numbers, an optional header line) robustly.

    Refused with a :class:`DataError` naming the file (and the line where there is one): a
    missing or empty file, bytes that are not text, a header without data rows, rows with
    another number of fields than the first data row (a last row cut short without a line end
    is named as such: the log of a killed simulator), cells that are not numbers. Blank lines
    are skipped, CRLF line ends and one trailing comma per line are fine. ``usecols`` (field
    positions) parses only those fields."""
    path = Path(path)
    try:
        buf = path.read_bytes()
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except IsADirectoryError:
        raise DataError(path, "a folder, not a file") from None
    if not buf.strip():
        raise DataError(
            path,
            "empty file" + (" (0 bytes)" if not buf else " (blank lines only)"),
            expected="an SCR-style CSV: a header line and one row per tick",
        )
    _check_text(path, buf)
    offset0 = 3 if buf.startswith(b"\xef\xbb\xbf") else 0  # a UTF-8 byte-order mark
    a = np.frombuffer(buf, dtype=np.uint8)
    starts, ends = _lines(a)
    starts[0] = offset0
    text = (a != ord(" ")) & (a != ord("\t")) & (a != ord("\r")) & (a != ord("\n"))
    text[:offset0] = False
    blank = _per_line(text, ends) == 0
    fields = _per_line(a == ord(","), ends) + 1
    last = np.maximum(ends - 1, 0)
    last -= (a[last] == ord("\r")) & (last > starts)  # CRLF: the byte before the CR
    fields -= (a[last] == ord(",")) & (ends > starts)  # one trailing comma: no extra field
    nonblank = np.flatnonzero(~blank)
    first = int(nonblank[0])
    first_line = buf[starts[first] : ends[first]].decode("utf-8").rstrip("\r")
    header = None if _all_numbers(first_line) else first_line.split(",")
    if header is not None and len(header) > 1 and header[-1] == "":
        header = header[:-1]  # a trailing comma
    data = nonblank[1:] if header is not None else nonblank
    if len(data) == 0:
        raise DataError(
            path, "no data rows (only a header)", expected="one row per tick after the header"
        )
    n = int(fields[data[0]])
    bad = data[fields[data] != n]
    if len(bad):
        raise _ragged(
            path,
            bad,
            fields,
            n,
            int(data[0]),
            cut=bool(
                len(bad) == 1 and bad[0] == data[-1] and fields[bad[0]] < n and buf[-1:] != b"\n"
            ),
        )
    body = io.BytesIO(buf[starts[data[0]] :])
    cols = list(range(n))
    try:
        values = pd.read_csv(
            body, header=None, names=cols, usecols=usecols, dtype=np.float64, index_col=False
        )
    except ValueError:
        raise _not_numbers(path, buf[starts[data[0]] :], cols, header, data + 1) from None
    return RawCsv(path, header, values, n)


def _ragged(
    path: Path, bad: NDArray[np.int64], fields: NDArray[np.int64], n: int, first: int, cut: bool
) -> DataError:
    line, count = int(bad[0]) + 1, int(fields[bad[0]])
    if cut:
        return DataError(
            path,
            f"line {line} is cut short: {count} of {n} fields and no line end "
            "(the log of a killed simulator?)",
            expected="complete rows; an unfinished log is named <name>.part, which "
            "ingest_torcs skips",
        )
    return DataError(
        path,
        f"line {line} has {count} field{'s' if count != 1 else ''}, the first data row "
        f"(line {first + 1}) has {n}: a truncated or ragged file?",
        n_rows=len(bad),
        examples=[f"line {int(i) + 1}: {int(fields[i])} fields" for i in bad[:5]],
    )


def _not_numbers(
    path: Path, body: bytes, cols: list[int], header: list[str] | None, lines: NDArray[np.int64]
) -> DataError:
    """The error for cells that are not numbers: the first such column, its rows (file lines)."""
    raw = pd.read_csv(io.BytesIO(body), header=None, names=cols, dtype=str, index_col=False)
    for c in cols:
        s = raw[c]
        bad = s.notna() & pd.to_numeric(s, errors="coerce").isna()
        if bad.any():
            rows = np.flatnonzero(bad.to_numpy())
            name = header[c] if header is not None and c < len(header) else f"field {c + 1}"
            return DataError(
                path,
                "cells that are not numbers",
                column=repr(name),
                n_rows=len(rows),
                examples=[f"line {int(lines[i])}: {s.iloc[i]!r}" for i in rows[:5]],
                expected="a number in every field",
            )
    return DataError(path, "not a readable SCR-style CSV", expected="comma-separated numbers")


def _all_numbers(line: str) -> bool:
    fields = line.strip().split(",")
    if len(fields) > 1 and fields[-1] == "":
        fields = fields[:-1]  # a trailing comma
    try:
        for field in fields:
            float(field)
    except ValueError:
        return False
    return True


def sensors_of(row: NDArray[np.float64]) -> dict[str, float | NDArray[np.float64]]:
    """SCR sensor dict (scalars as floats, vectors as arrays) from one value vector."""
    out: dict[str, float | NDArray[np.float64]] = {}
    for name, (i, n) in SENSORS.items():
        out[name] = float(row[i]) if n == 1 else np.asarray(row[i : i + n])
    return out


def rename_clean(df: pd.DataFrame) -> pd.DataFrame:
    """The same frame with stripped, unique column names (``Gear`` sensor -> ``GearSensor``)."""
    mapping: Mapping[str, str] = {c: c.strip() for c in COLUMNS}
    out = df.rename(columns=dict(mapping))
    cols = list(out.columns)
    cols[6] = "GearSensor"
    out.columns = pd.Index(cols)
    return out
