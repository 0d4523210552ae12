"""split_steering: splits by track (never by row), heuristic Phase I labels, row masks and
the paper's scenario categories.

**Splits.** Test = every track of ``test_categories`` (all dirt tracks) plus ``test_tracks``;
validation = ``val_tracks``; the remaining tracks are the training pool, from which the named
training sets (6, 14 and 25 tracks) are drawn. A track is in exactly one split
(:func:`assign_splits` refuses overlaps and sets that reach outside the pool).

**Heuristic labels** (pure pursuit, Phase I): the look-ahead point is the end of the longest
range finder, ``l = max_i R_i`` (m), and its heading ``theta`` is that finder's configured
angle in radians (+ = right, the finders' sign). Finders within ``label_tie_m`` of the maximum
tie (on a straight several read 200 m); the tie goes to the finder closest to straight ahead,
two symmetric ones average to 0. The angles come from ``torcs.sensors.track_angles_deg``, never
from a formula such as ``10 i - 90`` (the authors' code, which fitted neither of their layouts).

**Masks** (0/1 columns): ``empty_road`` when every opponent sector reads 200 m (no car in
range; the PINN's per-row physics mask), ``is_d1`` / ``is_d2`` by scenario.

**Scenario categories** (the paper's intermediate-variable analysis) are boolean expressions
over the paper's 1-based sensor numbers, ``R_k = track_k`` and ``O_k = opponents_k``
(:mod:`pernn.steering.columns`), e.g. ``R10 > R8 + 20 and O10 > O8 + 20``.

**Columns some logs did not record** (foreign logs, :mod:`pernn.steering.ingest`): every column
the features, the labels, the masks, the steering label and the categories read must be
recorded by every log, and the features must have no missing value; otherwise
:func:`split_tables` raises a :class:`~pernn.errors.DataError` naming what it cannot compute,
the columns and the sources (:func:`needed_columns`), never an all-NaN model input.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn.errors import ConfigError, DataError
from pernn.steering import columns as sc
from pernn.steering.config import SplitConfig

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
IS_D1, IS_D2 = "is_d1", "is_d2"


def heuristic_labels(
    finders: NDArray[np.float64], angles_deg: Sequence[float], tie_m: float = 1e-6
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(theta in rad, lookahead in m) per row of ``finders`` (n, 19).

    >>> th, l = heuristic_labels(np.array([[5.0, 50.0, 200.0, 200.0, 5.0]]), [-40, -10, 0, 20, 45])
    >>> round(float(th[0]), 6), float(l[0])
    (0.0, 200.0)
    >>> th, _ = heuristic_labels(np.array([[5.0, 80.0, 20.0]]), [-30.0, -7.0, 12.0])
    >>> round(math.degrees(float(th[0])), 6)
    -7.0
    """
    r = np.asarray(finders, dtype=np.float64)
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    if r.ndim != 2 or r.shape[1] != a.size:
        raise ValueError(f"finders {r.shape} do not match {a.size} finder angles")
    top = r.max(axis=1, keepdims=True)
    cand = r >= top - tie_m
    score = np.where(cand, np.abs(a), np.inf)
    chosen = cand & (score == score.min(axis=1, keepdims=True))
    theta = (chosen * a).sum(axis=1) / chosen.sum(axis=1)
    return theta, top[:, 0]


def _sensors(text: str) -> list[str]:
    """The columns a category expression reads (``R10 > R8`` -> ``track_10``, ``track_8``)."""
    return [
        sc.paper_r(int(k)) if kind == "R" else sc.paper_o(int(k))
        for kind, k in re.findall(r"\b([RO])(\d+)\b", text)
    ]


def needed_columns(features: Sequence[str], cfg: SplitConfig) -> dict[str, list[str]]:
    """What split_steering computes -> the columns it reads."""
    needs = {
        "the model inputs (split_steering.features)": list(features),
        "the steering label": [sc.STEER],
        "the heuristic labels (theta, lookahead)": list(sc.TRACK_FINDERS),
        "the empty_road mask": list(sc.OPPONENTS),
    }
    if cfg.categories:
        needs["the scenario categories (split_steering.categories)"] = list(
            dict.fromkeys(c for text in cfg.categories.values() for c in _sensors(text))
        )
    return needs


def _expression(text: str) -> str:
    """``R10 > R8 + 20`` -> ``track_10 > track_8 + 20`` (checking the sensor numbers)."""

    def sub(m: re.Match[str]) -> str:
        k = int(m.group(2))
        return sc.paper_r(k) if m.group(1) == "R" else sc.paper_o(k)

    return re.sub(r"\b([RO])(\d+)\b", sub, text)


def categorise(df: pd.DataFrame, categories: Mapping[str, str]) -> pd.Series:
    """The first category (in order) whose expression holds, else ``""``."""
    out = pd.Series("", index=df.index, dtype=object)
    taken = np.zeros(len(df), dtype=bool)
    for name, text in categories.items():
        expr = _expression(text)
        try:
            hit = df.eval(expr).to_numpy(dtype=bool)
        except Exception as exc:
            raise ConfigError(
                f"params.yaml: split_steering.categories.{name}: cannot evaluate {text!r} "
                f"({expr}): {exc}"
            ) from None
        out[hit & ~taken] = name
        taken |= hit
    return out


def assign_splits(
    tracks: Mapping[str, str], cfg: SplitConfig
) -> tuple[dict[str, str], dict[str, list[str]]]:
    """(track -> split, training set -> tracks) from the tracks present (name -> category)."""
    known = set(tracks)
    listed = {*cfg.test_tracks, *cfg.val_tracks}
    for tset in cfg.train_sets.values():
        if tset != "all":
            listed |= set(tset)
    missing = sorted(listed - known)
    if missing:
        raise ConfigError(
            f"params.yaml: split_steering names tracks without data: {missing} "
            f"(have {len(known)} tracks)"
        )
    test = {t for t, c in tracks.items() if c in cfg.test_categories} | set(cfg.test_tracks)
    val = set(cfg.val_tracks)
    both = sorted(test & val)
    if both:
        raise ConfigError(f"params.yaml: split_steering: tracks in test and val: {both}")
    pool = sorted(known - test - val)
    sets: dict[str, list[str]] = {}
    for name, tset in cfg.train_sets.items():
        chosen = pool if tset == "all" else list(tset)
        leak = sorted(set(chosen) - set(pool))
        if leak:
            raise ConfigError(
                f"params.yaml: split_steering.train_sets.{name}: {leak} are test or "
                "validation tracks"
            )
        if len(set(chosen)) != len(chosen):
            raise ConfigError(f"params.yaml: split_steering.train_sets.{name}: a track twice")
        sets[name] = chosen
    used = set().union(*map(set, sets.values())) if sets else set()
    split = dict.fromkeys(test, "test") | dict.fromkeys(val, "val")
    split |= {t: ("train" if t in used else "unused") for t in pool}
    return dict(sorted(split.items())), sets


def add_columns(
    df: pd.DataFrame,
    split: Mapping[str, str],
    angles_deg: Sequence[float],
    cfg: SplitConfig,
) -> pd.DataFrame:
    """Labels, masks, split and category columns (the input frame is not changed)."""
    theta, lookahead = heuristic_labels(
        df[sc.TRACK_FINDERS].to_numpy(dtype=np.float64), angles_deg, cfg.label_tie_m
    )
    scen = df[sc.SCENARIO].astype(str)
    out = df.assign(
        **{
            sc.THETA_LABEL: theta,
            sc.LOOKAHEAD_LABEL: lookahead,
            sc.EMPTY_ROAD: (df[sc.OPPONENTS].to_numpy() >= 200.0).all(axis=1).astype(np.float32),
            IS_D1: (scen == "D1").to_numpy(np.float32),
            IS_D2: (scen == "D2").to_numpy(np.float32),
            sc.SPLIT: df[sc.TRACK].astype(str).map(split).to_numpy(),
            sc.SCENARIO_CATEGORY: categorise(df, cfg.categories).to_numpy(),
        }
    )
    for col in (sc.SPLIT, sc.SCENARIO_CATEGORY):
        out[col] = out[col].astype("category")
    return out


KEEP_META = (
    *sc.ID_COLUMNS,
    sc.TIME,
    sc.LAP,
    sc.NOISE,
    sc.DIST_RACED,
    sc.DAMAGE,
)


def output_columns(features: Sequence[str]) -> list[str]:
    extra = [sc.STEER, sc.THETA_LABEL, sc.LOOKAHEAD_LABEL, sc.EMPTY_ROAD, IS_D1, IS_D2]
    extra += [sc.SPLIT, sc.SCENARIO_CATEGORY]
    cols = list(KEEP_META) + [c for c in features if c not in KEEP_META]
    cols += [c for c in sc.TRACK_FINDERS + sc.OPPONENTS if c not in cols]  # categories, labels
    return cols + [c for c in extra if c not in cols]


def split_tables(
    df: pd.DataFrame, cfg: SplitConfig, angles_deg: Sequence[float]
) -> tuple[dict[str, pd.DataFrame], dict[str, Any]]:
    """The train (pool), val and test tables and the split report."""
    features = sc.expand_features(cfg.features)
    sc.require_recorded(
        df,
        needed_columns(features, cfg),
        "split_steering",
        expected="logs that record them, or split_steering.features and categories that do "
        "not use them",
    )
    cols = [c for c in features if df[c].hasnans]
    if cols:
        rows = np.flatnonzero(df[cols].isna().any(axis=1).to_numpy())
        raise DataError(
            None,
            "missing values in model inputs",
            column=sc.compact(cols),
            n_rows=len(rows),
            examples=[f"{df[sc.EPISODE_ID].iloc[i]} tick {df[sc.TICK].iloc[i]}" for i in rows[:5]],
            expected="a value in every feature column (validate_torcs refuses missing values)",
        )
    tracks = (
        df[[sc.TRACK, sc.CATEGORY]]
        .drop_duplicates()
        .astype(str)
        .set_index(sc.TRACK)[sc.CATEGORY]
        .to_dict()
    )
    split, sets = assign_splits(tracks, cfg)
    full = add_columns(df, split, angles_deg, cfg)[output_columns(features)]
    num = full.select_dtypes(include="float64").columns
    full[num] = full[num].astype(np.float32)
    full[sc.TIME] = df[sc.TIME].to_numpy()  # keep the race clock in float64
    tables = {s: full[full[sc.SPLIT] == s].reset_index(drop=True) for s in SPLITS}
    report: dict[str, Any] = {
        "features": features,
        "n_features": len(features),
        "tracks": {s: sorted(t for t, v in split.items() if v == s) for s in (*SPLITS, "unused")},
        "train_sets": {k: {"n_tracks": len(v), "tracks": v} for k, v in sets.items()},
        "rows": {s: len(t) for s, t in tables.items()},
        "rows_by_scenario": {
            s: {str(k): int(v) for k, v in t[sc.SCENARIO].value_counts().items()}
            for s, t in tables.items()
        },
        "categories": {
            str(k): int(v)
            for k, v in tables["test"][sc.SCENARIO_CATEGORY].value_counts().items()
            if str(k)
        },
        "labels": {
            "theta_deg_mean": math.degrees(float(tables["train"][sc.THETA_LABEL].mean())),
            "lookahead_m_mean": float(tables["train"][sc.LOOKAHEAD_LABEL].mean()),
            "finder_angles_deg": list(angles_deg),
        },
        "empty_road_fraction": {
            s: float(t[sc.EMPTY_ROAD].mean()) if len(t) else math.nan for s, t in tables.items()
        },
    }
    return tables, report
