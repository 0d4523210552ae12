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

Uncertainty, as REddyProc 1.3.3 (``sFillLUT``, ``sFillMDC`` with the default
``calculate_gapstats_Reichstein05``): with each estimate, the sample standard deviation of its
donors (R's ``sd``, ddof = 1; ``VAR_fsd``) and their number (``VAR_fnum``), see
:func:`mds_fill_points_stats`. With ``FillAll = TRUE`` (REddyProc's default) every record is
filled, observed ones too, by the same attempts from the same donors, the record itself among
them; :func:`mds_fill_all` does that and gives ``NEE_fsd`` at observed rows, which the daytime
partitioning uses as the NEE uncertainty.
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


@dataclass(frozen=True)
class MDSStats:
    """MDS estimates with REddyProc's statistics of the donors behind each (``VAR_fall``,
    ``VAR_fsd``, ``VAR_fnum``): ``values`` their mean, ``sd`` their sample standard deviation
    (R's ``sd``, ddof = 1), ``n`` their count (0 and NaN where no attempt found donors) and
    ``source`` the attempt (``none`` where none did)."""

    values: NDArray[np.float64]
    sd: NDArray[np.float64]
    n: NDArray[np.int64]
    source: NDArray[np.object_]


def _mds_points(
    table: pd.DataFrame,
    targets: NDArray[np.int64],
    exclude: tuple[int, int],
    cfg: MDSConfig,
    with_sd: bool,
) -> MDSStats:
    """The MDS search shared by :func:`mds_fill_points` and :func:`mds_fill_points_stats`; the
    donors' sd and count are computed only ``with_sd`` (they never change the values)."""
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
    sd = np.full(targets.size, np.nan)
    count = np.zeros(targets.size, dtype=np.int64)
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
                chosen = d_nee[sl][ok]
                values[k] = float(chosen.mean())
                if with_sd:
                    sd[k] = float(chosen.std(ddof=1))
                    count[k] = n
                source[k] = f"{kind}±{days}d"
                break
    return MDSStats(values=values, sd=sd, n=count, source=source)


def mds_fill_points(
    table: pd.DataFrame,
    targets: NDArray[np.int64],
    exclude: tuple[int, int],
    cfg: MDSConfig = MDSConfig(),
) -> tuple[NDArray[np.float64], NDArray[np.object_]]:
    """MDS estimates at grid positions ``targets``; rows ``exclude = [a, b)`` (the gap) are no
    donors. Returns the values and which attempt produced each (e.g. ``lut3±7d``)."""
    res = _mds_points(table, targets, exclude, cfg, with_sd=False)
    return res.values, res.source


def mds_fill_points_stats(
    table: pd.DataFrame,
    targets: NDArray[np.int64],
    exclude: tuple[int, int],
    cfg: MDSConfig = MDSConfig(),
) -> MDSStats:
    """:func:`mds_fill_points` with the donors' sample sd and count, as REddyProc's ``sFillLUT``
    and ``sFillMDC`` report them (``VAR_fsd``, ``VAR_fnum``); the values are the same."""
    return _mds_points(table, targets, exclude, cfg, with_sd=True)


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


@dataclass(frozen=True)
class MDSFillAll:
    """:func:`mds_fill_all` per row of the table: ``nee_f`` (observation, else MDS: as
    :func:`mds_fill_missing`), and the MDS estimate at every row with its donors' statistics
    (REddyProc's ``NEE_fall``, ``NEE_fsd``, ``NEE_fnum``) and ``source`` (its attempt)."""

    nee_f: NDArray[np.float64]
    nee_fall: NDArray[np.float64]
    nee_fsd: NDArray[np.float64]
    nee_fnum: NDArray[np.int64]
    source: NDArray[np.object_]


def mds_fill_all(table: pd.DataFrame, cfg: MDSConfig = MDSConfig()) -> MDSFillAll:
    """REddyProc's ``sMDSGapFill(FillAll = TRUE)``: every row is filled, observed ones too (to
    estimate the uncertainty), with the same attempts and the same donors, all observed NEE of
    ``table``: an observed row is one of its own donors, as in ``sFillLUT`` and ``sFillMDC``.
    ``nee_fsd`` is the sample sd (ddof = 1) of the donors, ``nee_fnum`` their count. Gap rows
    get the values of :func:`mds_fill_missing`. Unlike REddyProc, gaps longer than 60 days are
    filled too (REddyProc leaves them, and their ``NEE_fsd``, missing)."""
    nee = table[schema.NEE].to_numpy(np.float64)
    res = mds_fill_points_stats(table, np.arange(len(table), dtype=np.int64), (0, 0), cfg)
    filled = np.where(np.isfinite(nee), nee, res.values)
    return MDSFillAll(
        nee_f=filled, nee_fall=res.values, nee_fsd=res.sd, nee_fnum=res.n, source=res.source
    )
