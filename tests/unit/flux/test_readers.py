import datetime as dt
import logging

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
from pernn.flux.config import IngestConfig
from pernn.flux.readers import read_flux_file, read_site_meta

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
        DataError, match=r"rows with more fields than the header \(1 row, e.g. line 10\)"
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
