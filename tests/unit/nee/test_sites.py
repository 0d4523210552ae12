"""The NEE gap-filling study on a further site (stage nee_sites@<site>): configuration checks,
the study end to end on a second synthetic site, and its report section."""

import copy

import pandas as pd
import pytest

from pernn import io, schema
from pernn.config import from_dict
from pernn.errors import ConfigError, DataError
from pernn.nee import report, sites, synthetic
from pernn.nee.config import load
from pernn.nee.data import read_model_table
from pernn.nee.stages import data_version
from tests.unit.nee.conftest import make_small_params

SITE = "SYN2"


@pytest.fixture(scope="module")
def site_params(tmp_path_factory):
    root = tmp_path_factory.mktemp("sites")
    synthetic.write_processed(root, site="SYN", days=200, seed=3)
    # a second site: another draw, another length, so its data version and gaps differ
    synthetic.write_processed(root, site=SITE, days=160, seed=11)
    params = make_small_params(root)
    params["flux_sites"] = {"SYN": {}, SITE: {}}
    params["nee_record"].update(folds=2, seeds=[0])
    params["nee_sites"] = {
        SITE: {
            "description": "a second synthetic site",
            "models": ["pernn_met", "rf_drivers_met"],
            "seeds": [0],
            "record_models": ["pernn_met"],
            "gaps": {"counts": {"1d": 3, "1w": 1}},
        }
    }
    return params


@pytest.fixture(scope="module")
def study(site_params, tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    summary = sites.run_sites(
        copy.deepcopy(site_params), SITE, out / SITE, out / "summary" / f"{SITE}.json"
    )
    return out / SITE, summary


def test_site_study_runs_the_chain_on_the_site_and_scores_on_equal_points(site_params, study):
    root, summary = study
    p = sites.site_params(site_params, SITE, sites.load_sites(site_params)[SITE])
    table = read_model_table(load("nee_data", sites.nc.NeeDataConfig, p))
    gaps = io.read_parquet(root / "gaps.parquet")
    # the site's own gaps, its own counts, inside its own splits
    assert gaps.groupby(["split", "replicate", "label"]).size().to_dict() == {
        (s, r, lb): n for s in ("val", "test") for r in (0, 1) for lb, n in (("1d", 3), ("1w", 1))
    }
    ts = table.set_index(schema.TIMESTAMP_START)[schema.SPLIT]
    for g in gaps.itertuples():
        inside = ts[(ts.index >= g.start) & (ts.index < g.end)]
        assert set(inside) == {g.split}, g.gap_id
    # trained on the site at the params.yaml configuration, never a tuned file of the main site
    for m in ("pernn_met", "rf_drivers_met"):
        trained = io.read_json(root / "metrics" / "train" / f"{m}.json")
        assert trained["config"]["tuned"] is False
        assert list(trained["seeds"]) == ["0"]
    assert (root / "record" / "pernn_met" / "fold_1").is_dir()
    # every filler on the same points: one n per split, view and length
    scores = pd.read_csv(root / "scores.csv")
    fallback = scores[scores["view"] == "fallback"]
    assert (fallback.groupby(["split", "replicate", "label"])["n"].nunique() == 1).all()
    assert {"pernn_met:chosen", "pernn_met_record:chosen", "mds", "lloyd_taylor"} <= set(
        fallback["filler"].unique()
    ) | {r["filler"] for r in io.read_json(root / "metrics" / "gaps.json")["chosen"]}
    head = summary["test_gap_mae"]
    for key in ("pernn_met/1d", "rf_drivers_met/1w", "mds/1d", "lloyd_taylor/1w"):
        assert head[key] is not None and head[key] > 0, key
    study_json = io.read_json(root / "study.json")
    assert (
        study_json["data_version"]
        == data_version(load("nee_data", sites.nc.NeeDataConfig, p))
        != data_version(load("nee_data", sites.nc.NeeDataConfig, site_params))
    )


def test_site_section_in_the_report(site_params, study, tmp_path):
    root, _ = study
    cfg = sites.load_sites(site_params)[SITE]
    inp, context = sites.site_inputs(site_params, SITE, cfg, root)
    rcfg = from_dict(report.ReportNeeConfig, site_params["report_nee"])
    text = "\n".join(report.site_section(inp, rcfg, tmp_path / SITE, context))
    assert f"## Site {SITE}: real gap-filling" in text
    assert "the main site's are not applied here" in text
    for row in ("PERNN-met", "PERNN-met (whole record)", "MDS", "Physics alone (Lloyd-Taylor)"):
        assert f"| {row} |" in text, row
    assert "Scored points: 1d: 2 placements, 6 gaps" in text
    assert "Gap 1d: best filler" in text and "Physics alone (Lloyd-Taylor)" in text
    assert "params.yaml configuration; fill variants" in text  # the whole-record paragraph
    assert (tmp_path / SITE / "gaps_mae_met.csv").exists()
    # a study of other models than params.yaml lists is refused, not reported
    changed = copy.deepcopy(site_params)
    changed["nee_sites"][SITE]["models"] = ["pernn_met"]
    changed["nee_sites"][SITE]["record_models"] = []
    with pytest.raises(DataError, match="the study ran models"):
        sites.site_inputs(changed, SITE, sites.load_sites(changed)[SITE], root)
    with pytest.raises(DataError, match="no study of site"):
        sites.site_inputs(site_params, SITE, cfg, tmp_path / "nothing")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda s: s.update(SYN={"models": ["pernn_met"]}), "runs the whole NEE chain"),
        (lambda s: s.update(ELSEWHERE={"models": ["pernn_met"]}), "no such site in flux_sites"),
        (lambda s: s[SITE].update(models=["nope"]), r"models \['nope'\] are not in nee_models"),
        (lambda s: s[SITE].update(record_models=["fcnn_met"]), "must be in its models too"),
        (lambda s: s[SITE].update(seeds=[]), "must not be empty"),
        (lambda s: s[SITE].update(colour="red"), "colour"),
    ],
)
def test_bad_site_settings_are_refused(site_params, change, message):
    params = copy.deepcopy(site_params)
    change(params["nee_sites"])
    with pytest.raises(ConfigError, match=message):
        sites.load_sites(params)


def test_site_params_change_only_the_site_settings(site_params, tmp_path):
    cfg = sites.load_sites(site_params)[SITE]
    p = sites.site_params(site_params, SITE, cfg)
    assert p["nee_data"]["site"] == SITE and site_params["nee_data"]["site"] == "SYN"
    assert p["train_nee"]["models"] == ["pernn_met", "rf_drivers_met"]
    assert p["train_nee"]["seeds"] == [0] and p["train_nee"]["use_tuned"] is False
    assert p["nee_gaps"]["counts"] == {"1d": 3, "1w": 1}
    assert p["nee_gaps"]["lengths_days"] == site_params["nee_gaps"]["lengths_days"]
    assert p["nee_record"]["models"] == ["pernn_met"]
    for key in ("nee_models", "evaluate_nee", "physics", "report_nee"):
        assert p[key] == site_params[key]
    bad = sites.SiteStudyConfig(models=("pernn_met",), gaps={"cuonts": {}})
    with pytest.raises(ConfigError, match="cuonts"):
        sites.site_params(site_params, SITE, bad)
    with pytest.raises(ConfigError, match="nee_sites has no 'MOON'"):
        sites.run_sites(site_params, "MOON", tmp_path / "MOON", tmp_path / "MOON.json")
    assert not (tmp_path / "MOON").exists() and not (tmp_path / "MOON.json").exists()
