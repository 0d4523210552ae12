"""reports/partitioning.md: the daytime partitioning against its references."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from pernn.config import PROJECT_ROOT
from pernn.errors import ConfigError, DataError
from pernn.flux import partition_report as pr

REF = PROJECT_ROOT / "references" / "flux" / "US-Tw3" / pr.REFERENCE_FILE


def _report(site: str, years: dict[int, float]) -> dict:
    """A partition_day_flux report: GPP_DT sums ``years``, every other number 1."""
    blocks = {
        str(y): {key: 1.0 for key, _, _ in pr.COMPARED.values() if key not in pr.SUMS}
        for y in years
    }
    sums = {str(y): {"gpp_dt_gc_m2": g, "reco_dt_gc_m2": g / 2} for y, g in years.items()}
    return {"site": site, "blocks": blocks, "annual_sums": sums}


def test_the_committed_reference_reads_and_names_six_years():
    ref = pr.read_reference(REF)
    assert list(ref.index) == [2013, 2014, 2015, 2016, 2017, 2018]
    assert ref.at[2013, "gpp_dt_gc_m2"] == 1616 and ref.at[2018, "median_e0"] == 112.1


def test_compare_gives_the_relative_difference_per_year_and_nan_where_one_side_is_missing():
    ref = pd.DataFrame(
        {c: [2.0, 2.0] for c in pr.REFERENCE_COLUMNS if c != "year"}, index=[2015, 2016]
    )
    ref.loc[2015, "gpp_dt_gc_m2"] = 1000.0
    table = pr.compare(_report("X", {2014: 500.0, 2015: 1100.0}), ref).set_index("year")
    assert list(table.index) == [2014, 2015, 2016]
    assert table.at[2015, "gpp_dt_gc_m2_rel"] == pytest.approx(0.1)
    assert table.at[2015, "reco_dt_gc_m2_rel"] == pytest.approx((550.0 - 2.0) / 2.0)
    assert table.at[2015, "median_alpha_rel"] == pytest.approx(-0.5)  # 1 against 2
    assert math.isnan(table.at[2014, "gpp_dt_gc_m2_ref"])  # no reference year
    assert math.isnan(table.at[2016, "gpp_dt_gc_m2"])  # no pipeline year
    assert math.isnan(table.at[2016, "gpp_dt_gc_m2_rel"])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("year,gpp_dt_gc_m2\n2013,1\n", "missing columns"),
        (",".join(pr.REFERENCE_COLUMNS) + "\n2013,1,1,1,1,x,1,1,1\n", "line 2"),
        (",".join(pr.REFERENCE_COLUMNS) + "\n" + "2013,1,1,1,1,1,1,1,1\n" * 2, "twice"),
    ],
)
def test_a_bad_reference_is_refused_naming_the_file_and_what_is_wrong(tmp_path, text, message):
    path = tmp_path / pr.REFERENCE_FILE
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DataError, match=message) as err:
        pr.read_reference(path)
    assert str(path) in str(err.value)
    if message == "line 2":
        assert "median_beta0" in str(err.value) and "'x'" in str(err.value)


def test_the_stage_reports_every_site_and_refuses_one_without_its_report(tmp_path):
    refs = tmp_path / "refs"
    (refs / "A").mkdir(parents=True)
    (refs / "A" / pr.REFERENCE_FILE).write_text(REF.read_text(encoding="utf-8"), "utf-8")
    paths = []
    for site, years in (("A", {2016: 2247.0}), ("B", {2016: 1300.0})):
        p = tmp_path / f"{site}.json"
        p.write_text(json.dumps(_report(site, years)), encoding="utf-8")
        paths.append(p)
    params = {"flux_sites": {"A": {}, "B": {}}}
    out = tmp_path / "partitioning.md"
    text = pr.run_report(params, paths, refs, out)
    assert out.read_text(encoding="utf-8") == text
    assert "| 2016 | 2,247 | 2,247 | +0.0 % |" in text  # A: against its reference
    assert "No published reference for B" in text and "| 2016 | 1,300 |" in text
    with pytest.raises(ConfigError, match=r"\['B'\]"):
        pr.run_report(params, paths[:1], refs, tmp_path / "other.md")
    assert not (tmp_path / "other.md").exists()  # nothing written
    (tmp_path / "bad.json").write_text("{", encoding="utf-8")
    with pytest.raises(DataError, match="bad.json"):
        pr.run_report(params, [tmp_path / "bad.json"], refs, tmp_path / "other.md")
