"""Great Expectations rejects each kind of bad input with a critical failure naming the check,
the column, how many rows and examples; real files pass."""

import json

import numpy as np
import pandas as pd
import pytest
from flux_helpers import FR_META, FR_SLICE, US_SLICE, raw_us_slice, site, table

from pernn import io, schema
from pernn.checks import raise_on_critical
from pernn.errors import DataError
from pernn.flux.config import IngestConfig, ValidateConfig
from pernn.flux.readers import read_flux_file
from pernn.flux.validate import report_markdown, validate_table

CFG = ValidateConfig()


def run(df, offset=-8, step=30, site_id="US-Tw3", cfg=CFG):
    return validate_table(df, site_id, offset, step, cfg, source="bad.csv")


def failed(report):
    return {c.id: c for c in report.critical_failures}


def test_real_us_slice_passes_with_the_negative_vpd_warning():
    df = read_flux_file(US_SLICE, "US-Tw3", site(), IngestConfig())
    rep = run(df)
    assert rep.success, [c.id for c in rep.critical_failures]
    warn = {c.id: c for c in rep.warnings}
    n_neg = int((raw_us_slice()["VPD_PI"] < 0).sum())
    assert n_neg == 5
    assert warn["range.vpd_hpa"].unexpected_count == n_neg
    assert warn["range.vpd_hpa"].examples[0].startswith("2017-03-03 04:30: -0.0083")
    assert rep.stats[schema.NEE]["coverage"] == pytest.approx(df[schema.NEE].notna().mean())
    raise_on_critical(rep)  # no error


def test_real_fr_slice_passes():
    df = read_flux_file(
        FR_SLICE, "FR-Hes", site("europe_fluxdata", FR_META, tau_sign=-1), IngestConfig()
    )
    rep = run(df, offset=1, site_id="FR-Hes")
    assert rep.success and not rep.warnings


def test_report_is_json_and_markdown(tmp_path):
    """The flux parts of the shared report (tests/unit/test_checks.py): the site leads the JSON,
    examples are led by their timestamp, the period line, coverage and 2-decimal shares."""
    df = table(n=200)
    df.loc[3, schema.TA] = 300.0  # one Kelvin value in 200 (< 1 %): a warning, not critical
    rep = run(df)
    assert rep.success
    io.write_json(rep.to_dict(), tmp_path / "v.json")
    data = json.loads((tmp_path / "v.json").read_text())
    assert list(data)[:2] == ["site_id", "source"] and data["site_id"] == "US-Tw3"
    assert data["checks"]["range.ta_degc"]["unexpected_count"] == 1
    md = report_markdown(rep)
    assert md.startswith("# Validation of US-Tw3: PASSED\n")
    line = "- `range.ta_degc`: expected within -50..60 °C, 1 rows (0.50 %); e.g. 2016-06-01 01:30:"
    assert line + " 300\n" in md
    assert "\n- period: 2016-06-01T00:00:00-08:00 .. " in md
    assert "| column | coverage | min | max |\n" in md


# --- each kind of bad input ---------------------------------------------------------------
def assert_critical(report, check, column=None, n_rows=None, example=None):
    fails = failed(report)
    assert check in fails, f"{check} not among {sorted(fails)}"
    c = fails[check]
    if column is not None:
        assert c.column == column
    if n_rows is not None:
        assert c.unexpected_count == n_rows
    if example is not None:
        assert any(example in e for e in c.examples), c.examples
    with pytest.raises(DataError) as err:
        raise_on_critical(report)
    assert str(err.value).startswith("bad.csv: ")
    return str(err.value)


def test_missing_required_column():
    rep = run(table().drop(columns=[schema.NEE]))
    msg = assert_critical(rep, "schema.nee_umol_m2_s.exists", schema.NEE)
    assert "validate_flux: schema.nee_umol_m2_s.exists failed" in msg


def test_non_numeric_column():
    df = table()
    df[schema.TA] = df[schema.TA].astype(str)
    df.loc[5, schema.TA] = "n/a"
    assert_critical(run(df), "schema.ta_degc.dtype", schema.TA)


def test_duplicated_timestamps():
    df = table()
    df = pd.concat([df.iloc[:10], df.iloc[[9]], df.iloc[10:]], ignore_index=True)
    msg = assert_critical(run(df), "time.unique", schema.TIMESTAMP_START, 2, "2016-06-01 04:30")
    assert "(2 rows, e.g. 2016-06-01 04:30" in msg


def test_unsorted_timestamps():
    df = table()
    order = list(range(len(df)))
    order[20], order[21] = order[21], order[20]
    rep = run(df.iloc[order].reset_index(drop=True))
    assert_critical(rep, "time.increasing", schema.TIMESTAMP_START, 1, "2016-06-01 10:00")


def test_sixty_minute_file_where_thirty_was_expected():
    hourly = table(step_minutes=60)
    msg = assert_critical(run(hourly, step=30), "time.interval", n_rows=len(hourly))
    assert "expected timestamp_end - timestamp_start = 30 min" in msg


def test_sixty_minute_rows_with_a_thirty_minute_interval():
    # europe-fluxdata has only TIMESTAMP_END, so start = end - 30 min even for an hourly file
    df = table(step_minutes=60)
    df[schema.TIMESTAMP_START] = df[schema.TIMESTAMP_END] - pd.Timedelta("30min")
    rep = run(df, step=30)
    c = failed(rep)["time.regular"]
    assert c.unexpected_count == len(df) - 1  # every row-to-row step is 60 min


def test_gaps_alone_are_fine():
    df = table(n=200).drop(index=range(50, 60)).reset_index(drop=True)
    rep = run(df)
    assert rep.success


def test_off_grid_timestamps():
    df = table()
    shift = pd.Timedelta("10min")
    df.loc[30:, [schema.TIMESTAMP_START, schema.TIMESTAMP_END]] += shift
    assert_critical(run(df), "time.grid", n_rows=len(df) - 30)


def test_empty_table():
    rep = run(table().iloc[:0])
    assert_critical(rep, "table.rows")


def test_kelvin_instead_of_celsius():
    df = table()
    df[schema.TA] += 273.15
    msg = assert_critical(run(df), "range.ta_degc.critical", schema.TA, len(df))
    assert "e.g. 2016-06-01 00:00: 285." in msg and "(else a unit error)" in msg


def test_quality_flags_outside_0_1_2():
    df = table()
    df.loc[[4, 7], schema.NEE_QC] = 9
    assert_critical(run(df), "qc.nee_qc", schema.NEE_QC, 2, "2016-06-01 02:00: 9")


def test_wrong_site_id():
    assert_critical(run(table(site_id="XX-Xxx")), "site_id", schema.SITE_ID)


def test_required_column_almost_empty():
    df = table(n=100)
    df.loc[2:, schema.NEE] = np.nan
    assert_critical(run(df), "missing.nee_umol_m2_s.critical", schema.NEE)


def test_naive_or_wrong_offset_timestamps():
    df = table()
    naive = df.assign(**{schema.TIMESTAMP_START: df[schema.TIMESTAMP_START].dt.tz_localize(None)})
    assert_critical(run(naive), "schema.timestamp_start")
    utc = df.assign(
        **{c: df[c].dt.tz_convert("UTC") for c in (schema.TIMESTAMP_START, schema.TIMESTAMP_END)}
    )
    rep = run(utc)
    assert {"schema.timestamp_start", "schema.timestamp_end"} <= set(failed(rep))


def test_soft_missing_fraction_is_only_a_warning():
    df = table(n=100)
    df.loc[:59, schema.LE] = np.nan
    rep = run(df)
    assert rep.success
    assert {c.id for c in rep.warnings} == {"missing.le_w_m2"}
