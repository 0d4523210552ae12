"""Real flux files for the ``pernn gapfill`` tests, in every format the ingest reads.

The project's two raw files (``data/raw/flux/...`` when present, else fetched as the pipeline
does into ``.cache/flux/``), cut to a period by their own lines (bytes unchanged), and three
conversions of the US-Tw3 cut made here from its real columns: the REddyProc text format, a
generic semicolon CSV with its own column names, and the FLUXNET2015 FULLSET layout (no real
FLUXNET2015 file of these sites exists: measured values with QC 0, gaps filled with QC > 0 as
FLUXNET ships them, which the reader sets missing again). Every conversion carries the same
numbers as the AmeriFlux file (written with ``repr`` precision), so each must give the same
gap-filled table.
"""

from __future__ import annotations

import gzip
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd

from pernn.config import PROJECT_ROOT
from pernn.flux.config import site_config
from pernn.flux.fetch import fetch_site, sha256_of

US_TW3 = {"site_id": "US-Tw3", "latitude": 38.1159, "longitude": -121.6467, "utc_offset_hours": -8}
FR_HES = {"site_id": "FR-Hes", "latitude": 48.6741, "longitude": 7.0646, "utc_offset_hours": 1}
NA = -9999


def real_raw(site_id: str) -> Path:
    """The site's raw file with its pinned sha256: the pipeline's copy, or fetched."""
    site = site_config(site_id)
    local = PROJECT_ROOT / "data" / "raw" / "flux" / site_id / site.file
    if local.is_file() and sha256_of(local) == site.sha256:
        return local
    return fetch_site(site_id, site, PROJECT_ROOT / ".cache" / "flux" / site_id / site.file).path


def cut_lines(src: Path, dst: Path, column: str, first: str, last: str) -> Path:
    """``src`` with only the data lines whose ``column`` (YYYYMMDDHHMM) lies in
    [first, last]; every other line (comments, blank line, header) and all bytes kept."""
    lines = src.read_bytes().splitlines(keepends=True)
    head = next(i for i, ln in enumerate(lines) if ln.startswith(b"TIMESTAMP"))
    pos = lines[head].decode().strip().split(",").index(column)
    keep = [
        ln
        for ln in lines[head + 1 :]
        if ln.strip() and first <= ln.split(b",")[pos].decode() <= last
    ]
    dst.write_bytes(b"".join([*lines[: head + 1], *keep]))
    return dst


def ameriflux_frame(path: Path) -> pd.DataFrame:
    """An AmeriFlux BASE file read with pandas alone (not the project's reader)."""
    df = pd.read_csv(path, comment="#", skip_blank_lines=True, na_values=[NA])
    df["start"] = pd.to_datetime(df["TIMESTAMP_START"].astype(str), format="%Y%m%d%H%M")
    df["end"] = pd.to_datetime(df["TIMESTAMP_END"].astype(str), format="%Y%m%d%H%M")
    return df


def expected_nee(df: pd.DataFrame) -> pd.Series:
    """The observation gap filling starts from: FC without flag-2 values."""
    return df["FC"].where(df["FC_SSITC_TEST"] != 2)


def _text(values: pd.Series) -> list[str]:
    return [str(NA) if pd.isna(v) else repr(float(v)) for v in values]


def write_reddyproc(df: pd.DataFrame, dst: Path) -> Path:
    """REddyProc text input: tab separated, a units line, Year DoY Hour (end of the
    interval, 0.5 .. 24), NEE already without flag-2 values (the format has no flags)."""
    end = df["end"]
    midnight = (end.dt.hour == 0) & (end.dt.minute == 0)
    day = end - pd.to_timedelta(midnight.astype(int), unit="D")
    hour = np.where(midnight, 24.0, end.dt.hour + end.dt.minute / 60.0)
    cols = {
        "Year": day.dt.year.astype(str).tolist(),
        "DoY": day.dt.day_of_year.astype(str).tolist(),
        "Hour": [f"{h:g}" for h in hour],
        "NEE": _text(expected_nee(df)),
        "Rg": _text(df["SW_IN"]),
        "Tair": _text(df["TA"]),
        "VPD": _text(df["VPD_PI"]),
        "rH": _text(df["RH"]),
        "Ustar": _text(df["USTAR"]),
    }
    units = ["-", "-", "-", "umolm-2s-1", "Wm-2", "degC", "hPa", "%", "ms-1"]
    rows = ["\t".join(cols), "\t".join(units)]
    rows += ["\t".join(r) for r in zip(*cols.values(), strict=True)]
    dst.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return dst


GENERIC_META = """site_id: US-Tw3
format: generic_csv
latitude: 38.1159
longitude: -121.6467
utc_offset_hours: -8
columns:
  nee_umol_m2_s: co2_flux
  nee_qc: co2_flag
  ta_degc: t_air
  sw_in_w_m2: global_rad
  vpd_hpa: vpd
  rh_pct: rel_hum
units:
  vpd_hpa: hPa
reader_options:
  sep: ";"
  timestamp: {column: DateTime, refers_to: end, format: "%Y-%m-%d %H:%M"}
"""


def write_generic(df: pd.DataFrame, dst: Path) -> tuple[Path, Path]:
    """A spreadsheet-style export: semicolons, one end-of-interval ``DateTime``, its own
    column names, empty cells for missing values; and the site YAML that maps it."""
    out = pd.DataFrame(
        {
            "DateTime": df["end"].dt.strftime("%Y-%m-%d %H:%M"),
            "co2_flux": df["FC"],
            "co2_flag": df["FC_SSITC_TEST"],
            "t_air": df["TA"],
            "global_rad": df["SW_IN"],
            "vpd": df["VPD_PI"],
            "rel_hum": df["RH"],
        }
    )
    lines = [";".join(out.columns)]
    for row in out.itertuples(index=False):
        lines.append(
            ";".join(
                str(v) if isinstance(v, str) else ("" if pd.isna(v) else repr(float(v)))
                for v in row
            )
        )
    dst.write_text("\n".join(lines) + "\n", encoding="utf-8")
    meta = dst.with_suffix(".yaml")
    meta.write_text(GENERIC_META, encoding="utf-8")
    return dst, meta


def write_fluxnet2015(df: pd.DataFrame, dst: Path) -> Path:
    """FLUXNET2015 FULLSET HH layout from the real columns: a measured value has QC 0; a gap
    is filled (NEE from the PI's FC_PI_F, QC 1; drivers by linear interpolation, QC 2), as the
    consolidated *_F variables come, so the reader must set those missing again."""
    out = pd.DataFrame(
        {"TIMESTAMP_START": df["TIMESTAMP_START"], "TIMESTAMP_END": df["TIMESTAMP_END"]}
    )
    nee = expected_nee(df)
    out["NEE_VUT_REF"] = nee.fillna(df["FC_PI_F"])
    out["NEE_VUT_REF_QC"] = np.where(nee.notna(), 0, 1)
    for name, col in (("TA_F", "TA"), ("SW_IN_F", "SW_IN"), ("VPD_F", "VPD_PI")):
        measured = df[col]
        out[name] = measured.interpolate(limit_direction="both")
        out[f"{name}_QC"] = np.where(measured.notna(), 0, 2)
    out["RH"] = df["RH"]
    out.to_csv(dst, index=False, na_rep=str(NA), float_format="%.17g")
    return dst


def gzip_copy(src: Path, dst: Path) -> Path:
    dst.write_bytes(gzip.compress(src.read_bytes()))
    return dst


def zip_as_ameriflux(src: Path, dst: Path, extra_csv: bool = False) -> Path:
    """A zip laid out like an AmeriFlux BASE-BADM download: the BASE CSV, the BIF sheet and a
    README (``extra_csv``: a second half-hourly BASE CSV too, which makes it ambiguous)."""
    with zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("AMF_US-Tw3_BIF_20231103.xlsx", b"PK\x03\x04 not really a spreadsheet")
        zf.writestr("AMF_US-Tw3_BASE_HH_5-5.csv", src.read_bytes())
        zf.writestr("README_AmeriFlux_BASE.txt", "AmeriFlux BASE data product\n")
        if extra_csv:
            zf.writestr("AMF_US-Tw3_BASE_HH_4-1.csv", src.read_bytes())
    return dst
