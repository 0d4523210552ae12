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
earlier rule), overall and per scenario.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pandas as pd

from pernn.steering import columns as sc
from pernn.steering.config import CleanConfig

log = logging.getLogger(__name__)

RULES = ("start_transient", "off_track", "stuck_reversing", "after_damage")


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
