"""Shared helpers of the flux data tests: fixture paths, site configs, small generated tables."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pernn import schema
from pernn.config import from_dict
from pernn.flux.config import SiteConfig
from pernn.flux.readers import site_timezone

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures" / "flux"
US_SLICE = FIXTURES / "AMF_US-Tw3_BASE_HH_5-5_slice.csv"
FR_SLICE = FIXTURES / "FR-Hes_europe-fluxdata_2016_slice.txt"
REDDYPROC_CR = FIXTURES / "US-Tw3_reddyproc_cr.txt"
FLUXNET = FIXTURES / "FLX_US-Tw3_FLUXNET2015_FULLSET_HH_slice.csv"
GENERIC = FIXTURES / "US-Tw3_generic.csv"

# Site metadata as in params.yaml. US-Tw3: the AmeriFlux site record quoted in
# ../shared/notes/flux-data.md, section 1, "Site" (lat 38.1159, lon -121.6467, elevation -9 m,
# UTC-8); FR-Hes: params.yaml's values (the notes give about 48.67 N, 7.06 E).
US_META = {"latitude": 38.1159, "longitude": -121.6467, "utc_offset_hours": -8, "elevation_m": -9}
FR_META = {"latitude": 48.6742, "longitude": 7.0647, "utc_offset_hours": 1, "elevation_m": 300}
GENERIC_COLUMNS = {
    schema.NEE: "NEE",
    schema.TA: "Ta",
    schema.SW_IN: "Rg",
    schema.VPD: "VPD_kPa",
    schema.RH: "RH",
    schema.USTAR: "Ustar",
    schema.TS1: "Tsoil1",
    schema.TS2: "Tsoil2",
    schema.H: "H",
    schema.LE: "LE",
    schema.TAU: "Tau",
    schema.PA: "Pa",
    schema.NEE_QC: "NEE_flag",
}


def site(
    fmt: str = "ameriflux_base", meta: dict[str, Any] | None = None, **extra: Any
) -> SiteConfig:
    data: dict[str, Any] = {
        "format": fmt,
        "file": "file.csv",
        "source": {"path": "file.csv"},
        "meta": meta or US_META,
        "split": {"by": "dates", "val_start": "2016-01-01", "test_start": "2017-01-01"},
    }
    data.update(extra)
    return from_dict(SiteConfig, data)


def generic_site(**extra: Any) -> SiteConfig:
    opts = {
        "sep": ";",
        "timestamp": {"column": "DateTime", "format": "%Y-%m-%d %H:%M", "refers_to": "end"},
    }
    kwargs: dict[str, Any] = {
        "columns": GENERIC_COLUMNS,
        "units": {schema.VPD: "kPa"},
        "reader_options": opts,
        **extra,
    }
    return site("generic_csv", **kwargs)


def raw_us_slice() -> pd.DataFrame:
    """The US-Tw3 slice read independently of pernn (plain pandas), -9999 as NaN."""
    return pd.read_csv(US_SLICE, skiprows=2, na_values=[-9999])


def table(
    n: int = 96,
    start: str = "2016-06-01 00:00",
    step_minutes: int = 30,
    utc_offset_hours: float = -8,
    seed: int = 0,
    site_id: str = "US-Tw3",
    latitude: float = 38.1159,
) -> pd.DataFrame:
    """A canonical flux table of ``n`` regular rows with smooth, plausible values."""
    rng = np.random.default_rng(seed)
    tz = site_timezone(utc_offset_hours)
    ts = pd.date_range(pd.Timestamp(start, tz=tz), periods=n, freq=f"{step_minutes}min")
    ts = ts.as_unit(schema.TIMESTAMP_UNIT)
    hours = (ts.hour + ts.minute / 60).to_numpy(dtype=float)
    sun = np.clip(np.sin((hours - 6) / 12 * np.pi), 0, None)
    values = {
        schema.NEE: 4.0 - 15.0 * sun + rng.normal(0, 0.3, n),
        schema.TA: 12.0 + 8.0 * sun + rng.normal(0, 0.1, n),
        schema.SW_IN: 900.0 * sun,
        schema.VPD: 5.0 + 10.0 * sun,
        schema.RH: 80.0 - 30.0 * sun,
        schema.USTAR: 0.3 + 0.1 * rng.random(n),
        schema.TS1: 14.0 + 2.0 * sun,
        schema.TS2: 14.5 + 1.0 * sun,
        schema.H: -20.0 + 200.0 * sun,
        schema.LE: 10.0 + 250.0 * sun,
        schema.TAU: -0.1 - 0.2 * sun,
        schema.PA: np.full(n, 101.3),
    }
    cols: dict[str, Any] = {
        schema.TIMESTAMP_START: pd.Series(ts),
        schema.TIMESTAMP_END: pd.Series(ts + pd.Timedelta(minutes=step_minutes)),
        schema.SITE_ID: pd.Series([site_id] * n, dtype="str"),
        **values,
    }
    for qc in schema.FLUX_QC_COLUMNS:
        cols[qc] = pd.array(rng.integers(0, 2, n), dtype=schema.QC_DTYPE)
    df = pd.DataFrame(cols)
    meta = schema.SiteMeta(site_id, latitude, -121.6467, utc_offset_hours, -9.0)
    df.attrs[schema.SITE_ATTR] = asdict(meta)
    return df


def with_partition_stub(df: pd.DataFrame, is_night: Any = None) -> pd.DataFrame:
    """``df`` with the columns partition_flux adds, E0/rb/Reco/GPP all NaN; ``is_night`` from
    Rg <= 10 unless given."""
    out = df.copy()
    n = len(out)
    out[schema.IS_NIGHT] = (out[schema.SW_IN] <= 10).to_numpy() if is_night is None else is_night
    for col in (schema.E0, schema.RB, schema.RECO, schema.GPP):
        out[col] = np.full(n, np.nan)
    out[schema.E0_SOURCE] = pd.Series(["none"] * n, dtype="str")
    out[schema.RB_SOURCE] = pd.Series(["none"] * n, dtype="str")
    out.attrs = dict(df.attrs)
    return out
