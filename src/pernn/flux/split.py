"""split_flux: chronological train / val / test split, the model subset, scalers from train.

``split`` is set on every row of the full regular grid (``none`` outside the split's dates or
for a site not used for modelling). ``in_model_subset`` marks the rows a model trains and is
scored on: ``target_valid`` and, with ``night_only``, ``is_night`` (and ``is_night_next`` with
``require_next_night``, so a step never crosses dusk or dawn). No row is dropped for a missing
driver: which drivers a model uses is the model's choice, so NaN stays NaN.

Scalers are the mean and the standard deviation (ddof 0, NaN ignored) of every numeric column
over the *train* rows of the model subset; a constant column gets std 1 (as scikit-learn).
"""

from __future__ import annotations

import datetime as dt
from typing import Any

import numpy as np
import pandas as pd

from pernn import schema
from pernn.errors import DataError
from pernn.flux.config import SplitConfig, SplitDatesConfig

TRAIN, VAL, TEST, NONE = schema.SPLITS


def _local(date: str, tz: dt.tzinfo) -> pd.Timestamp:
    try:
        return pd.Timestamp(date).tz_localize(tz)
    except ValueError:
        raise DataError("params.yaml", f"split date {date!r} is not a YYYY-MM-DD date") from None


def assign_split(df: pd.DataFrame, cfg: SplitDatesConfig) -> np.ndarray:
    """The split name of each row, from its interval start (local standard time)."""
    start = df[schema.TIMESTAMP_START]
    out = np.full(len(df), NONE, dtype=object)
    if cfg.by == "none" or df.empty:
        return out
    if cfg.by == "months":
        month = start.dt.month.to_numpy()
        out[:] = TRAIN
        out[np.isin(month, cfg.val_months)] = VAL
        out[np.isin(month, cfg.test_months)] = TEST
        return out
    tz = start.dt.tz
    assert cfg.val_start is not None and cfg.test_start is not None
    val, test = _local(cfg.val_start, tz), _local(cfg.test_start, tz)
    if not val < test:
        raise DataError(
            "params.yaml",
            f"split: val_start {cfg.val_start} is not before test_start {cfg.test_start}",
        )
    out[(start < val).to_numpy()] = TRAIN
    out[((start >= val) & (start < test)).to_numpy()] = VAL
    out[(start >= test).to_numpy()] = TEST
    if cfg.train_start is not None:
        out[(start < _local(cfg.train_start, tz)).to_numpy()] = NONE
    if cfg.test_end is not None:
        out[(start >= _local(cfg.test_end, tz)).to_numpy()] = NONE
    return out


def model_subset(df: pd.DataFrame, cfg: SplitConfig, source: str = "<table>") -> np.ndarray:
    subset = df[schema.TARGET_VALID].to_numpy(dtype=bool, copy=True)
    if cfg.night_only:
        needed = [schema.IS_NIGHT] + ([schema.IS_NIGHT_NEXT] if cfg.require_next_night else [])
        for col in needed:
            if col not in df.columns:
                raise DataError(
                    source,
                    "no night flag: did partition_flux and targets_flux run?",
                    column=col,
                    expected="a table from targets_flux",
                )
            subset &= df[col].astype("boolean").fillna(False).to_numpy(dtype=bool)
    return subset


def fit_scalers(train: pd.DataFrame, exclude: tuple[str, ...] = ()) -> dict[str, dict[str, Any]]:
    """``{column: {"mean": m, "std": s}}`` for every numeric, non-boolean column."""
    scalers: dict[str, dict[str, Any]] = {}
    for col in train.columns:
        s = train[col]
        if col in exclude or pd.api.types.is_bool_dtype(s) or not pd.api.types.is_numeric_dtype(s):
            continue
        x = s.to_numpy(dtype=float, na_value=np.nan)
        x = x[np.isfinite(x)]
        if len(x) == 0:
            scalers[col] = {"mean": None, "std": None}
            continue
        std = float(x.std())
        scalers[col] = {"mean": float(x.mean()), "std": std if std > 0 else 1.0}
    return scalers


def split_tables(
    df: pd.DataFrame, dates: SplitDatesConfig, cfg: SplitConfig, source: str = "<table>"
) -> tuple[pd.DataFrame, dict[str, pd.DataFrame], dict[str, dict[str, Any]], dict[str, Any]]:
    """(model table with ``split`` and ``in_model_subset``, {split: subset rows}, scalers,
    report)."""
    table = df.copy()
    table[schema.SPLIT] = pd.Series(assign_split(df, dates), index=df.index, dtype="str")
    table[schema.IN_MODEL_SUBSET] = model_subset(df, cfg, source)
    table.attrs = dict(df.attrs)
    parts: dict[str, pd.DataFrame] = {}
    report: dict[str, Any] = {
        "rows": len(table),
        "subset_rows": int(table[schema.IN_MODEL_SUBSET].sum()),
    }
    for name in (TRAIN, VAL, TEST):
        part = table[(table[schema.SPLIT] == name) & table[schema.IN_MODEL_SUBSET]]
        part = part.reset_index(drop=True)
        part.attrs = dict(df.attrs)
        parts[name] = part
        rows = table[table[schema.SPLIT] == name]
        report[name] = {
            "rows": len(rows),
            "subset_rows": len(part),
            "first": rows[schema.TIMESTAMP_START].min() if len(rows) else None,
            "last": rows[schema.TIMESTAMP_START].max() if len(rows) else None,
        }
    exclude = (*cfg.scaler_exclude, schema.SPLIT)
    scalers = fit_scalers(parts[TRAIN], exclude)
    report["n_scaled_columns"] = len(scalers)
    return table, parts, scalers, report
