"""clean_torcs: drop the ticks a steering model should not learn from (or be scored on).

Rules, applied in this order to every episode (params ``clean_torcs``):

==================  ==========================================================================
rule                drops
==================  ==========================================================================
start_transient     race time below ``start_transient_s``: the ~1 s the cars are held at the
                    grid (identical ticks, t < 0) and the launch from standstill
off_track           abs(trackPos) above ``offtrack_trackpos`` or any range finder at -1
stuck_reversing     after the start: speedX below ``min_speed_kmh``, reverse gear, or the car
                    facing more than ``max_abs_angle_rad`` away from the track axis
after_damage        the tick at which damage first exceeds ``damage_points`` and every later
                    tick of that episode
==================  ==========================================================================

The report counts, per rule, the rows it flags and the rows it drops (not already dropped by an
earlier rule), overall and per scenario. A rule whose columns some logs did not record (foreign
logs, see :mod:`pernn.steering.ingest`) is an error naming them and the source
(:data:`NEEDS`), never a rule applied to NaN.

Run by hand (``pernn steering clean``, ``pipelines/clean_torcs.py``), the stage first checks the
validation outcome (:func:`require_validated`): it cleans only the table that validate_torcs
passed, as the DVC pipeline's order does.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pernn import io
from pernn.errors import DataError
from pernn.steering import columns as sc
from pernn.steering.config import CleanConfig
from pernn.steering.validate import table_digest

log = logging.getLogger(__name__)

RULES = ("start_transient", "off_track", "stuck_reversing", "after_damage")
NEEDS: dict[str, list[str]] = {
    "start_transient": [sc.TIME],
    "off_track": [sc.TRACK_POS, *sc.TRACK_FINDERS],
    "stuck_reversing": [sc.TIME, sc.SPEED_X, "gear", sc.ANGLE],
    "after_damage": [sc.DAMAGE],
}
"""The columns each rule reads."""


def require_validated(inp: Path, outcome: Path, df: pd.DataFrame | None = None) -> None:
    """A :class:`DataError` unless ``outcome`` (validate_torcs' JSON report) says that the
    table in ``inp`` (or ``df``, read from it) passed validation: no outcome, a failed one, or
    one for another table (its ``table_digest`` differs) is refused."""
    if not Path(outcome).exists():
        raise DataError(
            inp,
            f"not validated: no validation outcome {outcome}",
            expected="`pernn steering validate` (validate_torcs) first",
        )
    rep = io.read_json(outcome)
    if not rep.get("success", False):
        failed = [
            k
            for k, c in rep.get("checks", {}).items()
            if c.get("severity") == "critical" and not c.get("success", True)
        ]
        n = len(failed)
        which = f" ({n} critical check{'s' if n != 1 else ''}: {', '.join(failed[:5])})"
        raise DataError(
            inp,
            f"validation failed{which if n else ''}; clean_torcs cleans only a table that passed",
            expected=f"a table that passes `pernn steering validate` (see {outcome})",
        )
    if "table_digest" not in rep:
        raise DataError(
            inp,
            f"the validation outcome {outcome} does not say which table it checked (written "
            "before validate_torcs recorded a table digest)",
            expected="`pernn steering validate` on this table first",
        )
    if rep["table_digest"] != table_digest(io.read_parquet(inp) if df is None else df):
        raise DataError(
            inp,
            f"the validation outcome {outcome} is for another table (the table changed since, "
            "or it was validated elsewhere)",
            expected="`pernn steering validate` on this table first",
        )


def rule_masks(df: pd.DataFrame, cfg: CleanConfig) -> dict[str, np.ndarray]:
    """Per rule, a boolean array of the rows it flags."""
    t = df[sc.TIME].to_numpy()
    started = t >= cfg.start_transient_s
    finders = df[sc.TRACK_FINDERS].to_numpy()
    off = (np.abs(df[sc.TRACK_POS].to_numpy()) > cfg.offtrack_trackpos) | (finders == -1.0).any(
        axis=1
    )
    stuck = started & (
        (df[sc.SPEED_X].to_numpy() < cfg.min_speed_kmh)
        | (df["gear"].to_numpy() < 0)
        | (np.abs(df[sc.ANGLE].to_numpy()) > cfg.max_abs_angle_rad)
    )
    damaged = pd.Series(df[sc.DAMAGE].to_numpy() > cfg.damage_points, index=df.index)
    after = damaged.groupby(df[sc.EPISODE_ID].to_numpy()).cummax().to_numpy()
    return {
        "start_transient": ~started,
        "off_track": off,
        "stuck_reversing": stuck,
        "after_damage": after,
    }


def clean(df: pd.DataFrame, cfg: CleanConfig) -> tuple[pd.DataFrame, dict[str, Any]]:
    """The kept rows (original ``tick`` numbers kept) and the report."""
    sc.require_recorded(df, NEEDS, "clean_torcs", verb="apply the rules")
    masks = rule_masks(df, cfg)
    dropped = np.zeros(len(df), dtype=bool)
    scen = df[sc.SCENARIO].astype(str).to_numpy()
    rules: dict[str, Any] = {}
    for name in RULES:
        m = masks[name]
        new = m & ~dropped
        rules[name] = {
            "flagged": int(m.sum()),
            "dropped": int(new.sum()),
            "dropped_by_scenario": {
                str(s): int((new & (scen == s)).sum()) for s in sorted(set(scen))
            },
        }
        dropped |= m
    kept = df.loc[~dropped].reset_index(drop=True)
    ep_before = df[sc.EPISODE_ID].nunique()
    ep_after = kept[sc.EPISODE_ID].nunique()
    report = {
        "rows_in": len(df),
        "rows_out": len(kept),
        "rows_dropped": int(dropped.sum()),
        "fraction_kept": len(kept) / len(df) if len(df) else float("nan"),
        "episodes_in": int(ep_before),
        "episodes_out": int(ep_after),
        "rules": rules,
    }
    for name, r in rules.items():
        log.info("clean_torcs: %s flags %d rows, drops %d", name, r["flagged"], r["dropped"])
    return kept, report
