"""Marginal distribution sampling (MDS), the standard flux gap-filler (Reichstein et al. 2005,
as in REddyProc's ``sMDSGapFill``).

A missing NEE is the mean of observed NEE under similar meteorological conditions nearby in
time. The attempts, in order, stop at the first with at least ``min_values`` donors:

1. look-up table (LUT) on Rg, Tair and VPD within ±7 days, then ±14 days;
2. LUT on Rg only within ±7 days;
3. mean diurnal course (MDC: same time of day ±1 h) within ±0, ±1, ±2 days;
4. LUT on Rg, Tair, VPD within ±21 ... ±70 days (7-day steps), then on Rg only ±14 ... ±70;
5. MDC within ±7 ... ±210 days (7-day steps).

Tolerances: Tair ±2.5 °C, VPD ±5 hPa, Rg ±50 W m-2 limited to [20, 50] by the value of Rg itself
(REddyProc). Donors are all observed NEE outside the gap being filled, day and night, in the
whole record; values filled before are never donors (REddyProc draws on the original data only).
:func:`mds_fill_missing` runs it over a whole table as ``sMDSGapFill`` does;
``tests/integration/test_mds_parity.py`` checks it against REddyProc 1.3.3 on US-Tw3 2016.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pernn import schema

STEPS_PER_DAY = 48


@dataclass(frozen=True)
class MDSConfig:
    rg_tol: float = 50.0
    rg_tol_min: float = 20.0
    ta_tol: float = 2.5
    vpd_tol: float = 5.0
    min_values: int = 2
    mdc_hour_tol: float = 1.0


def _attempts() -> list[tuple[str, int]]:
    seq: list[tuple[str, int]] = [("lut3", 7), ("lut3", 14), ("lut1", 7)]
    seq += [("mdc", d) for d in (0, 1, 2)]
    seq += [("lut3", d) for d in range(21, 71, 7)]
    seq += [("lut1", d) for d in range(14, 71, 7)]
    seq += [("mdc", d) for d in range(7, 211, 7)]
    return seq


ATTEMPTS = _attempts()


def mds_fill_points(
    table: pd.DataFrame,
    targets: NDArray[np.int64],
    exclude: tuple[int, int],
    cfg: MDSConfig = MDSConfig(),
) -> tuple[NDArray[np.float64], NDArray[np.object_]]:
    """MDS estimates at grid positions ``targets``; rows ``exclude = [a, b)`` (the gap) are no
    donors. Returns the values and which attempt produced each (e.g. ``lut3±7d``)."""
    nee = table[schema.NEE].to_numpy(np.float64)
    rg = table[schema.SW_IN].to_numpy(np.float64)
    ta = table[schema.TA].to_numpy(np.float64)
    vpd = table[schema.VPD].to_numpy(np.float64)
    ts = table[schema.TIMESTAMP_START]
    hour = (ts.dt.hour + ts.dt.minute / 60.0).to_numpy(np.float64)

    donor = np.isfinite(nee)
    donor[exclude[0] : exclude[1]] = False
    d_idx = np.flatnonzero(donor)
    d_nee, d_rg, d_ta, d_vpd, d_hour = nee[d_idx], rg[d_idx], ta[d_idx], vpd[d_idx], hour[d_idx]
    d_met3 = np.isfinite(d_rg) & np.isfinite(d_ta) & np.isfinite(d_vpd)
    d_met1 = np.isfinite(d_rg)

    values = np.full(targets.size, np.nan)
    source = np.full(targets.size, "none", dtype=object)
    for k, i in enumerate(targets):
        have3 = np.isfinite(rg[i]) and np.isfinite(ta[i]) and np.isfinite(vpd[i])
        have1 = bool(np.isfinite(rg[i]))
        rg_tol = float(np.clip(rg[i], cfg.rg_tol_min, cfg.rg_tol)) if have1 else cfg.rg_tol
        for kind, days in ATTEMPTS:
            if (kind == "lut3" and not have3) or (kind == "lut1" and not have1):
                continue
            lo = np.searchsorted(
                d_idx, i - days * STEPS_PER_DAY - (STEPS_PER_DAY // 2 if kind == "mdc" else 0)
            )
            hi = np.searchsorted(
                d_idx,
                i + days * STEPS_PER_DAY + (STEPS_PER_DAY // 2 if kind == "mdc" else 0),
                side="right",
            )
            if hi - lo < cfg.min_values:
                continue
            sl = slice(lo, hi)
            if kind == "lut3":
                ok = (
                    d_met3[sl]
                    & (np.abs(d_rg[sl] - rg[i]) < rg_tol)
                    & (np.abs(d_ta[sl] - ta[i]) < cfg.ta_tol)
                    & (np.abs(d_vpd[sl] - vpd[i]) < cfg.vpd_tol)
                )
            elif kind == "lut1":
                ok = d_met1[sl] & (np.abs(d_rg[sl] - rg[i]) < rg_tol)
            else:
                dh = np.abs(d_hour[sl] - hour[i])
                ok = np.minimum(dh, 24.0 - dh) <= cfg.mdc_hour_tol
            n = int(ok.sum())
            if n >= cfg.min_values:
                values[k] = float(d_nee[sl][ok].mean())
                source[k] = f"{kind}±{days}d"
                break
    return values, source


def mds_fill_missing(
    table: pd.DataFrame, cfg: MDSConfig = MDSConfig()
) -> tuple[NDArray[np.float64], NDArray[np.object_]]:
    """Every row of ``table`` with a missing NEE filled by MDS, as REddyProc's ``sMDSGapFill``:
    the donors are all observed NEE of ``table`` (never a value filled before), so to process a
    year alone, as REddyProc does, pass only that year's rows. Returns ``NEE_f`` per row (the
    observation where there is one, else the MDS value; NaN where no attempt found donors) and
    its source (``observed`` or the attempt, e.g. ``lut3±7d``)."""
    nee = table[schema.NEE].to_numpy(np.float64)
    targets = np.flatnonzero(~np.isfinite(nee))
    values, source = mds_fill_points(table, targets, (0, 0), cfg)
    filled = nee.copy()
    filled[targets] = values
    how = np.full(len(table), "observed", dtype=object)
    how[targets] = source
    return filled, how
