"""The case-study-free check framework (pernn.checks): specs run through Great Expectations map
back to one record each, failures carry examples (led by an index column where one is named),
the report says what failed in JSON and Markdown, and a critical failure stops with one error."""

from __future__ import annotations

import logging
from typing import ClassVar

import numpy as np
import pandas as pd
import pytest

from pernn import io
from pernn.checks import (
    META_KEY,
    Check,
    ChecksReport,
    Spec,
    log_warnings,
    raise_on_critical,
    range_specs,
    report_markdown,
    run_specs,
    write_outcome,
)
from pernn.errors import DataError


def _frame() -> pd.DataFrame:
    """Ten half-hours of one value column; rows 3 and 7 are out of 0..10, row 5 is missing."""
    t = pd.date_range("2020-06-01", periods=10, freq="30min", tz="UTC")
    x = np.arange(10, dtype=float)
    x[[3, 7]] = [50.0, -2.5]
    x[5] = np.nan
    return pd.DataFrame({"t": t, "x": x})


def _specs() -> list[Spec]:
    import great_expectations.expectations as gxe

    return [
        Spec("rows", "critical", gxe.ExpectTableRowCountToBeBetween(min_value=1), "a row"),
        Spec(
            "range.x",
            "critical",
            gxe.ExpectColumnValuesToBeBetween(column="x", min_value=0, max_value=10),
            "within 0..10",
        ),
        Spec("missing.x", "warning", gxe.ExpectColumnValuesToNotBeNull(column="x"), "present"),
        Spec("schema.y", "critical", gxe.ExpectColumnToExist(column="y"), "the column"),
    ]


class _Report(ChecksReport):
    stage: ClassVar[str] = "validate_test"


def test_a_spec_names_its_expectation() -> None:
    spec = _specs()[1]
    assert spec.expectation.meta == {META_KEY: "range.x"}


def test_run_specs_gives_one_check_per_spec_with_counts() -> None:
    checks = {c.id: c for c in run_specs(_frame(), _specs(), n_examples=5)}
    assert list(checks) == ["rows", "range.x", "missing.x", "schema.y"]
    assert checks["rows"].success and not checks["rows"].examples
    r = checks["range.x"]
    assert not r.success and r.severity == "critical" and r.column == "x"
    assert r.expectation == "expect_column_values_to_be_between"
    assert r.unexpected_count == 2
    assert r.unexpected_percent == pytest.approx(100 * 2 / 9)  # of the 9 non-missing values
    assert r.examples == ["50", "-2.5"]  # no index column named: the values alone
    m = checks["missing.x"]
    assert not m.success and m.severity == "warning" and m.unexpected_count == 1
    assert not checks["schema.y"].success and checks["schema.y"].column == "y"


def test_examples_are_led_by_the_index_column_where_named() -> None:
    checks = {c.id: c for c in run_specs(_frame(), _specs(), n_examples=1, index_column="t")}
    assert checks["range.x"].examples == ["2020-06-01 01:30: 50"]  # n_examples = 1
    assert checks["missing.x"].examples == ["nan"]  # missing values get no second pass


def _report() -> _Report:
    checks = [
        Check("rows", "expect_table_row_count_to_be_between", "critical", True, None, "a row"),
        Check(
            "range.x",
            "expect_column_values_to_be_between",
            "critical",
            False,
            "x",
            "within 0..10",
            unexpected_count=2,
            unexpected_percent=100 * 2 / 9,
            examples=["2020-06-01 01:30: 50", "2020-06-01 03:30: -2.5"],
        ),
        Check(
            "schema.y",
            "expect_column_to_exist",
            "critical",
            False,
            "y",
            "the column",
            observed="missing",
        ),
        Check(
            "missing.x",
            "expect_column_values_to_not_be_null",
            "warning",
            False,
            "x",
            "present",
            unexpected_count=1,
            unexpected_percent=10.0,
        ),
    ]
    return _Report("t.parquet", 10, checks, {"x": {"min": -2.5, "max": 50.0}, "n": 3})


def test_the_report_sorts_failures_by_severity_and_serialises() -> None:
    rep = _report()
    assert [c.id for c in rep.critical_failures] == ["range.x", "schema.y"]
    assert [c.id for c in rep.warnings] == ["missing.x"]
    assert not rep.success
    d = rep.to_dict()
    assert list(d)[:7] == [
        "source",
        "success",
        "n_rows",
        "n_checks",
        "n_critical_failed",
        "n_warnings",
        "stats",
    ]
    assert (d["n_checks"], d["n_critical_failed"], d["n_warnings"]) == (4, 2, 1)
    assert d["checks"]["range.x"]["unexpected_count"] == 2 and "id" not in d["checks"]["rows"]


def test_the_first_critical_failure_is_the_error_and_the_others_are_counted() -> None:
    msg = (
        r"t.parquet: column x: validate_test: range.x failed \(2 rows, e.g. 2020-06-01 01:30: 50, "
        r"2020-06-01 03:30: -2.5\); expected within 0..10; 1 more critical check\(s\) failed; "
        r"see out/v.md"
    )
    with pytest.raises(DataError, match=msg):
        raise_on_critical(_report(), "out/v.md")
    raise_on_critical(ChecksReport("ok", 1, _report().checks[:1], {}))  # passed: no error


def test_markdown_verdict_failures_and_table_with_the_case_studys_digits() -> None:
    rep = _report()
    rows = [[c, f"{s['min']:.4g}", f"{s['max']:.4g}"] for c, s in rep.stats.items() if c == "x"]
    md = report_markdown(
        rep, "a test table", ["column", "min", "max"], rows, counts={"files": 1}, notes=["n: 3"]
    )
    assert md == (
        "# Validation of a test table: FAILED\n"
        "\n"
        "- source: `t.parquet`\n"
        "- rows: 10, files: 1\n"
        "- checks: 4, critical failures: 2, warnings: 1\n"
        "- n: 3\n"
        "\n"
        "## Critical failures\n"
        "\n"
        "- `range.x`: expected within 0..10, 2 rows (22.22 %); "
        "e.g. 2020-06-01 01:30: 50, 2020-06-01 03:30: -2.5\n"
        "- `schema.y`: expected the column; observed missing\n"
        "\n"
        "## Warnings\n"
        "\n"
        "- `missing.x`: expected present, 1 rows (10.00 %)\n"
        "\n"
        "## Columns\n"
        "\n"
        "| column | min | max |\n"
        "| --- | --- | --- |\n"
        "| x | -2.5 | 50 |\n"
    )
    three = report_markdown(rep, "a test table", ["column"], [], pct_digits=3)
    assert "2 rows (22.222 %)" in three and "1 rows (10.000 %)" in three
    passed = report_markdown(ChecksReport("ok", 1, rep.checks[:1], {}), "it", ["column"], [])
    assert passed.startswith("# Validation of it: PASSED\n")
    assert "## Critical failures\n\nnone\n\n## Warnings\n\nnone\n" in passed


def test_write_outcome_writes_both_reports_before_it_raises(tmp_path) -> None:
    rep = _report()
    with pytest.raises(DataError, match="see .*v.md"):
        write_outcome(rep, "# md\n", tmp_path / "v.json", tmp_path / "v.md")
    assert io.read_json(tmp_path / "v.json")["n_critical_failed"] == 2
    assert (tmp_path / "v.md").read_text() == "# md\n"
    ok = ChecksReport("ok", 1, rep.checks[:1], {})
    assert write_outcome(ok, "", tmp_path / "ok.json", tmp_path / "ok.md")["success"] is True


def test_each_failed_warning_is_logged(caplog) -> None:
    with caplog.at_level(logging.WARNING):
        log_warnings(_report(), logging.getLogger("test"))
    assert caplog.messages == ["t.parquet: missing.x: present (1 rows)"]


def test_range_specs_split_a_unit_error_from_a_stray_value() -> None:
    share, within = range_specs("x", 0, 10, 0.25, "m")
    assert (share.id, share.severity, within.id, within.severity) == (
        "range.x.critical",
        "critical",
        "range.x",
        "warning",
    )
    assert share.description == "at most 25.0% outside 0..10 m (else a unit error)"
    assert within.description == "within 0..10 m"
    checks = {c.id: c for c in run_specs(_frame(), [share, within], n_examples=5)}
    assert checks["range.x.critical"].success  # 2 of 9 outside: below a quarter
    assert not checks["range.x"].success and checks["range.x"].unexpected_count == 2
    (strict,) = range_specs("x", 0, 10, 0.25, outside="critical")
    assert (strict.id, strict.severity, strict.description) == (
        "range.x",
        "critical",
        "within 0..10",
    )
