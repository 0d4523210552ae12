"""Typed ``partition_flux`` section of params.yaml (see docs/partitioning.md for each key)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pernn.schema import LLOYD_TAYLOR_T0_K, LLOYD_TAYLOR_TREF_K

NightRule = Literal["reddyproc", "paper"]
E0Scope = Literal["year", "record"]
E0Fallback = Literal["error", "record"]


@dataclass(frozen=True)
class PartitionConfig:
    """Nighttime partitioning (Reichstein et al. 2005) with REddyProc's defaults.

    Window lengths are half-widths in days: a window with half-width ``h`` centred on day ``m``
    covers days ``m - h .. m + h`` (``2h + 1`` days), as REddyProc's ``WinDays``."""

    night_rule: NightRule = (
        "reddyproc"  # reddyproc: Rg <= 10 W m-2 and PotRad == 0; paper: Rg < 20
    )
    use_solar_time: bool = True  # potential radiation in solar time (REddyProc's default)
    e0_scope: E0Scope = "year"  # one E0 per calendar year, or one for the whole record
    e0_window_half_days: int = 7  # REddyProc WinDays = 7 -> 15-day windows
    e0_step_days: int = 5  # REddyProc DayStep = 5
    e0_min_points: int = 7  # REddyProc: more than 6 records
    e0_min_temp_range_k: float = 5.0  # REddyProc TempRange = 5 K
    e0_min_k: float = 30.0  # accepted if E0 - SE > e0_min_k ...
    e0_max_k: float = 450.0  # ... and E0 + SE < e0_max_k (REddyProc MinE0 / MaxE0)
    e0_max_rel_se: float | None = None  # extra SE/E0 limit (paper: 0.5); None = REddyProc
    e0_n_best: int = 3  # E0 = mean of the n accepted windows with the smallest SE (NumE0)
    e0_trim_percent: float = 5.0  # drop residuals below/above the 5th/95th percentile, refit
    e0_fallback: E0Fallback = "error"  # when a year has < e0_n_best accepted windows
    rb_window_half_days: int = 3  # REddyProc sRegrRref WinDays = 3 -> 7-day windows
    rb_step_days: int = 4  # REddyProc DayStep = 4
    rb_min_points: int = 3  # REddyProc: more than 2 records
    tref_k: float = LLOYD_TAYLOR_TREF_K  # reference temperature, 15 degC
    t0_k: float = LLOYD_TAYLOR_T0_K  # Lloyd-Taylor T0, -46.02 degC

    def __post_init__(self) -> None:
        from pernn.errors import ConfigError

        checks = {
            "e0_window_half_days": self.e0_window_half_days >= 1,
            "e0_step_days": self.e0_step_days >= 1,
            "e0_min_points": self.e0_min_points >= 3,
            "e0_n_best": self.e0_n_best >= 1,
            "e0_trim_percent": 0.0 <= self.e0_trim_percent < 50.0,
            "e0_min_k": self.e0_min_k < self.e0_max_k,
            "rb_window_half_days": self.rb_window_half_days >= 0,
            "rb_step_days": self.rb_step_days >= 1,
            "rb_min_points": self.rb_min_points >= 2,
            "t0_k": 0.0 < self.t0_k < self.tref_k,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if self.e0_max_rel_se is not None and not self.e0_max_rel_se > 0:
            bad.append("e0_max_rel_se")
        if bad:
            raise ConfigError(f"params.yaml: partition_flux: invalid value(s) for {bad}")
