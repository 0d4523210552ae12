"""targets_flux: one-step-ahead targets and right-sided finite differences, never across a gap.

For each row ``t`` whose next row starts exactly one step later (``timestamp_start[t+1] -
timestamp_start[t] == timestamp_end[t] - timestamp_start[t]``):

- ``nee_next_umol_m2_s`` = NEE[t+1], ``ta_next_degc`` = Ta[t+1];
- ``dnee_dt_umol_m2_s_per_h`` = (NEE[t+1] - NEE[t]) / dt and ``dta_dt_k_per_h`` =
  (Ta[t+1] - Ta[t]) / dt, with dt in **hours** (0.5 for half-hours), so the derivative is per
  hour whatever the step; each is NaN unless both of its values are present;
- ``is_night_next`` = is_night[t+1] (when the input has ``is_night``);
- ``target_valid``: the next row is one step later and every ``valid_requires`` column (NEE and
  Ta by default) is present at t and t+1.

Everything is NaN / False / <NA> where the next row is missing, later than one step (a gap
in an irregular table) or absent (the last row). The authors' code divided by the minutes
*field* of the time difference (per minute; a 1-hour gap gave inf) and differenced across gaps.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pernn import schema
from pernn.flux.config import TargetsConfig


def next_is_one_step(df: pd.DataFrame) -> np.ndarray:
    """True where the next row starts exactly one interval length after this row."""
    start = df[schema.TIMESTAMP_START]
    step = df[schema.TIMESTAMP_END] - start
    nxt = start.shift(-1)
    ok = (nxt - start) == step
    return np.asarray(ok.fillna(False).to_numpy(dtype=bool))


def add_targets(df: pd.DataFrame, cfg: TargetsConfig | None = None) -> pd.DataFrame:
    """``df`` (sorted by time) with the target columns added (see module doc)."""
    cfg = cfg or TargetsConfig()
    out = df.copy()
    ok = next_is_one_step(df)
    step_h = (
        (df[schema.TIMESTAMP_END] - df[schema.TIMESTAMP_START]).dt.total_seconds() / 3600.0
    ).to_numpy()
    for col, nxt_col, d_col in (
        (schema.NEE, schema.NEE_NEXT, schema.DNEE_DT),
        (schema.TA, schema.TA_NEXT, schema.DTA_DT),
    ):
        x = df[col].to_numpy(dtype=float)
        x_next = np.where(ok, np.roll(x, -1), np.nan)
        if len(x):
            x_next[-1] = np.nan
        out[nxt_col] = x_next
        out[d_col] = (x_next - x) / step_h  # NaN unless both present and one step apart
    if schema.IS_NIGHT in df.columns:
        night = df[schema.IS_NIGHT].astype("boolean")
        nxt = night.shift(-1)
        nxt[~ok] = pd.NA
        out[schema.IS_NIGHT_NEXT] = nxt.astype("boolean")
    valid = ok.copy()
    for col in cfg.valid_requires:
        x = df[col].to_numpy(dtype=float)
        present = np.isfinite(x)
        valid &= present & np.append(present[1:], False)
    out[schema.TARGET_VALID] = valid
    out.attrs = dict(df.attrs)
    return out
