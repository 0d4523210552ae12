"""The one place that knows column names and their units.

Every canonical column name carries its unit (``ta_degc``, ``sw_in_w_m2``), so a Kelvin/Celsius
mix-up is visible in the code. Conversions between units live here too.

Flux tables (half-hourly, one row per interval):

- ``timestamp_start`` / ``timestamp_end``: tz-aware pandas timestamps in the site's local
  standard time (a fixed UTC offset, no daylight saving, as flux networks publish them);
  ``timestamp_end - timestamp_start`` is the nominal step (30 min).
- the meteorological and flux columns in :data:`FLUX_COLUMNS`, NaN where missing;
- quality flags in :data:`FLUX_QC_COLUMNS` (SSITC 0 best, 1, 2 worst; nullable Int8);
- site metadata in ``DataFrame.attrs["site"]`` (see :class:`SiteMeta`) and, for parquet
  round-trips, in the columns ``site_id``.
"""

from __future__ import annotations

from dataclasses import dataclass

# --- physical constants ---
ZERO_CELSIUS_K = 273.15
LLOYD_TAYLOR_T0_K = 227.13  # -46.02 degC (Lloyd & Taylor 1994), as REddyProc
LLOYD_TAYLOR_TREF_K = 288.15  # 15 degC reference temperature, as REddyProc sMRFluxPartition
STEP_MINUTES = 30

# --- timestamps ---
TIMESTAMP_START = "timestamp_start"
TIMESTAMP_END = "timestamp_end"
SITE_ID = "site_id"

# --- canonical flux and meteorological columns (name -> unit, description) -----------------------
NEE = "nee_umol_m2_s"  # net ecosystem exchange of CO2 (FC, turbulent), µmol m-2 s-1, + = source
TA = "ta_degc"  # air temperature, °C
SW_IN = "sw_in_w_m2"  # incoming shortwave (global) radiation Rg, W m-2
VPD = "vpd_hpa"  # vapour pressure deficit, hPa
RH = "rh_pct"  # relative humidity, %
USTAR = "ustar_m_s"  # friction velocity, m s-1
TS1 = "ts1_degc"  # soil temperature, shallowest probe, °C
TS2 = "ts2_degc"  # soil temperature, second probe, °C
H = "h_w_m2"  # sensible heat flux, W m-2
LE = "le_w_m2"  # latent heat flux, W m-2
TAU = "tau_kg_m_s2"  # momentum flux, kg m-1 s-2
PA = "pa_kpa"  # air pressure, kPa

FLUX_COLUMNS: dict[str, str] = {
    NEE: "µmol m-2 s-1",
    TA: "°C",
    SW_IN: "W m-2",
    VPD: "hPa",
    RH: "%",
    USTAR: "m s-1",
    TS1: "°C",
    TS2: "°C",
    H: "W m-2",
    LE: "W m-2",
    TAU: "kg m-1 s-2",
    PA: "kPa",
}

# --- quality flags (SSITC: 0 best, 1, 2 worst) ---
NEE_QC = "nee_qc"
H_QC = "h_qc"
LE_QC = "le_qc"
TAU_QC = "tau_qc"
FLUX_QC_COLUMNS: tuple[str, ...] = (NEE_QC, H_QC, LE_QC, TAU_QC)
QC_OF: dict[str, str] = {NEE: NEE_QC, H: H_QC, LE: LE_QC, TAU: TAU_QC}  # value -> its flag

# --- the canonical flux table (written by pernn.flux.readers, see docs/flux.md) ---
FLUX_TABLE_COLUMNS: tuple[str, ...] = (
    TIMESTAMP_START,
    TIMESTAMP_END,
    SITE_ID,
    *FLUX_COLUMNS,
    *FLUX_QC_COLUMNS,
)
TIMESTAMP_UNIT = "us"  # datetime64[us, UTC+hh:mm] (pandas 3's default resolution)
QC_DTYPE = "Int8"
MISSING_CODE = -9999.0  # missing-value code of AmeriFlux, FLUXNET, europe-fluxdata, REddyProc
SITE_ATTR = "site"  # DataFrame.attrs key (and parquet metadata) holding SiteMeta as a dict
SOURCE_ATTR = "source_file"  # DataFrame.attrs key: the raw file a table was read from

# Physical plausibility limits (inclusive), in the canonical units. validate_flux warns about
# values outside them (and stops when too many are: a unit error); clean_flux sets them missing.
PHYSICAL_RANGES: dict[str, tuple[float, float]] = {
    NEE: (-60.0, 60.0),
    TA: (-50.0, 60.0),
    SW_IN: (-50.0, 1500.0),
    VPD: (0.0, 100.0),
    RH: (0.0, 110.0),
    USTAR: (0.0, 5.0),
    TS1: (-50.0, 70.0),
    TS2: (-50.0, 70.0),
    H: (-500.0, 1000.0),
    LE: (-500.0, 1200.0),
    TAU: (-10.0, 10.0),
    PA: (50.0, 110.0),
}

# --- partitioning outputs ---
E0 = "e0_k"  # Lloyd-Taylor temperature sensitivity, K
RB = "rb_umol_m2_s"  # reference respiration at Tref (15 °C), µmol m-2 s-1
RECO = "reco_umol_m2_s"  # ecosystem respiration, µmol m-2 s-1
GPP = "gpp_umol_m2_s"  # gross primary production = Reco - NEE, µmol m-2 s-1
E0_SOURCE = "e0_source"  # where E0 came from (see pernn.flux.partition)
RB_SOURCE = "rb_source"  # where rb came from: fitted window, interpolated, ...
IS_NIGHT = "is_night"
SW_IN_POT = "sw_in_pot_w_m2"  # potential (extraterrestrial) radiation, horizontal, W m-2

# --- finite-difference targets (never across a gap) ---
NEE_NEXT = "nee_next_umol_m2_s"  # NEE one step (30 min) later
TA_NEXT = "ta_next_degc"
DNEE_DT = "dnee_dt_umol_m2_s_per_h"  # right-sided difference (NEE[t+1]-NEE[t]) / dt, per hour
DTA_DT = "dta_dt_k_per_h"  # right-sided difference of air temperature, K (= °C) per hour
TARGET_VALID = "target_valid"  # True where next row is exactly one step later and both valid
IS_NIGHT_NEXT = "is_night_next"  # is_night of the next row (NA where it is not one step later)
STEP_HOURS = STEP_MINUTES / 60.0

# --- time features ---
HOUR_SIN, HOUR_COS = "hour_sin", "hour_cos"
DOY_SIN, DOY_COS = "doy_sin", "doy_cos"
MONTH = "month"
SEASON = "season"
DAY_OF_WEEK = "day_of_week"
SPLIT = "split"  # "train" | "val" | "test" | "none"
SPLITS: tuple[str, ...] = ("train", "val", "test", "none")
IN_MODEL_SUBSET = "in_model_subset"  # row used for modelling (valid target, night if asked)


# --- stable outputs: the precision the flux stages write each column at (pernn.io.stable) ---
# A quantum per column, well below what the instruments resolve and far above float64 noise, so
# that results differing only in the last bits (libm, BLAS and SIMD paths differ between CPUs)
# give identical files and DVC hashes: a value moves to another quantum only if the noise
# straddles a rounding boundary, about (noise / quantum) per value, 1e-11 for NEE. Float
# columns not listed are rounded to STABLE_MANTISSA_BITS significant bits (float32's 24: a
# chance of about 2e-9 per value and ulp of noise).
PRECISION: dict[str, float] = {
    NEE: 1e-4,
    NEE_NEXT: 1e-4,
    RECO: 1e-4,
    GPP: 1e-4,
    DNEE_DT: 1e-4,
    RB: 1e-5,
    E0: 1e-3,  # K
    TA: 1e-4,
    TA_NEXT: 1e-4,
    DTA_DT: 1e-4,
    SW_IN: 1e-3,
    SW_IN_POT: 1e-3,
    VPD: 1e-4,
    RH: 1e-3,
    PA: 1e-5,
    USTAR: 1e-5,
    H: 1e-3,
    LE: 1e-3,
    TAU: 1e-6,
    TS1: 1e-4,
    TS2: 1e-4,
    HOUR_SIN: 1e-9,
    HOUR_COS: 1e-9,
    DOY_SIN: 1e-9,
    DOY_COS: 1e-9,
}
STABLE_MANTISSA_BITS = 24  # about 7 significant decimal digits


def degc_to_k(t_degc: float) -> float:
    return t_degc + ZERO_CELSIUS_K


def k_to_degc(t_k: float) -> float:
    return t_k - ZERO_CELSIUS_K


KPA_TO_HPA = 10.0

# fmt: off
_UNIT_ALIASES: dict[str, str] = {
    "degc": "°C", "°c": "°C", "c": "°C", "celsius": "°C", "degreesc": "°C", "degreec": "°C",
    "k": "K", "kelvin": "K",
    "hpa": "hPa", "mbar": "hPa", "mb": "hPa", "kpa": "kPa", "pa": "Pa",
    "umolm-2s-1": "µmol m-2 s-1", "umol/m2/s": "µmol m-2 s-1", "umolm^-2s^-1": "µmol m-2 s-1",
    "wm-2": "W m-2", "w/m2": "W m-2", "wm^-2": "W m-2",
    "ms-1": "m s-1", "m/s": "m s-1", "ms^-1": "m s-1",
    "%": "%", "percent": "%",
    "kgm-1s-2": "kg m-1 s-2", "kg/m/s2": "kg m-1 s-2", "nm-2": "kg m-1 s-2", "n/m2": "kg m-1 s-2",
}
# fmt: on
# (from, to) -> (scale, offset): to = from * scale + offset
_UNIT_CONVERSIONS: dict[tuple[str, str], tuple[float, float]] = {
    ("kPa", "hPa"): (KPA_TO_HPA, 0.0),
    ("Pa", "hPa"): (0.01, 0.0),
    ("hPa", "kPa"): (1.0 / KPA_TO_HPA, 0.0),
    ("Pa", "kPa"): (0.001, 0.0),
    ("K", "°C"): (1.0, -ZERO_CELSIUS_K),
    ("°C", "K"): (1.0, ZERO_CELSIUS_K),
}


def normalise_unit(unit: str) -> str:
    """A unit as written in a file header (``degC``, ``umolm-2s-1``, ``W/m2``) -> the spelling
    used in :data:`FLUX_COLUMNS`; unknown spellings are returned stripped, unchanged.

    >>> normalise_unit("umolm-2s-1"), normalise_unit("deg C"), normalise_unit("kPa")
    ('µmol m-2 s-1', '°C', 'kPa')
    """
    key = unit.strip().lower().replace(" ", "").replace("µ", "u").replace("μ", "u")
    return _UNIT_ALIASES.get(key, unit.strip())


def unit_conversion(from_unit: str, to_unit: str) -> tuple[float, float] | None:
    """``(scale, offset)`` with ``to = from * scale + offset``, ``(1, 0)`` for the same unit,
    ``None`` when no conversion is known.

    >>> unit_conversion("kPa", "hPa"), unit_conversion("W/m2", "W m-2")
    ((10.0, 0.0), (1.0, 0.0))
    """
    a, b = normalise_unit(from_unit), normalise_unit(to_unit)
    if a == b:
        return (1.0, 0.0)
    return _UNIT_CONVERSIONS.get((a, b))


@dataclass(frozen=True)
class SiteMeta:
    """Site metadata carried with every flux table."""

    site_id: str
    latitude: float  # degrees north
    longitude: float  # degrees east
    utc_offset_hours: float  # local standard time = UTC + offset (US-Tw3: -8)
    elevation_m: float | None = None
