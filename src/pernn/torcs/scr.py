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
:func:`read_csv` then maps the columns by position.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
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
    """Read an SCR-style CSV into a frame with exactly :data:`COLUMNS`.

    Files without a header, or whose header does not name the 79 columns, are mapped by
    position when every row has 79 fields."""
    path = Path(path)
    if not path.exists():
        raise DataError(path, "file not found")
    with open(path, encoding="utf-8") as fh:
        first = fh.readline()
        second = fh.readline()
    if not first.strip():
        raise DataError(path, "empty file")
    has_header = not _all_numbers(first)
    sample = second if has_header else first
    n_fields = len(sample.rstrip("\n").split(",")) if sample.strip() else N_COLUMNS
    if n_fields != N_COLUMNS:
        raise DataError(
            path, f"rows have {n_fields} fields", expected=f"{N_COLUMNS} (the SCR-style layout)"
        )
    header_names = first.rstrip("\n").split(",") if has_header else []
    if has_header and header_names != COLUMNS:
        stripped = [c.strip() for c in header_names]
        if stripped != [c.strip() for c in COLUMNS]:
            log.warning(
                "%s: header does not match the SCR layout; mapping its %d columns by position",
                path,
                N_COLUMNS,
            )
    try:
        df = pd.read_csv(
            path, header=None, skiprows=1 if has_header else 0, names=COLUMNS, dtype=np.float64
        )
    except (ValueError, pd.errors.ParserError) as exc:
        raise DataError(path, f"not a readable SCR-style CSV: {exc}") from None
    return df


def _all_numbers(line: str) -> bool:
    try:
        for field in line.strip().split(","):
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
