"""Readers: one function per flux file format, each returning the canonical flux table.

The canonical table (see ``docs/flux.md`` and :mod:`pernn.schema`) has the columns
:data:`~pernn.schema.FLUX_TABLE_COLUMNS` in that order: ``timestamp_start`` / ``timestamp_end``
(tz-aware, the site's local standard time as a fixed UTC offset), ``site_id``, the
meteorological and flux columns in canonical units (float64, NaN where missing) and the SSITC
flags (nullable Int8). ``df.attrs["site"]`` holds the :class:`~pernn.schema.SiteMeta` as a dict
and ``df.attrs["source_file"]`` the file read; both survive a parquet round trip, and
:func:`read_site_meta` reads the first back from a parquet file without loading the data.

Readers do not sort, de-duplicate or regularise anything: that is the job of validate_flux
(which reports it) and clean_flux. They do convert the missing-value code (-9999) to NaN, units
to the canonical ones, and refuse (with a :class:`~pernn.errors.DataError` naming the file,
column, rows and examples) empty files, files of another format, missing required columns,
non-numeric cells, unparseable timestamps and lines with more or fewer fields than the header
(truncated or ragged files, see :func:`parse_delimited`).

A file may come compressed as the networks ship it: gzip (``.gz``) or a zip archive (``.zip``,
e.g. an AmeriFlux BASE-BADM or FLUXNET2015 download), recognised by its first bytes; the data
file inside a zip is picked by the format's name pattern (:func:`read_bytes`). Plain text files
are read exactly as before.
"""

from __future__ import annotations

import csv
import datetime as dt
import gzip
import io
import json
import logging
import re
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pernn import schema
from pernn.errors import DataError
from pernn.flux.config import IngestConfig, SiteConfig, TimestampConfig

log = logging.getLogger(__name__)

Candidates = Mapping[str, tuple[str, ...]]  # canonical name -> source columns, first found wins

# --- default column maps per format (canonical name -> candidate source columns) -------------
AMERIFLUX_COLUMNS: Candidates = {
    schema.NEE: ("FC", "FC_1_1_1"),
    schema.TA: ("TA", "TA_1_1_1"),
    schema.SW_IN: ("SW_IN", "SW_IN_1_1_1"),
    schema.VPD: ("VPD_PI", "VPD", "VPD_PI_1_1_1"),
    schema.RH: ("RH", "RH_1_1_1"),
    schema.USTAR: ("USTAR", "USTAR_1_1_1"),
    schema.TS1: ("TS_1_1_1", "TS_1", "TS"),
    schema.TS2: ("TS_1_2_1", "TS_2"),
    schema.H: ("H", "H_1_1_1"),
    schema.LE: ("LE", "LE_1_1_1"),
    schema.TAU: ("TAU", "TAU_1_1_1"),
    schema.PA: ("PA", "PA_1_1_1"),
    schema.NEE_QC: ("FC_SSITC_TEST", "FC_SSITC_TEST_1_1_1"),
    schema.H_QC: ("H_SSITC_TEST", "H_SSITC_TEST_1_1_1"),
    schema.LE_QC: ("LE_SSITC_TEST", "LE_SSITC_TEST_1_1_1"),
    schema.TAU_QC: ("TAU_SSITC_TEST", "TAU_SSITC_TEST_1_1_1"),
}
EUROPE_FLUXDATA_COLUMNS: Candidates = {
    schema.NEE: ("FC_1_1_1",),
    schema.TA: ("TA_1_1_1",),
    schema.SW_IN: ("SW_IN_1_1_1",),
    schema.VPD: ("VPD_PI_1_1_1",),
    schema.RH: ("RH_1_1_1",),
    schema.USTAR: ("USTAR_1_1_1",),
    schema.TS1: ("TS_1_1_1",),
    schema.TS2: ("TS_1_2_1",),
    schema.H: ("H_1_1_1",),
    schema.LE: ("LE_1_1_1",),
    schema.TAU: ("TAU_1_1_1",),
    schema.PA: ("PA_1_1_1",),  # kPa in FR-Hes (95..100), although hesseflux's docstring says hPa
    schema.NEE_QC: ("FC_SSITC_TEST_1_1_1",),
    schema.H_QC: ("H_SSITC_TEST_1_1_1",),
    schema.LE_QC: ("LE_SSITC_TEST_1_1_1",),
    schema.TAU_QC: ("TAU_SSITC_TEST_1_1_1",),
}
# FLUXNET2015 FULLSET: *_F are consolidated (gap-filled) variables with a *_QC column
# (0 measured, 1..3 gap-filled); there are no SSITC flags and no momentum flux.
FLUXNET2015_COLUMNS: Candidates = {
    schema.NEE: ("NEE_VUT_REF",),
    schema.TA: ("TA_F", "TA_F_MDS"),
    schema.SW_IN: ("SW_IN_F", "SW_IN_F_MDS"),
    schema.VPD: ("VPD_F", "VPD_F_MDS"),
    schema.RH: ("RH",),
    schema.USTAR: ("USTAR",),
    schema.TS1: ("TS_F_MDS_1",),
    schema.TS2: ("TS_F_MDS_2",),
    schema.H: ("H_F_MDS",),
    schema.LE: ("LE_F_MDS",),
    schema.PA: ("PA_F", "PA"),
}
REDDYPROC_COLUMNS: Candidates = {
    schema.NEE: ("NEE",),
    schema.TA: ("Tair",),
    schema.SW_IN: ("Rg",),
    schema.VPD: ("VPD",),
    schema.RH: ("rH", "RH"),
    schema.USTAR: ("Ustar",),
    schema.TS1: ("Tsoil",),
    schema.H: ("H",),
    schema.LE: ("LE",),
}


@dataclass(frozen=True)
class RawTable:
    """A parsed file before mapping: the data, the header, lines before it, units if given."""

    path: Path
    data: pd.DataFrame
    header: list[str]
    preamble: list[str]
    units: dict[str, str]
    header_line: str = ""


# --- text-level helpers ---------------------------------------------------------------------
GZIP_MAGIC = b"\x1f\x8b"
ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # an archive with members, an empty archive
# The data file of each format inside a .zip, by name (case-insensitive): AmeriFlux BASE-BADM
# and FLUXNET2015 downloads hold it beside a README, the BADM/BIF sheet or the other time
# resolutions; the other formats have no naming convention, so any text data file counts.
ZIP_MEMBERS: dict[str, str] = {
    "ameriflux_base": r"AMF_.+_BASE_H[HR]_.+\.csv",
    "fluxnet2015": r"FLX_.+_FLUXNET2015_FULLSET_H[HR]_.+\.csv",
    "europe_fluxdata": r".+\.(csv|txt)",
    "reddyproc": r".+\.(txt|csv|dat)",
    "generic_csv": r".+\.(csv|txt|dat|tsv)",
}
ANY_TEXT_MEMBER = r".+\.(csv|txt|dat|tsv)"


def _gunzip(path: Path, raw: bytes) -> bytes:
    try:
        return gzip.decompress(raw)
    except EOFError:
        raise DataError(
            path,
            "truncated gzip file: the compressed stream ends early (an interrupted download?)",
            expected="a complete .gz file",
        ) from None
    except (gzip.BadGzipFile, zlib.error) as exc:
        raise DataError(path, f"not a readable gzip file: {exc}") from None


def zip_member(path: Path, names: Sequence[str], fmt: str | None) -> str:
    """The one data file among a zip archive's member ``names`` for format ``fmt``
    (:data:`ZIP_MEMBERS`); a :class:`DataError` naming the members when none or several match.
    Folders, macOS ``__MACOSX/`` copies, hidden files and READMEs never count."""
    pattern = ZIP_MEMBERS.get(fmt or "", ANY_TEXT_MEMBER)
    files = [n for n in names if not n.endswith("/") and not n.startswith("__MACOSX/")]
    found = [
        n
        for n in files
        if re.fullmatch(pattern, n.rsplit("/", 1)[-1], flags=re.IGNORECASE)
        and not n.rsplit("/", 1)[-1].startswith(".")
        and "readme" not in n.rsplit("/", 1)[-1].lower()
    ]
    if len(found) == 1:
        return found[0]
    what = f"the {fmt} data file" if fmt else "a text data file"
    problem = (
        f"zip archive holds {len(found)} members that could be {what} ({found})"
        if found
        else f"zip archive holds no member that looks like {what}"
    )
    raise DataError(
        path,
        f"{problem}; its members: {files}",
        expected=f"exactly one member named like {pattern!r} (or unzip it and pass the file)",
    )


def _unzip(path: Path, raw: bytes, fmt: str | None) -> bytes:
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            member = zip_member(path, zf.namelist(), fmt)
            log.info("%s: reading member %s", path.name, member)
            try:
                return zf.read(member)
            except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
                raise DataError(
                    path, f"zip member {member} cannot be read (a damaged archive?): {exc}"
                ) from None
    except zipfile.BadZipFile as exc:
        raise DataError(
            path,
            f"not a readable zip archive (a truncated download?): {exc}",
            expected="a complete .zip file",
        ) from None


def read_bytes(path: Path, fmt: str | None = None) -> bytes:
    """The file's bytes; a gzip file (``.gz``) or a zip archive (``.zip``, recognised by their
    first bytes, not by the name) is decompressed first, taking the one data file of format
    ``fmt`` out of a zip (:func:`zip_member`). Damaged or truncated archives are a
    :class:`DataError`."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DataError(path, "file not found (did fetch_flux run?)") from None
    except IsADirectoryError:
        raise DataError(path, "is a folder, not a file") from None
    if raw[:2] == GZIP_MAGIC:
        return _gunzip(path, raw)
    if raw[:4] in ZIP_MAGIC:
        return _unzip(path, raw, fmt)
    return raw


def read_text(path: Path, fmt: str | None = None) -> str:
    """The file (decompressed, see :func:`read_bytes`) as text with every line ending (CRLF,
    LF, CR only, mixed) turned into LF. ``fmt`` picks the data file inside a zip archive."""
    raw = read_bytes(path, fmt)
    if b"\x00" in raw[:65536]:
        raise DataError(path, "not a text file (contains NUL bytes)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _lines_until_header(
    text: str, comment: str | None, skip_lines: int
) -> tuple[list[str], str, int]:
    """Scan ``text`` for the header: the first non-blank line not starting with ``comment``,
    after ``skip_lines`` such lines. Returns (lines before it, the header line, offset of the
    character after it); the header is ``""`` when there is none."""
    before: list[str] = []
    pos, seen = 0, 0
    while pos < len(text):
        nl = text.find("\n", pos)
        nl = len(text) if nl < 0 else nl
        line = text[pos:nl]
        stripped = line.strip()
        if stripped and not (comment and stripped.startswith(comment)):
            if seen == skip_lines:
                return before, line, nl + 1
            seen += 1
        before.append(line)
        pos = nl + 1
    return before, "", len(text)


WHITESPACE_SEP = r"\s+"  # what sep="whitespace" becomes without a tab in the header


def _split_fields(line: str, sep: str) -> list[str]:
    pattern = sep if sep == WHITESPACE_SEP else re.escape(sep)
    return [c.strip().strip('"') for c in re.split(pattern, line.strip())]


def _line_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (offset of its LF, or the end of ``a``) of every line of the bytes ``a``;
    there is no line after a final LF."""
    ends = np.flatnonzero(a == ord("\n"))
    if len(ends) == 0 or ends[-1] != len(a) - 1:
        ends = np.append(ends, len(a))
    starts = np.concatenate(([0], ends[:-1] + 1))
    return starts, ends


def _per_line(marks: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """How many of the sorted offsets ``marks`` fall on each line (lines ending at ``ends``)."""
    return np.diff(np.searchsorted(marks, ends), prepend=0)


def field_counts(buf: bytes, sep: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(starts, ends, fields)`` of every line of ``buf`` (LF line ends): byte offsets and the
    number of fields as pandas' C parser splits the line, quotes not considered. A one-byte
    ``sep``: separators + 1, 0 for an empty line; :data:`WHITESPACE_SEP`: runs of characters
    other than blank and tab, 0 for a blank line. Vectorised (numpy on the bytes): 60-80 ms
    for the 38 MB US-Tw3 file. Other separators (regular expressions, non-ASCII) are split line
    by line in Python, as pandas' Python engine does."""
    a = np.frombuffer(buf, dtype=np.uint8)
    starts, ends = _line_bounds(a)
    if sep == WHITESPACE_SEP:
        text = (a != ord(" ")) & (a != ord("\t")) & (a != ord("\n"))
        first = text.copy()
        first[1:] &= ~text[:-1]  # the first byte of each field
        return starts, ends, _per_line(np.flatnonzero(first), ends)
    if len(sep) == 1 and sep.isascii():
        fields = _per_line(np.flatnonzero(a == ord(sep)), ends) + 1
        fields[ends == starts] = 0
        return starts, ends, fields
    lines = buf.decode("utf-8").split("\n")[: len(starts)]
    pattern = re.compile(sep if len(sep) > 1 else re.escape(sep))
    fields = np.array([len(pattern.split(x)) if x.strip() else 0 for x in lines], dtype=np.int64)
    return starts, ends, fields


def _split_data_line(line: str, sep: str) -> list[str]:
    """One data line split as pandas does, quotes included (for the few lines that need it)."""
    if sep == WHITESPACE_SEP:
        return line.split()
    if len(sep) == 1:
        return next(csv.reader([line], delimiter=sep)) if '"' in line else line.split(sep)
    return re.split(sep, line)


def ragged_lines(
    buf: bytes, sep: str, n_fields: int, n_optional: int = 0
) -> tuple[list[tuple[int, int]], bool]:
    """Lines of ``buf`` (the data lines, LF line ends) whose number of fields is not the
    header's ``n_fields``: ``([(0-based line, fields), ...], extra)``.

    Fine, so not listed: blank lines (nothing but blanks and tabs, none of them the separator:
    pandas skips them); a line with empty fields past the header (trailing separators:
    ``extra`` is then True, and the parser must be told to drop them); a line without the last
    ``n_optional`` fields when those header names are empty (a header with trailing
    separators); a separator inside a quoted field. Fields are counted on the bytes first
    (:func:`field_counts`); only lines that look wrong are split again in Python."""
    starts, ends, fields = field_counts(buf, sep)
    n_min = n_fields - n_optional
    wrong = (fields > 0) & ((fields < n_min) | (fields > n_fields))
    extra = False
    if len(sep) == 1 and sep.isascii():
        last = np.frombuffer(buf, dtype=np.uint8)[np.maximum(ends - 1, 0)]
        one_trailing = (fields == n_fields + 1) & (last == ord(sep))  # "...,-9999," is fine
        extra = bool(one_trailing.any())
        wrong &= ~one_trailing
    bad: list[tuple[int, int]] = []
    for i in np.flatnonzero(wrong):
        line = buf[starts[i] : ends[i]].decode("utf-8")
        if not line.strip(" \t") and not (len(sep) == 1 and sep in line):
            continue  # blank: pandas skips it (a line of blanks and tab separators is a row)
        cells = _split_data_line(line, sep)
        if n_min <= len(cells) <= n_fields:
            continue  # a separator in a quoted field
        if len(cells) > n_fields and not any(c.strip() for c in cells[n_fields:]):
            extra = True
            continue
        bad.append((int(i), len(cells)))
    return bad, extra


def _ragged_error(
    path: Path, bad: Sequence[tuple[int, int]], n_fields: int, first_line: int, cut: bool
) -> DataError:
    """The error for lines with a wrong number of fields (``first_line``: the file line number
    of data line 0; ``cut``: the only bad line is the last one, short, without a line end)."""
    line, count = bad[0]
    problem = (
        f"line {first_line + line} has {count} field{'s' if count != 1 else ''}, "
        f"the header has {n_fields}: "
    )
    if cut:
        problem += "a truncated file? (it is the last line, with no line end)"
        return DataError(path, problem)
    problem += "a truncated or ragged file?"
    if len(bad) == 1:
        return DataError(path, problem)
    return DataError(
        path,
        problem,
        n_rows=len(bad),
        examples=[f"line {first_line + i}: {c} fields" for i, c in bad[:5]],
    )


def parse_delimited(
    path: Path,
    text: str,
    *,
    sep: str = ",",
    comment: str | None = "#",
    skip_lines: int = 0,
    units_line: bool = False,
    usecols: Callable[[list[str]], Sequence[str]] | None = None,
) -> RawTable:
    """Split ``text`` into preamble, header (and units line) and a DataFrame of the data rows
    (values as pandas infers them: numbers, or strings where a cell is not a number).
    ``sep="whitespace"``: tabs if the header has one, else any run of blanks. ``usecols``
    picks the columns to parse from the header (all when None).

    Every data line must have as many fields as the header (:func:`ragged_lines`: empty fields
    past the header, i.e. trailing separators, and blank lines are fine); otherwise a
    :class:`DataError` names the file line (1-based, as an editor shows it) and both counts,
    e.g. ``line 20934 has 12 fields, the header has 50: a truncated or ragged file?``. This is
    what catches a file cut mid-line (an interrupted download): its last line is short. A cut
    inside the last field cannot be detected: the line has all its fields and its last number
    is merely shorter (``2.3`` for ``2.3456``), as is a cut right at a line end; a missing final
    line end alone is fine. Quoted fields spanning lines are not supported (they read as
    ragged lines)."""
    preamble, header_line, offset = _lines_until_header(text, comment, skip_lines)
    if not header_line:
        raise DataError(path, "file is empty (no header line)", expected="a header and data rows")
    if sep == "whitespace":
        sep = "\t" if "\t" in header_line else WHITESPACE_SEP
    header = _split_fields(header_line, sep)
    units: dict[str, str] = {}
    if units_line:
        nl = text.find("\n", offset)
        nl = len(text) if nl < 0 else nl
        unit_cells = _split_fields(text[offset:nl], sep)
        if not any(unit_cells):
            raise DataError(path, "no units line after the header", expected="a units line")
        units = dict(zip(header, unit_cells, strict=False))
        offset = nl + 1
    body = text[offset:]
    if not body.strip():
        raise DataError(path, "file has a header but no data rows", expected="data rows")
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise DataError(path, f"duplicated column names in the header: {dupes}")
    n_before = text.count("\n", 0, offset)  # lines above the first data line
    buf = body.encode("utf-8")  # pandas parses bytes faster than a StringIO
    # a header ending in a separator names an empty column (one at most: no duplicates)
    bad, extra = ragged_lines(buf, sep, len(header), n_optional=int(header[-1] == ""))
    if bad:
        last = buf.count(b"\n") if not buf.endswith(b"\n") else -1  # the unterminated line
        cut = len(bad) == 1 and bad[0][0] == last and bad[0][1] < len(header)
        raise _ragged_error(path, bad, len(header), n_before + 1, cut)
    columns: list[str] | None = None
    if usecols is not None:
        columns = list(dict.fromkeys(usecols(header)))
    elif extra:  # pandas drops empty fields past the header only when told which to keep
        columns = header
    try:
        data = pd.read_csv(
            io.BytesIO(buf),
            sep=sep,
            header=None,
            names=header,
            usecols=columns,
            index_col=False,
            skip_blank_lines=True,
            keep_default_na=True,
            low_memory=False,
        )
    except (pd.errors.ParserError, ValueError) as exc:
        msg = re.sub(
            r"line (\d+)", lambda m: f"line {int(m.group(1)) + n_before}", str(exc).strip()
        ).splitlines()[-1]
        raise DataError(
            path,
            f"malformed data rows: {msg}",
            expected=f"{len(header)} fields per row, separated by {sep!r}",
        ) from None
    if data.empty:
        raise DataError(path, "file has a header but no data rows", expected="data rows")
    return RawTable(path, data, header, preamble, units, header_line)


# --- value helpers --------------------------------------------------------------------------
def _label(x: Any) -> str:
    return x.strftime("%Y-%m-%d %H:%M") if isinstance(x, pd.Timestamp) else str(x)


def _examples(labels: pd.Series | pd.Index, values: pd.Series, n: int = 5) -> list[str]:
    """``"<row label>: <value>"`` for the first ``n`` rows (labels: timestamps or row names)."""
    return [f"{_label(lab)}: {val!r}" for lab, val in zip(labels[:n], values[:n], strict=False)]


def to_numeric(raw: RawTable, column: str, row_labels: pd.Series, cfg: IngestConfig) -> pd.Series:
    """Column ``column`` as float64 with missing codes as NaN; a cell that is not a number is an
    error naming the column, how many rows and examples (or missing, ``non_numeric: missing``)."""
    s = raw.data[column]
    if not pd.api.types.is_numeric_dtype(s) or pd.api.types.is_bool_dtype(s):
        num = pd.to_numeric(s, errors="coerce")
        bad = s.notna() & num.isna()
        if bad.any():
            if cfg.non_numeric == "error":
                raise DataError(
                    raw.path,
                    "cells that are not numbers",
                    column=column,
                    n_rows=int(bad.sum()),
                    examples=_examples(row_labels[bad], s[bad]),
                    expected="numbers (missing as -9999 or empty)",
                )
            log.warning(
                "%s: column %s: %d non-numeric cells set missing", raw.path, column, bad.sum()
            )
        s = num
    values = s.to_numpy(dtype=np.float64, na_value=np.nan)
    values = np.where(
        np.isin(values, np.asarray(cfg.missing_codes, dtype=np.float64)), np.nan, values
    )
    return pd.Series(values, index=raw.data.index, name=column)


def to_qc_flags(values: pd.Series, path: Path, column: str, row_labels: pd.Series) -> pd.Series:
    """Float flags (NaN where missing) -> nullable Int8; non-integer flags are an error."""
    v = values.to_numpy(dtype=np.float64)
    finite = np.isfinite(v)
    bad = finite & ((v != np.round(v)) | (np.abs(v) > 127))
    if bad.any():
        mask = pd.Series(bad, index=values.index)
        raise DataError(
            path,
            "quality flags that are not small integers",
            column=column,
            n_rows=int(bad.sum()),
            examples=_examples(row_labels[mask], values[mask]),
            expected="SSITC flags 0, 1, 2",
        )
    out = pd.array(np.where(finite, v, 0).astype(np.int8), dtype=schema.QC_DTYPE)
    out[~finite] = pd.NA
    return pd.Series(out, index=values.index)


def site_timezone(utc_offset_hours: float) -> dt.timezone:
    return dt.timezone(dt.timedelta(hours=utc_offset_hours))


def parse_timestamps(raw: RawTable, column: str, fmt: str, tz: dt.timezone) -> pd.Series:
    """Column ``column`` (``YYYYMMDDHHMM`` numbers by default) -> tz-aware timestamps."""
    if column not in raw.data.columns:
        raise DataError(raw.path, "missing timestamp column", column=column)
    s = raw.data[column]
    if pd.api.types.is_float_dtype(s):
        finite = s.notna() & np.isfinite(s)
        if finite.all() and (s == s.round()).all():
            s = s.astype(np.int64)
    if fmt == "%Y%m%d%H%M" and pd.api.types.is_integer_dtype(s):
        v = s.to_numpy(dtype=np.int64)
        parts = {
            "year": v // 10**8,
            "month": v // 10**6 % 100,
            "day": v // 10**4 % 100,
            "hour": v // 100 % 100,
            "minute": v % 100,
        }
        ts = pd.to_datetime(pd.DataFrame(parts, index=s.index), errors="coerce")
    else:
        ts = pd.to_datetime(s.astype(str).str.strip(), format=fmt, errors="coerce")
    bad = ts.isna()
    if bad.any():
        raise DataError(
            raw.path,
            "timestamps that cannot be read",
            column=column,
            n_rows=int(bad.sum()),
            examples=_examples(
                pd.Series(raw.data.index[bad] + 1).map("data row {}".format), s[bad]
            ),
            expected=f"timestamps in the format {fmt!r}, none missing",
        )
    return ts.dt.tz_localize(tz).dt.as_unit(schema.TIMESTAMP_UNIT)


# --- mapping onto the canonical table -------------------------------------------------------
def sniff_format(header: Sequence[str]) -> str | None:
    """Best guess of a file's format from its header, for error messages."""
    cols = set(header)
    if {"Year", "DoY", "Hour"} <= cols:
        return "reddyproc"
    if "NEE_VUT_REF" in cols:
        return "fluxnet2015"
    if {"TIMESTAMP_START", "TIMESTAMP_END"} <= cols:
        return "ameriflux_base"
    if "TIMESTAMP_END" in cols and any(re.fullmatch(r"FC_\d+_\d+_\d+", c) for c in cols):
        return "europe_fluxdata"
    return None


def column_picker(
    defaults: Candidates, site: SiteConfig, time_columns: Sequence[str], qc_suffix: str = ""
) -> Callable[[list[str]], list[str]]:
    """The columns a reader needs from a header (to parse only those): time columns, the
    source of every canonical column (site override or first default found) and, with
    ``qc_suffix``, each source's ``<column><qc_suffix>`` flag column."""

    def pick(header: list[str]) -> list[str]:
        present = set(header)
        cols = [c for c in time_columns if c in present]
        for name in (*schema.FLUX_COLUMNS, *schema.FLUX_QC_COLUMNS):
            cands = (site.columns[name],) if name in site.columns else defaults.get(name, ())
            col = next((c for c in cands if c in present), None)
            if col is not None:
                cols.append(col)
                if qc_suffix and f"{col}{qc_suffix}" in present:
                    cols.append(f"{col}{qc_suffix}")
        return cols

    return pick


def _wrong_format(raw: RawTable, fmt: str, missing: str) -> DataError:
    tokens = [t.strip().strip('"') for t in re.split(r"[,;\t]|\s+", raw.header_line.strip())]
    guess = sniff_format(tokens)
    hint = f"; it looks like {guess} (set flux_sites.<site>.format)" if guess else ""
    head = ", ".join(tokens[:6])
    return DataError(
        raw.path,
        f"not in the {fmt} format: no column {missing} (header starts {head}){hint}",
        expected=f"a file in the {fmt} format",
    )


def resolve_columns(
    raw: RawTable, defaults: Candidates, site: SiteConfig, cfg: IngestConfig, fmt: str
) -> dict[str, str]:
    """canonical name -> source column found in the header. Site overrides must exist;
    required columns must be found; other columns absent from the file are left out."""
    header = set(raw.header)
    found: dict[str, str] = {}
    for name in (*schema.FLUX_COLUMNS, *schema.FLUX_QC_COLUMNS):
        if name in site.columns:
            col = site.columns[name]
            if col not in header:
                raise DataError(
                    raw.path,
                    f"column {col!r} (flux_sites.<site>.columns.{name}) is not in the file",
                    column=col,
                    expected=f"one of the header's columns: {', '.join(raw.header[:8])}, ...",
                )
            found[name] = col
            continue
        for cand in defaults.get(name, ()):
            if cand in header:
                found[name] = cand
                break
    for name in cfg.required_columns:
        if name not in found:
            tried = site.columns.get(name) or " or ".join(defaults.get(name, ())) or "(none)"
            raise DataError(
                raw.path,
                f"missing required column {tried} (for {name})",
                column=tried,
                expected=f"{tried} in a {fmt} file, or flux_sites.<site>.columns.{name}",
            )
    absent = [n for n in schema.FLUX_COLUMNS if n not in found]
    if absent:
        log.info("%s: no source column for %s (left missing)", raw.path.name, ", ".join(absent))
    return found


def build_table(
    raw: RawTable,
    found: Mapping[str, str],
    start: pd.Series,
    end: pd.Series,
    site_id: str,
    site: SiteConfig,
    cfg: IngestConfig,
    source_units: Mapping[str, str] | None = None,
    masks: Mapping[str, pd.Series] | None = None,
) -> pd.DataFrame:
    """The canonical table from the mapped columns: float64 values in canonical units (unit
    conversion from ``site.units`` or ``source_units``), Int8 flags, site metadata in attrs.
    ``masks``: canonical name -> boolean Series of values to set missing (e.g. gap-filled)."""
    labels = start  # rows are named by their start time in error messages
    cols: dict[str, Any] = {
        schema.TIMESTAMP_START: start.reset_index(drop=True),
        schema.TIMESTAMP_END: end.reset_index(drop=True),
        schema.SITE_ID: pd.Series([site_id] * len(start), dtype="str"),
    }
    units = {**(source_units or {}), **site.units}
    for name, unit in schema.FLUX_COLUMNS.items():
        if name not in found:
            cols[name] = np.full(len(start), np.nan)
            continue
        values = to_numeric(raw, found[name], labels, cfg).to_numpy()
        if masks and name in masks:
            values = np.where(masks[name].to_numpy(dtype=bool), np.nan, values)
        src_unit = units.get(name)
        if src_unit:
            conv = schema.unit_conversion(src_unit, unit)
            if conv is None:
                known = schema.normalise_unit(src_unit) in set(schema.FLUX_COLUMNS.values()) | {
                    "K",
                    "Pa",
                    "kPa",
                    "hPa",
                }
                if known:
                    raise DataError(
                        raw.path,
                        f"unit {src_unit!r} cannot be converted to {unit}",
                        column=found[name],
                        expected=f"{name} in {unit} (or a convertible unit)",
                    )
                log.warning(
                    "%s: column %s: unknown unit %r, assumed to be %s",
                    raw.path.name,
                    found[name],
                    src_unit,
                    unit,
                )
            elif conv != (1.0, 0.0):
                log.info("%s: %s converted %s -> %s", raw.path.name, found[name], src_unit, unit)
                values = values * conv[0] + conv[1]
        if name == schema.TAU:
            values = values * site.tau_sign
        cols[name] = values
    for name in schema.FLUX_QC_COLUMNS:
        if name in found:
            flags = to_numeric(raw, found[name], labels, cfg)
            cols[name] = to_qc_flags(flags, raw.path, found[name], labels).reset_index(drop=True)
        else:
            cols[name] = pd.array([pd.NA] * len(start), dtype=schema.QC_DTYPE)
    df = pd.DataFrame(cols)
    df.attrs[schema.SITE_ATTR] = asdict(site.site_meta(site_id))
    df.attrs[schema.SOURCE_ATTR] = str(raw.path)
    return df


def _check_site_line(raw: RawTable, site_id: str) -> None:
    """AmeriFlux files start with ``# Site: <id>``: refuse a file of another site."""
    for line in raw.preamble:
        m = re.match(r"#\s*Site:\s*(\S+)", line.strip())
        if m and m.group(1) != site_id:
            raise DataError(
                raw.path,
                f"the file is for site {m.group(1)}, not {site_id}",
                expected=f"a file of {site_id} (check flux_sites.{site_id}.file)",
            )


# --- the readers ----------------------------------------------------------------------------
def read_ameriflux_base(
    path: Path, site_id: str, site: SiteConfig, cfg: IngestConfig
) -> pd.DataFrame:
    """AmeriFlux BASE half-hourly CSV: ``# Site:``/``# Version:`` comment lines, a blank line,
    then a header with ``TIMESTAMP_START``, ``TIMESTAMP_END`` (YYYYMMDDHHMM, local standard
    time); -9999 is missing; mixed CRLF/LF line endings."""
    times = ("TIMESTAMP_START", "TIMESTAMP_END")
    pick = column_picker(AMERIFLUX_COLUMNS, site, times)
    raw = parse_delimited(
        path, read_text(path, "ameriflux_base"), sep=",", comment="#", usecols=pick
    )
    for col in times:
        if col not in raw.header:
            raise _wrong_format(raw, "ameriflux_base", col)
    _check_site_line(raw, site_id)
    tz = site_timezone(site.meta.utc_offset_hours)
    start = parse_timestamps(raw, "TIMESTAMP_START", "%Y%m%d%H%M", tz)
    end = parse_timestamps(raw, "TIMESTAMP_END", "%Y%m%d%H%M", tz)
    found = resolve_columns(raw, AMERIFLUX_COLUMNS, site, cfg, "ameriflux_base")
    return build_table(raw, found, start, end, site_id, site, cfg)


def read_europe_fluxdata(
    path: Path, site_id: str, site: SiteConfig, cfg: IngestConfig
) -> pd.DataFrame:
    """europe-fluxdata.eu CSV: one header line, ``TIMESTAMP_END`` (YYYYMMDDHHMM) as the only time
    column, ``NAME_H_V_R`` column names. The interval start is ``end - step_minutes``."""
    pick = column_picker(EUROPE_FLUXDATA_COLUMNS, site, ("TIMESTAMP_END", "TIMESTAMP_START"))
    raw = parse_delimited(
        path, read_text(path, "europe_fluxdata"), sep=",", comment="#", usecols=pick
    )
    if "TIMESTAMP_END" not in raw.header:
        raise _wrong_format(raw, "europe_fluxdata", "TIMESTAMP_END")
    if "TIMESTAMP_START" in raw.header:
        raise DataError(
            path,
            "not in the europe_fluxdata format: it has TIMESTAMP_START (an AmeriFlux BASE file?)",
            expected="format: ameriflux_base for files with TIMESTAMP_START and TIMESTAMP_END",
        )
    tz = site_timezone(site.meta.utc_offset_hours)
    end = parse_timestamps(raw, "TIMESTAMP_END", "%Y%m%d%H%M", tz)
    start = end - pd.Timedelta(minutes=site.step_minutes)
    found = resolve_columns(raw, EUROPE_FLUXDATA_COLUMNS, site, cfg, "europe_fluxdata")
    return build_table(raw, found, start, end, site_id, site, cfg)


def read_fluxnet2015(
    path: Path, site_id: str, site: SiteConfig, cfg: IngestConfig
) -> pd.DataFrame:
    """FLUXNET2015 FULLSET half-hourly CSV (``FLX_<site>_FLUXNET2015_FULLSET_HH_*.csv``).

    Its ``*_QC`` columns are gap-filling flags (0 measured, 1-3 gap-filled), not SSITC flags: with
    ``fluxnet2015_measured_only`` (default) every gap-filled value is set missing, so the table
    holds observations only, like the other formats; the SSITC flag columns stay missing.
    ``NEE_VUT_REF`` includes the storage term (AmeriFlux ``FC`` does not)."""
    times = ("TIMESTAMP_START", "TIMESTAMP_END")
    pick = column_picker(FLUXNET2015_COLUMNS, site, times, qc_suffix="_QC")
    raw = parse_delimited(path, read_text(path, "fluxnet2015"), sep=",", comment="#", usecols=pick)
    for col in times:
        if col not in raw.header:
            raise _wrong_format(raw, "fluxnet2015", col)
    if "NEE_VUT_REF" not in raw.header and schema.NEE not in site.columns:
        raise _wrong_format(raw, "fluxnet2015", "NEE_VUT_REF")
    tz = site_timezone(site.meta.utc_offset_hours)
    start = parse_timestamps(raw, "TIMESTAMP_START", "%Y%m%d%H%M", tz)
    end = parse_timestamps(raw, "TIMESTAMP_END", "%Y%m%d%H%M", tz)
    found = resolve_columns(raw, FLUXNET2015_COLUMNS, site, cfg, "fluxnet2015")
    masks: dict[str, pd.Series] = {}
    if cfg.fluxnet2015_measured_only:
        for name, col in found.items():
            qc_col = f"{col}_QC"
            if name in schema.FLUX_COLUMNS and qc_col in raw.header:
                qc = to_numeric(raw, qc_col, start, cfg)
                masks[name] = qc.fillna(0) > 0
                log.info(
                    "%s: %s: %d gap-filled values set missing",
                    path.name,
                    col,
                    int(masks[name].sum()),
                )
    return build_table(raw, found, start, end, site_id, site, cfg, masks=masks)


def reddyproc_timestamps(
    raw: RawTable, tz: dt.timezone, step_minutes: int
) -> tuple[pd.Series, pd.Series]:
    """``Year``, ``DoY`` (1..366), ``Hour`` (decimal, 0.5..24 for half-hours: the END of the
    interval, as REddyProc expects) -> interval start and end."""
    labels = pd.Series(raw.data.index + 1, name="row").astype(str).radd("data row ")
    cfg = IngestConfig(missing_codes=())
    year, doy, hour = (to_numeric(raw, c, labels, cfg) for c in ("Year", "DoY", "Hour"))
    bad = (
        year.isna()
        | doy.isna()
        | hour.isna()
        | (doy < 1)
        | (doy > 366)
        | (hour < 0)
        | (hour > 24)
        | (year != year.round())
        | (doy != doy.round())
    )
    if bad.any():
        ex = raw.data.loc[bad, ["Year", "DoY", "Hour"]].astype(str).agg(" ".join, axis=1)
        raise DataError(
            raw.path,
            "time columns Year DoY Hour out of range",
            column="Year/DoY/Hour",
            n_rows=int(bad.sum()),
            examples=_examples(labels[bad], ex),
            expected="Year, DoY 1..366, Hour 0..24",
        )
    base = pd.to_datetime(year.astype(np.int64).astype(str) + "-01-01", format="%Y-%m-%d")
    end = base + pd.to_timedelta(doy - 1, unit="D") + pd.to_timedelta(hour * 60, unit="min")
    end = end.dt.round("min").dt.tz_localize(tz).dt.as_unit(schema.TIMESTAMP_UNIT)
    return end - pd.Timedelta(minutes=step_minutes), end


def read_reddyproc(path: Path, site_id: str, site: SiteConfig, cfg: IngestConfig) -> pd.DataFrame:
    """REddyProc text input (``Example_DETha98.txt`` layout): tab- or space-separated, a header
    line, a units line, ``Year DoY Hour`` time columns (Hour = end of the interval), -9999
    missing; line endings may be CR only (old Mac exports). Units from the units line are
    converted to the canonical ones."""
    raw = parse_delimited(
        path, read_text(path, "reddyproc"), sep="whitespace", comment="#", units_line=True
    )
    for col in ("Year", "DoY", "Hour"):
        if col not in raw.header:
            raise _wrong_format(raw, "reddyproc", col)
    start, end = reddyproc_timestamps(
        raw, site_timezone(site.meta.utc_offset_hours), site.step_minutes
    )
    found = resolve_columns(raw, REDDYPROC_COLUMNS, site, cfg, "reddyproc")
    units = {
        name: raw.units[col]
        for name, col in found.items()
        if name in schema.FLUX_COLUMNS and raw.units.get(col, "-") not in ("-", "")
    }
    return build_table(raw, found, start, end, site_id, site, cfg, source_units=units)


def generic_timestamps(
    raw: RawTable, opts: TimestampConfig, tz: dt.timezone, step_minutes: int
) -> tuple[pd.Series, pd.Series]:
    step = pd.Timedelta(minutes=step_minutes)
    if opts.column is None:
        assert opts.start_column is not None and opts.end_column is not None
        return (
            parse_timestamps(raw, opts.start_column, opts.format, tz),
            parse_timestamps(raw, opts.end_column, opts.format, tz),
        )
    ts = parse_timestamps(raw, opts.column, opts.format, tz)
    shift = {"start": pd.Timedelta(0), "middle": step / 2, "end": step}[opts.refers_to]
    start = ts - shift
    return start, start + step


def read_generic_csv(
    path: Path, site_id: str, site: SiteConfig, cfg: IngestConfig
) -> pd.DataFrame:
    """Any delimited text file described in params: ``reader_options`` (separator, comment
    character, lines to skip, units line, timestamp column(s) and format), ``columns`` (the
    column map, canonical name -> column in the file) and ``units`` (source units)."""
    opts = site.reader_options
    assert opts is not None  # SiteConfig checks this
    raw = parse_delimited(
        path,
        read_text(path, "generic_csv"),
        sep=opts.sep,
        comment=opts.comment,
        skip_lines=opts.skip_lines,
        units_line=opts.units_line,
    )
    tz = site_timezone(site.meta.utc_offset_hours)
    start, end = generic_timestamps(raw, opts.timestamp, tz, site.step_minutes)
    found = resolve_columns(raw, {}, site, cfg, "generic_csv")
    units = {n: raw.units[c] for n, c in found.items() if raw.units.get(c, "-") not in ("-", "")}
    return build_table(raw, found, start, end, site_id, site, cfg, source_units=units)


Reader = Callable[[Path, str, SiteConfig, IngestConfig], pd.DataFrame]
READERS: dict[str, Reader] = {
    "ameriflux_base": read_ameriflux_base,
    "europe_fluxdata": read_europe_fluxdata,
    "fluxnet2015": read_fluxnet2015,
    "reddyproc": read_reddyproc,
    "generic_csv": read_generic_csv,
}


def read_flux_file(path: Path, site_id: str, site: SiteConfig, cfg: IngestConfig) -> pd.DataFrame:
    """Read ``path`` with the reader of ``site.format``."""
    df = READERS[site.format](Path(path), site_id, site, cfg)
    log.info("%s: %d rows read as %s", Path(path).name, len(df), site.format)
    return df


# --- site metadata --------------------------------------------------------------------------
def site_meta_from_attrs(
    attrs: Mapping[str, Any], source: str | Path = "<table>"
) -> schema.SiteMeta:
    meta = attrs.get(schema.SITE_ATTR)
    if isinstance(meta, schema.SiteMeta):
        return meta
    if not isinstance(meta, Mapping):
        raise DataError(
            source,
            "no site metadata (attrs['site']) in the table",
            expected="a table written by ingest_flux",
        )
    try:
        return schema.SiteMeta(
            site_id=str(meta["site_id"]),
            latitude=float(meta["latitude"]),
            longitude=float(meta["longitude"]),
            utc_offset_hours=float(meta["utc_offset_hours"]),
            elevation_m=None if meta.get("elevation_m") is None else float(meta["elevation_m"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(source, f"incomplete site metadata: {exc}") from None


def read_site_meta(path: str | Path) -> schema.SiteMeta:
    """The :class:`~pernn.schema.SiteMeta` stored in a flux parquet file's schema metadata
    (pandas keeps ``DataFrame.attrs`` there), without reading the data."""
    import pyarrow.parquet as pq

    path = Path(path)
    try:
        md = pq.read_schema(path).metadata or {}
    except (OSError, ValueError) as exc:
        raise DataError(path, f"not a readable parquet file: {exc}") from None
    attrs: dict[str, Any] = {}
    if b"PANDAS_ATTRS" in md:
        attrs = json.loads(md[b"PANDAS_ATTRS"])
    elif b"pandas" in md:
        attrs = json.loads(md[b"pandas"]).get("attrs", {})
    return site_meta_from_attrs(attrs, path)
