"""Annual sums of the full-day gap-fillers (pernn.nee.annual) on the real US-Tw3 fortnight:
measured half hours kept, every missing one filled by each filler, MDS's random uncertainty,
the networks' spread over seeds, GPP and Reco from the lasslop block."""

from __future__ import annotations

import copy
import math

import numpy as np
import pandas as pd
import pytest

from pernn import io, schema
from pernn.errors import ConfigError, DataError
from pernn.flux.daytime import C_G_PER_UMOL
from pernn.nee import annual as an
from tests.unit.nee.conftest import small_fullday_params


@pytest.fixture(scope="module")
def trained(clean, tmp_path_factory):
    """fullday_nee on the fortnight (split moved inside it), two seeds of a static PERNN, an
    FCNN and a gap-conditioned PENN; the fortnight's year summed over all three splits."""
    from pernn.nee import fullday as fd

    tmp = tmp_path_factory.mktemp("annual")
    models = ["pernn_day", "fcnn_day", "rf_day", "penn_gap", "xgb_gap"]
    params = small_fullday_params(clean, tmp, models, seeds=[0, 1])
    first = clean[schema.TIMESTAMP_START].iloc[0].normalize()
    params["nee_annual"] = {"splits": ["train", "val", "test"]}
    start = first + pd.Timedelta(days=11)
    gaps = pd.DataFrame(
        [
            {
                "gap_id": "test-r0-1d-00",
                "split": "test",
                "replicate": 0,
                "label": "1d",
                "length_days": 1.0,
                "start": start,
                "end": start + pd.Timedelta(days=1),
                "n_scored": 0,
            }
        ]
    )
    inp = io.write_parquet(clean, tmp / "clean.parquet")
    gaps_path = io.write_parquet(gaps, tmp / "gaps.parquet")
    out = [tmp / "scores.csv", tmp / "fullday.json", tmp / "fullday.md"]
    fd.run_fullday(params, inp, gaps_path, *out, models_root=tmp / "models")
    return params, inp, tmp / "models", tmp


def test_every_filler_keeps_the_measured_half_hours_and_fills_the_rest(clean, trained):
    params, inp, models, tmp = trained
    out = [tmp / "annual.csv", tmp / "annual.json", tmp / "annual.md"]
    summary = an.run_annual(params, inp, models, *out)
    table = pd.read_csv(out[0], dtype={"seed": str})
    year = int(clean[schema.TIMESTAMP_START].dt.year.iloc[0])
    fillers = {"mds", "lasslop", "pernn_day", "fcnn_day", "rf_day", "penn_gap", "xgb_gap"}
    assert set(table["filler"]) == fillers
    nee = clean[schema.NEE].to_numpy(np.float64)
    first = int(np.flatnonzero(np.isfinite(nee))[0])
    nee = nee[first:]
    assert (table["half_hours"] == nee.size).all()
    assert (table["measured"] == np.isfinite(nee).sum()).all()
    assert 0 < np.isfinite(nee).sum() < nee.size  # the fortnight has real gaps to fill
    measured_gc = float(np.nansum(nee)) * 1800.0 * C_G_PER_UMOL
    by = table.set_index(["filler", "seed"])
    # a filler changes the sum only through the half hours it fills
    keys = [("mds", "-"), ("lasslop", "-"), ("pernn_day", "0"), ("penn_gap", "1")]
    for key in [*keys, ("rf_day", "0"), ("xgb_gap", "1")]:
        row = by.loc[key]
        assert row["unfilled"] == 0
        assert row["nee_f_gc"] != pytest.approx(measured_gc, abs=1e-9)
    # MDS: a random uncertainty; the daytime partitioning and the networks give GPP and Reco
    assert by.loc[("mds", "-"), "nee_f_sd_gc"] > 0
    assert math.isnan(by.loc[("mds", "-"), "gpp_gc"])
    assert by.loc[("lasslop", "-"), "gpp_gc"] > 0 and by.loc[("lasslop", "-"), "reco_gc"] > 0
    for name in ("pernn_day", "penn_gap"):
        seeds = [by.loc[(name, s)] for s in ("0", "1")]
        mean = by.loc[(name, "mean")]
        for flux in an.FLUXES:
            v = [r[f"{flux}_gc"] for r in seeds]
            # (the CSV holds the sums at a stated precision: recomputed from it, 1e-3)
            assert mean[f"{flux}_gc"] == pytest.approx(np.mean(v), rel=1e-3)
            assert mean[f"{flux}_sd_gc"] == pytest.approx(np.std(v, ddof=1), rel=1e-3, abs=1e-4)
        assert mean["gpp_gc"] > 0 and mean["reco_gc"] > 0
    for name in ("fcnn_day", "rf_day", "xgb_gap"):  # no physics block, no GPP
        assert math.isnan(by.loc[(name, "mean"), "gpp_gc"])
    assert set(summary["years"][str(year)]) == fillers
    text = out[2].read_text(encoding="utf-8")
    assert f"## {year}" in text and "| mds |" in text and "| penn_gap |" in text


def test_without_a_residual_the_networks_fill_is_its_reco_minus_gpp(clean, trained):
    """PENN (no residual block): its NEE is Reco - GPP of its own parameters, so with every
    half hour filled the NEE sum is the Reco sum minus the GPP sum; PERNN's residual breaks
    that (its correction is in NEE only)."""
    params, _, models, _ = trained
    prep = an.prepare(params, clean, models)
    rows = np.arange(len(clean), dtype=np.int64)
    nothing = np.full(rows.size, np.nan)  # every half hour filled
    recs = an.network_sums(prep.nets, prep.data, prep.ctx, 2016, rows, nothing)
    for r in recs:
        if r["filler"] == "penn_gap" and r["seed"] != "mean":
            assert r["unfilled"] == 0
            assert r["nee_f_gc"] == pytest.approx(r["reco_gc"] - r["gpp_gc"], rel=1e-5)
        if r["filler"] == "pernn_day" and r["seed"] != "mean":
            assert r["nee_f_gc"] != pytest.approx(r["reco_gc"] - r["gpp_gc"], rel=1e-5)


def test_bad_config_and_missing_models_are_refused_and_nothing_is_written(clean, trained):
    params, inp, models, tmp = trained
    out = [tmp / "x.csv", tmp / "x.json", tmp / "x.md"]
    bad = copy.deepcopy(params)
    bad["nee_annual"] = {"splits": ["holdout"]}
    with pytest.raises(ConfigError, match="nee_annual.splits"):
        an.run_annual(bad, inp, models, *out)
    only_test = copy.deepcopy(params)
    only_test["nee_annual"] = {"splits": ["test"]}  # the fortnight's year is not all test
    with pytest.raises(DataError, match="no calendar year lies wholly"):
        an.run_annual(only_test, inp, models, *out)
    with pytest.raises(DataError, match="no trained seed") as err:
        an.run_annual(params, inp, tmp / "elsewhere", *out)
    assert "elsewhere" in str(err.value)
    with pytest.raises(ConfigError, match="--models"):
        an.run_annual(params, inp, None, *out)
    assert not any(p.exists() for p in out)


def test_year_rows_start_at_the_first_measured_nee_and_skip_years_outside_the_splits():
    ts = pd.date_range("2016-12-31 00:00", periods=4 * 48, freq="30min")
    nee = np.full(len(ts), np.nan)
    nee[10] = 1.0  # 2016: measured from row 10
    nee[100] = 2.0  # 2017
    table = pd.DataFrame({schema.TIMESTAMP_START: ts, schema.NEE: nee})
    split = np.array(["val"] * 48 + ["test"] * (len(ts) - 48), dtype=object)
    rows = an.year_rows(table, split, ["test"])
    assert list(rows) == [2017]
    assert rows[2017][0] == 100 and rows[2017][-1] == len(ts) - 1
    both = an.year_rows(table, split, ["val", "test"])
    assert both[2016][0] == 10 and both[2016][-1] == 47
