import datetime as dt
import logging
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
from flux_helpers import (
    FLUXNET,
    FR_META,
    FR_SLICE,
    GENERIC,
    REDDYPROC_CR,
    US_SLICE,
    generic_site,
    raw_us_slice,
    site,
)

from pernn import io, schema
from pernn.errors import DataError
from pernn.flux.config import IngestConfig, SiteConfig
from pernn.flux.readers import WHITESPACE_SEP, ragged_lines, read_flux_file, read_site_meta

CFG = IngestConfig()
PST = dt.timezone(dt.timedelta(hours=-8))


def read_us(path=US_SLICE, **extra):
    return read_flux_file(path, "US-Tw3", site(**extra), CFG)


def test_ameriflux_slice_has_its_real_quirks():
    raw = US_SLICE.read_bytes()
    assert raw.startswith(b"# Site: US-Tw3\r\n# Version: 5-5\r\n\n")  # CRLF, then a bare LF
    assert b"-9999" in raw


def test_ameriflux_base_reads_canonical_table():
    df = read_us()
    raw = raw_us_slice()
    assert list(df.columns) == list(schema.FLUX_TABLE_COLUMNS)
    assert len(df) == len(raw) == 672
    assert df[schema.TIMESTAMP_START].iloc[0] == pd.Timestamp("2017-02-20 00:00", tz=PST)
    assert df[schema.TIMESTAMP_END].iloc[-1] == pd.Timestamp("2017-03-06 00:00", tz=PST)
    assert str(df[schema.TIMESTAMP_START].dtype) == "datetime64[us, UTC-08:00]"
    assert (df[schema.TIMESTAMP_END] - df[schema.TIMESTAMP_START] == pd.Timedelta("30min")).all()
    assert set(df[schema.SITE_ID]) == {"US-Tw3"}
    mapping = {
        schema.NEE: "FC",
        schema.TA: "TA",
        schema.SW_IN: "SW_IN",
        schema.VPD: "VPD_PI",
        schema.RH: "RH",
        schema.USTAR: "USTAR",
        schema.TS1: "TS_1_1_1",
        schema.TS2: "TS_1_2_1",
        schema.H: "H",
        schema.LE: "LE",
        schema.TAU: "TAU",
        schema.PA: "PA",
    }
    for canon, col in mapping.items():
        assert df[canon].dtype == np.float64
        np.testing.assert_array_equal(df[canon].to_numpy(), raw[col].to_numpy(), err_msg=canon)
    # -9999 became NaN, nothing else did
    assert df[schema.NEE].isna().sum() == (raw["FC"].isna()).sum() > 0
    assert df[schema.NEE_QC].dtype == "Int8"
    np.testing.assert_array_equal(
        df[schema.NEE_QC].to_numpy(dtype=float, na_value=np.nan), raw["FC_SSITC_TEST"].to_numpy()
    )


def test_site_meta_round_trips_through_parquet(tmp_path):
    df = read_us()
    io.write_parquet(df, tmp_path / "t.parquet")
    meta = read_site_meta(tmp_path / "t.parquet")
    assert meta == schema.SiteMeta("US-Tw3", 38.1159, -121.6467, -8.0, -9.0)
    back = io.read_parquet(tmp_path / "t.parquet")
    pd.testing.assert_frame_equal(back, df)
    assert back.attrs[schema.SOURCE_ATTR] == str(US_SLICE)


def test_read_site_meta_of_a_table_without_it(tmp_path):
    io.write_parquet(pd.DataFrame({"x": [1.0]}), tmp_path / "plain.parquet")
    with pytest.raises(DataError, match="no site metadata"):
        read_site_meta(tmp_path / "plain.parquet")


def test_file_of_another_site_is_refused():
    with pytest.raises(DataError, match="the file is for site US-Tw3, not US-Tw1"):
        read_flux_file(US_SLICE, "US-Tw1", site(), CFG)


def test_europe_fluxdata_end_timestamps_tau_sign_and_units():
    raw = pd.read_csv(FR_SLICE, na_values=[-9999])
    df = read_flux_file(FR_SLICE, "FR-Hes", site("europe_fluxdata", FR_META, tau_sign=-1), CFG)
    cet = dt.timezone(dt.timedelta(hours=1))
    assert len(df) == len(raw) == 480
    assert df[schema.TIMESTAMP_END].iloc[0] == pd.Timestamp("2016-06-01 00:30", tz=cet)
    assert df[schema.TIMESTAMP_START].iloc[0] == pd.Timestamp("2016-06-01 00:00", tz=cet)
    np.testing.assert_array_equal(df[schema.TAU].to_numpy(), -raw["TAU_1_1_1"].to_numpy())
    assert (df[schema.TAU].dropna() < 0).all()  # canonical sign: downward momentum flux < 0
    np.testing.assert_array_equal(df[schema.TS2].to_numpy(), raw["TS_1_2_1"].to_numpy())
    assert df[schema.PA].between(94, 101).all()  # kPa, as the file gives it


def test_reddyproc_cr_only_file_equals_the_ameriflux_slice():
    assert b"\n" not in REDDYPROC_CR.read_bytes()  # CR-only line endings
    rp = read_flux_file(REDDYPROC_CR, "US-Tw3", site("reddyproc"), CFG)
    af = read_us()
    pd.testing.assert_series_equal(rp[schema.TIMESTAMP_START], af[schema.TIMESTAMP_START])
    pd.testing.assert_series_equal(rp[schema.TIMESTAMP_END], af[schema.TIMESTAMP_END])
    nee = af[schema.NEE].where(af[schema.NEE_QC] < 2)  # the conversion dropped flag-2 NEE
    np.testing.assert_allclose(rp[schema.NEE], nee, atol=5e-5)
    for col in (schema.TA, schema.SW_IN, schema.VPD, schema.RH, schema.USTAR, schema.TS1):
        np.testing.assert_allclose(rp[col], af[col], atol=6e-4, err_msg=col)
    assert rp[schema.TAU].isna().all() and rp[schema.NEE_QC].isna().all()


@pytest.mark.parametrize("eol", [b"\n", b"\r\n"])
def test_reddyproc_reads_the_same_with_any_line_ending(tmp_path, eol):
    path = tmp_path / "rp.txt"
    path.write_bytes(REDDYPROC_CR.read_bytes().replace(b"\r", eol))
    a = read_flux_file(path, "US-Tw3", site("reddyproc"), CFG)
    b = read_flux_file(REDDYPROC_CR, "US-Tw3", site("reddyproc"), CFG)
    pd.testing.assert_frame_equal(a, b)


def test_reddyproc_units_line_is_applied(tmp_path):
    lines = REDDYPROC_CR.read_bytes().decode().split("\r")
    header = lines[0].split("\t")
    vpd = header.index("VPD")
    units = lines[1].split("\t")
    units[vpd] = "kPa"
    rows = []
    for line in lines[2:]:
        if not line:
            continue
        cells = line.split("\t")
        v = float(cells[vpd])
        cells[vpd] = cells[vpd] if v == -9999 else repr(v / 10)
        rows.append("\t".join(cells))
    path = tmp_path / "kpa.txt"
    path.write_text("\n".join([lines[0], "\t".join(units), *rows]) + "\n")
    kpa = read_flux_file(path, "US-Tw3", site("reddyproc"), CFG)
    hpa = read_flux_file(REDDYPROC_CR, "US-Tw3", site("reddyproc"), CFG)
    np.testing.assert_allclose(kpa[schema.VPD], hpa[schema.VPD], rtol=1e-12)
    assert kpa[schema.VPD].notna().sum() == hpa[schema.VPD].notna().sum() > 600


def test_reddyproc_hour_24_is_midnight_of_the_next_day():
    df = read_flux_file(REDDYPROC_CR, "US-Tw3", site("reddyproc"), CFG)
    raw = REDDYPROC_CR.read_bytes().decode().split("\r")
    day_end = next(line for line in raw[2:] if line.split("\t")[2] == "24")
    year, doy = (int(v) for v in day_end.split("\t")[:2])
    expected = pd.Timestamp(f"{year}-01-01", tz=PST) + pd.Timedelta(days=doy)
    assert expected in set(df[schema.TIMESTAMP_END])


def test_fluxnet2015_keeps_measured_values_only():
    af = read_us()
    measured = af[schema.NEE].where(af[schema.NEE_QC] < 2)
    df = read_flux_file(FLUXNET, "US-Tw3", site("fluxnet2015"), CFG)
    np.testing.assert_allclose(df[schema.NEE], measured, atol=5e-5)
    np.testing.assert_allclose(df[schema.TA], af[schema.TA], atol=5e-5)
    assert df[schema.TAU].isna().all()
    assert df[schema.NEE_QC].isna().all()  # gap-fill flags are not SSITC flags
    filled = read_flux_file(
        FLUXNET, "US-Tw3", site("fluxnet2015"), IngestConfig(fluxnet2015_measured_only=False)
    )
    assert filled[schema.NEE].notna().sum() == len(df) > df[schema.NEE].notna().sum() + 100


def test_generic_csv_with_column_map_and_kpa_vpd():
    af = read_us()
    df = read_flux_file(GENERIC, "US-Tw3", generic_site(), CFG)
    pd.testing.assert_series_equal(df[schema.TIMESTAMP_START], af[schema.TIMESTAMP_START])
    np.testing.assert_allclose(df[schema.VPD], af[schema.VPD], atol=1e-4)  # kPa -> hPa
    np.testing.assert_allclose(df[schema.NEE], af[schema.NEE], rtol=1e-5)
    pd.testing.assert_series_equal(df[schema.NEE_QC], af[schema.NEE_QC])


def test_generic_csv_timestamp_refers_to_start(tmp_path):
    df = read_flux_file(
        GENERIC,
        "US-Tw3",
        generic_site(
            reader_options={
                "sep": ";",
                "timestamp": {
                    "column": "DateTime",
                    "format": "%Y-%m-%d %H:%M",
                    "refers_to": "start",
                },
            }
        ),
        CFG,
    )
    assert df[schema.TIMESTAMP_START].iloc[0] == pd.Timestamp("2017-02-20 00:30", tz=PST)


def test_column_override_picks_another_column():
    df = read_us(columns={schema.TS1: "TS_1_2_1"})
    np.testing.assert_array_equal(df[schema.TS1], df[schema.TS2])


# --- bad input: one clear DataError each -----------------------------------------------------
def write_lines(tmp_path, lines, name="bad.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def us_lines():
    return US_SLICE.read_text().splitlines()


def test_empty_file(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_bytes(b"")
    with pytest.raises(DataError, match=r"empty.csv: file is empty"):
        read_us(path)


def test_header_but_no_rows(tmp_path):
    path = write_lines(tmp_path, us_lines()[:4])
    with pytest.raises(DataError, match="has a header but no data rows"):
        read_us(path)


def test_missing_required_column(tmp_path):
    lines = [
        line.replace("FC,", "FCX,", 1) if line.startswith("TIMESTAMP") else line
        for line in us_lines()
    ]
    with pytest.raises(DataError, match=r"missing required column FC or FC_1_1_1 \(for nee"):
        read_us(write_lines(tmp_path, lines))


def test_non_numeric_cells_name_column_rows_and_examples(tmp_path):
    lines = us_lines()
    header = lines[3].split(",")
    ta = header.index("TA")
    for i in (10, 20):
        cells = lines[i].split(",")
        cells[ta] = "n/a?"
        lines[i] = ",".join(cells)
    with pytest.raises(DataError) as err:
        read_us(write_lines(tmp_path, lines))
    msg = str(err.value)
    assert "column TA: cells that are not numbers (2 rows" in msg
    assert "2017-02-20 03:00: 'n/a?'" in msg  # file line 11 = the 7th data row


def test_non_numeric_cells_can_be_set_missing(tmp_path, caplog):
    lines = us_lines()
    lines[10] = lines[10].replace(lines[10].split(",")[13], "oops", 1)
    with caplog.at_level(logging.WARNING):
        df = read_flux_file(
            write_lines(tmp_path, lines), "US-Tw3", site(), IngestConfig(non_numeric="missing")
        )
    assert "non-numeric cells set missing" in caplog.text
    assert np.isnan(df[schema.TA].iloc[6])


def test_unreadable_timestamps(tmp_path):
    lines = us_lines()
    lines[8] = "2017022X0200" + lines[8][12:]
    with pytest.raises(DataError, match=r"column TIMESTAMP_START: timestamps that cannot be read"):
        read_us(write_lines(tmp_path, lines))


def test_malformed_row_names_the_file_line(tmp_path):
    lines = us_lines()
    lines[9] = lines[9] + ",1,2"
    with pytest.raises(
        DataError,
        match=r"bad.csv: line 10 has 21 fields, the header has 19: a truncated or ragged",
    ):
        read_us(write_lines(tmp_path, lines))


def test_wrong_format_for_the_reader_says_what_it_looks_like():
    with pytest.raises(
        DataError,
        match=r"not in the ameriflux_base format: no column TIMESTAMP_START"
        r".*looks like europe_fluxdata",
    ):
        read_flux_file(FR_SLICE, "US-Tw3", site(), CFG)
    with pytest.raises(DataError, match=r"has TIMESTAMP_START \(an AmeriFlux BASE file\?\)"):
        read_flux_file(US_SLICE, "US-Tw3", site("europe_fluxdata"), CFG)
    with pytest.raises(DataError, match=r"not in the reddyproc format.*looks like ameriflux_base"):
        read_flux_file(US_SLICE, "US-Tw3", site("reddyproc"), CFG)
    with pytest.raises(DataError, match=r"not in the fluxnet2015 format: no column NEE_VUT_REF"):
        read_flux_file(US_SLICE, "US-Tw3", site("fluxnet2015"), CFG)


def test_binary_file_is_refused(tmp_path):
    path = tmp_path / "x.csv"
    path.write_bytes(b"PAR1\x00\x01\x02")
    with pytest.raises(DataError, match="not a text file"):
        read_us(path)


def test_missing_override_column():
    with pytest.raises(DataError, match=r"column 'TS_9_9_9' \(flux_sites.<site>.columns.ts1"):
        read_us(columns={schema.TS1: "TS_9_9_9"})


def test_unit_that_cannot_be_converted():
    with pytest.raises(DataError, match=r"unit 'W m-2' cannot be converted to °C"):
        read_us(units={schema.TA: "W m-2"})


def test_non_integer_quality_flags(tmp_path):
    lines = us_lines()
    qc = lines[3].split(",").index("FC_SSITC_TEST")
    cells = lines[12].split(",")
    cells[qc] = "1.5"
    lines[12] = ",".join(cells)
    with pytest.raises(DataError, match=r"column FC_SSITC_TEST: quality flags that are not"):
        read_us(write_lines(tmp_path, lines))


def test_file_not_found(tmp_path):
    with pytest.raises(DataError, match="file not found"):
        read_us(tmp_path / "nope.csv")


# --- truncated and ragged files: every delimited reader, through the one parsing path ---------
@dataclass(frozen=True)
class Delimited:
    """A fixture of one format: how to read it and how its lines split."""

    site_id: str
    config: Callable[[], SiteConfig]
    data: Callable[[], bytes]
    sep: str | None  # None: runs of blanks
    first_data_line: int  # 0-based, after the header (and the units line)


DELIMITED = {
    "ameriflux_base": Delimited("US-Tw3", site, US_SLICE.read_bytes, ",", 4),
    "fluxnet2015": Delimited("US-Tw3", lambda: site("fluxnet2015"), FLUXNET.read_bytes, ",", 1),
    "europe_fluxdata": Delimited(
        "FR-Hes", lambda: site("europe_fluxdata", FR_META), FR_SLICE.read_bytes, ",", 1
    ),
    "reddyproc": Delimited("US-Tw3", lambda: site("reddyproc"), REDDYPROC_CR.read_bytes, "\t", 2),
    "reddyproc_blanks": Delimited(  # no tab in the header: fields are split at runs of blanks
        "US-Tw3",
        lambda: site("reddyproc"),
        lambda: REDDYPROC_CR.read_bytes().replace(b"\t", b"   "),
        None,
        2,
    ),
    "generic_csv": Delimited("US-Tw3", generic_site, GENERIC.read_bytes, ";", 1),
}


def read_as(fmt, path):
    d = DELIMITED[fmt]
    return read_flux_file(path, d.site_id, d.config(), CFG)


def lines_with_eol(fmt):
    """The fixture as [(line, its line end)], each line end kept as it is (CR, LF or CRLF)."""
    parts = re.split(r"(\r\n|\r|\n)", DELIMITED[fmt].data().decode())
    pairs = list(zip(parts[0::2], [*parts[1::2], ""], strict=True))
    return pairs[:-1] if pairs[-1] == ("", "") else pairs


def write_pairs(tmp_path, pairs, tail=""):
    path = tmp_path / "bad.txt"
    path.write_bytes(("".join(line + eol for line, eol in pairs) + tail).encode())
    return path


def split(fmt, line):
    sep = DELIMITED[fmt].sep
    return line.split(sep) if sep else line.split()


def joined(fmt, cells):
    return (DELIMITED[fmt].sep or "   ").join(cells)


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    """Each fixture read as it is."""
    folder = tmp_path_factory.mktemp("originals")
    tables = {}
    for fmt, d in DELIMITED.items():
        path = folder / f"{fmt}.txt"
        path.write_bytes(d.data())
        tables[fmt] = read_as(fmt, path)
    return tables


def test_the_blank_separated_variant_reads_like_the_tab_separated_file(originals):
    pd.testing.assert_frame_equal(originals["reddyproc_blanks"], originals["reddyproc"])


@pytest.mark.parametrize("fmt", DELIMITED)
def test_a_file_cut_mid_line_is_refused_naming_the_line(tmp_path, fmt):
    pairs = lines_with_eol(fmt)
    n = len(split(fmt, pairs[DELIMITED[fmt].first_data_line - 1][0]))
    k = len(pairs) // 2  # 0-based: file line k + 1
    cells = split(fmt, pairs[k][0])
    cut = joined(fmt, [*cells[:3], cells[3][:2]])  # inside the 4th field, as a download stops
    path = write_pairs(tmp_path, pairs[:k], tail=cut)
    with pytest.raises(DataError) as err:
        read_as(fmt, path)
    assert str(err.value) == (
        f"{path}: line {k + 1} has 4 fields, the header has {n}: "
        "a truncated file? (it is the last line, with no line end)"
    )


@pytest.mark.parametrize("change", ["extra", "missing"])
@pytest.mark.parametrize("fmt", DELIMITED)
def test_a_ragged_line_in_the_middle_is_refused_naming_the_line(tmp_path, fmt, change):
    pairs = lines_with_eol(fmt)
    n = len(split(fmt, pairs[DELIMITED[fmt].first_data_line - 1][0]))
    k = DELIMITED[fmt].first_data_line + 20
    cells = split(fmt, pairs[k][0])
    cells = [*cells, "1.5"] if change == "extra" else cells[:-1]
    pairs[k] = (joined(fmt, cells), pairs[k][1])
    with pytest.raises(
        DataError,
        match=rf"bad.txt: line {k + 1} has {len(cells)} fields, the header has {n}: "
        r"a truncated or ragged file\?$",
    ):
        read_as(fmt, write_pairs(tmp_path, pairs))


def test_several_ragged_lines_are_counted_with_examples(tmp_path):
    pairs = lines_with_eol("ameriflux_base")
    for k, cells in ((10, "1,2"), (30, None), (600, "")):
        line, eol = pairs[k]
        pairs[k] = (line + "," + cells if cells else line.rsplit(",", 2)[0], eol)
    with pytest.raises(
        DataError,
        match=r"line 11 has 21 fields, the header has 19: a truncated or ragged file\? "
        r"\(3 rows, e.g. line 11: 21 fields, line 31: 17 fields, line 601: 17 fields\)$",
    ):
        read_as("ameriflux_base", write_pairs(tmp_path, pairs))


@pytest.mark.parametrize("final_eol", [True, False], ids=["final-eol", "no-final-eol"])
@pytest.mark.parametrize("eol", ["\r", "\r\n", "\n"], ids=["CR", "CRLF", "LF"])
@pytest.mark.parametrize("fmt", DELIMITED)
def test_any_line_end_and_no_final_line_end_read_the_same(
    tmp_path, originals, fmt, eol, final_eol
):
    pairs = [(line, eol) for line, _ in lines_with_eol(fmt)]
    if not final_eol:
        pairs[-1] = (pairs[-1][0], "")
    df = read_as(fmt, write_pairs(tmp_path, pairs))
    pd.testing.assert_frame_equal(df, originals[fmt])


@pytest.mark.parametrize("fmt", DELIMITED)
def test_the_fixture_without_its_final_line_end_reads_the_same(tmp_path, originals, fmt):
    pairs = lines_with_eol(fmt)  # the fixture's own line ends (AmeriFlux: CRLF and one bare LF)
    pairs[-1] = (pairs[-1][0], "")
    pd.testing.assert_frame_equal(read_as(fmt, write_pairs(tmp_path, pairs)), originals[fmt])


@pytest.mark.parametrize("fmt", ["ameriflux_base", "reddyproc", "generic_csv"])
def test_trailing_separators_and_blank_lines_are_not_ragged(tmp_path, originals, fmt):
    d = DELIMITED[fmt]
    assert d.sep is not None
    pairs = lines_with_eol(fmt)
    for k in range(d.first_data_line, len(pairs), 7):
        line, eol = pairs[k]
        pairs[k] = (line + d.sep * (1 if k % 2 else 3), eol)  # empty fields past the header
    pairs.insert(d.first_data_line + 50, ("  ", pairs[0][1]))
    pairs.append(("", pairs[0][1]))
    pd.testing.assert_frame_equal(read_as(fmt, write_pairs(tmp_path, pairs)), originals[fmt])


def test_a_header_ending_in_a_separator_is_not_ragged(tmp_path, originals):
    pairs = lines_with_eol("generic_csv")
    pairs[0] = (pairs[0][0] + ";", pairs[0][1])  # an empty column name, not in the rows
    pairs[5] = (pairs[5][0] + ";", pairs[5][1])  # ... or in one row
    pd.testing.assert_frame_equal(
        read_as("generic_csv", write_pairs(tmp_path, pairs)), originals["generic_csv"]
    )


def test_a_separator_in_a_quoted_field_is_not_ragged(tmp_path, originals):
    pairs = lines_with_eol("generic_csv")
    pairs[0] = (pairs[0][0] + ";note", pairs[0][1])
    for k in range(1, len(pairs)):
        pairs[k] = (pairs[k][0] + (';"wet; windy"' if k % 5 == 0 else ";ok"), pairs[k][1])
    pd.testing.assert_frame_equal(
        read_as("generic_csv", write_pairs(tmp_path, pairs)), originals["generic_csv"]
    )


def test_a_cut_inside_the_last_field_cannot_be_detected(tmp_path, originals):
    """The documented limit: the line has all its fields, its last number is just shorter."""
    pairs = lines_with_eol("ameriflux_base")
    cells = pairs[-1][0].split(",")
    cells[-1] = cells[-1][:3]
    pairs[-1] = (",".join(cells), "")
    df = read_as("ameriflux_base", write_pairs(tmp_path, pairs))
    assert len(df) == len(originals["ameriflux_base"])


def test_a_line_of_blanks_and_separators_is_ragged_not_blank(tmp_path):
    pairs = lines_with_eol("reddyproc")
    pairs.insert(30, (" \t ", "\r"))  # pandas would read it as a row of blanks
    with pytest.raises(
        DataError, match=r"line 31 has 2 fields, the header has 12: a truncated or"
    ):
        read_as("reddyproc", write_pairs(tmp_path, pairs))


@pytest.mark.parametrize(
    ("sep", "body", "bad", "extra"),
    [
        (",", b"1,2,3\n4,5\n\n  \n6,7,8,\n9,10,11,,\n12,13,14,x\n", [(1, 2), (6, 4)], True),
        (",", b'1,"a,b",3\n4,"c",5,\n', [], True),  # quoted separator; one trailing separator
        ("\t", b"1\t2\t3\n\t\n \t \n", [(1, 2), (2, 2)], False),  # tabs: fields, not blanks
        (WHITESPACE_SEP, b"  1  2\t3 \n\t \n4 5\n6 7 8 9", [(2, 2), (3, 4)], False),
        (r"\s*;\s*", b"1 ; 2;3\n4;5\n", [(1, 2)], False),  # a regular expression: line by line
    ],
)
def test_ragged_lines_counts_fields_as_pandas_splits_them(sep, body, bad, extra):
    assert ragged_lines(body, sep, 3) == (bad, extra)
