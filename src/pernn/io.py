"""All file output goes through here: written to a temporary file beside the target, then renamed.

A stage that fails or is killed half-way therefore leaves either the old output or none, never a
truncated one (``os.replace`` is atomic on POSIX within one filesystem).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from pernn.errors import DataError


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` if the block succeeds.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "x.txt") as tmp:
    ...     _ = tmp.write_text("hi")
    >>> (d / "x.txt").read_text()
    'hi'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or ".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if tmp.exists():  # mkstemp makes 0600 files: give the output the usual permissions
            tmp.chmod(0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Like :func:`atomic_path` for a directory output: build it in a temporary sibling, then
    swap it in (the old directory, if any, is removed only after the new one is complete)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        tmp.chmod(0o777 & ~_umask())
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def round_mantissa(values: np.ndarray, bits: int) -> np.ndarray:
    """Round floats to ``bits`` significant bits (exact operations only: frexp, a rounding of
    the scaled mantissa, ldexp), so the result is the same on every IEEE-754 machine.

    >>> float(round_mantissa(np.array([1.0 + 2.0**-30]), 24)[0]) == 1.0
    True
    """
    mant, exp = np.frexp(values)
    scale = float(2**bits)
    return np.asarray(np.ldexp(np.round(mant * scale) / scale, exp), dtype=np.float64)


def stable(df: pd.DataFrame, precision: Mapping[str, float] | None = None) -> pd.DataFrame:
    """A copy of ``df`` with every float column rounded to its stated precision: to the quantum
    in ``precision`` (default :data:`pernn.schema.PRECISION`, e.g. NEE to 1e-4), others to
    :data:`pernn.schema.STABLE_MANTISSA_BITS` significant bits. Inputs that differ only below
    that precision (last-bit noise of libm, BLAS or SIMD paths) give identical values, so the
    written files and their hashes are the same on any machine. NaN stays NaN."""
    from pernn import schema

    quanta = schema.PRECISION if precision is None else precision
    out = df.copy()
    for col in out.columns:
        if not pd.api.types.is_float_dtype(out[col].dtype):
            continue
        values = out[col].to_numpy(np.float64, na_value=np.nan, copy=True)
        q = quanta.get(str(col))
        if q is not None:
            values = np.round(values, round(-math.log10(q)))
        else:
            values = round_mantissa(values, schema.STABLE_MANTISSA_BITS)
        out[col] = pd.Series(values, index=out.index).astype(out[col].dtype)
    return out


def write_parquet(df: pd.DataFrame, path: str | Path, *, stable_floats: bool = False) -> Path:
    """Write ``df`` to parquet atomically (index dropped unless it is named). With
    ``stable_floats`` the float columns are first rounded to their stated precision
    (:func:`stable`): the flux stages write this way so their hashes hold across machines."""
    path = Path(path)
    keep_index = df.index.name is not None or isinstance(df.index, pd.MultiIndex)
    if stable_floats:
        df = stable(df)
    with atomic_path(path, suffix=".parquet") as tmp:
        df.to_parquet(tmp, index=keep_index, engine="pyarrow")
    return path


def read_parquet(path: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """Read a parquet file with a clear error when it is missing or not parquet."""
    path = Path(path)
    if not path.exists():
        raise DataError(path, "file not found (did the stage that writes it run?)")
    try:
        return pd.read_parquet(path, columns=columns, engine="pyarrow")
    except (OSError, ValueError) as exc:
        raise DataError(path, f"not a readable parquet file: {exc}") from None


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None  # JSON has no NaN/inf; DVC and MLflow read null as missing
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, pd.Timestamp):
        return obj.isoformat()
    return obj


def _round_floats(obj: Any, digits: int) -> Any:
    if isinstance(obj, dict):
        return {k: _round_floats(v, digits) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_round_floats(v, digits) for v in obj]
    if isinstance(obj, float):
        return float(f"{obj:.{digits}g}")
    return obj


def write_json(obj: Any, path: str | Path, *, float_digits: int | None = None) -> Path:
    """Write JSON atomically; numpy scalars become Python numbers, NaN/inf become null. With
    ``float_digits`` every float is written to that many significant digits (stable files)."""
    path = Path(path)
    data = _jsonable(obj)
    if float_digits is not None:
        data = _round_floats(data, float_digits)
    with atomic_path(path, suffix=".json") as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    return path


def read_json(path: str | Path) -> Any:
    path = Path(path)
    if not path.exists():
        raise DataError(path, "file not found (did the stage that writes it run?)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(path, f"not valid JSON: {exc}") from None


def write_text(text: str, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def write_yaml(obj: Any, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path, suffix=".yaml") as tmp:
        tmp.write_text(yaml.safe_dump(_jsonable(obj), sort_keys=False))
    return path


def write_csv(
    df: pd.DataFrame, path: str | Path, *, stable_floats: bool = False, **kwargs: Any
) -> Path:
    path = Path(path)
    if stable_floats:
        df = stable(df)
    with atomic_path(path, suffix=".csv") as tmp:
        df.to_csv(tmp, **kwargs)
    return path
