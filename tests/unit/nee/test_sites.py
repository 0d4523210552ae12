"""The NEE gap-filling study on a further site (stage nee_sites@<site>): configuration checks,
the study end to end on a second synthetic site, and its report section."""

import copy
from pathlib import Path

import pandas as pd
import pytest

from pernn import io, schema
from pernn.config import from_dict, load_params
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
    params["tracking"] = {"uri": f"sqlite:///{root / 'mlflow.db'}", "enabled": True}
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
    # trained on the site's rows at the params.yaml configuration (no tuned file is read)
    processed = Path(site_params["nee_data"]["processed_dir"])
    n_site, n_main = (len(io.read_parquet(processed / s / "train.parquet")) for s in (SITE, "SYN"))
    assert n_site != n_main
    for m in ("pernn_met", "rf_drivers_met"):
        trained = io.read_json(root / "metrics" / "train" / f"{m}.json")
        assert trained["config"]["tuned"] is False
        assert list(trained["seeds"]) == ["0"]
        assert trained["seeds"]["0"]["n_rows"]["train"] == n_site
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


def test_site_runs_are_tagged_in_mlflow(site_params, study):
    import mlflow

    root, _ = study
    client = mlflow.MlflowClient(tracking_uri=site_params["tracking"]["uri"])
    exp = client.get_experiment_by_name("nee")
    tagged = client.search_runs([exp.experiment_id], "tags.site = 'SYN2'", max_results=1000)
    ids = {r.info.run_id for r in tagged}
    for m in ("pernn_met", "rf_drivers_met"):
        seed = io.read_json(root / "metrics" / "train" / f"{m}.json")["seeds"]["0"]
        assert {seed["run_id"], seed["parent_run_id"]} <= ids, m
    folds = io.read_json(root / "metrics" / "record" / "train" / "pernn_met.json")["folds"]
    assert {s["run_id"] for f in folds.values() for s in f["seeds"].values()} <= ids
    assert {r.data.tags.get("study") for r in tagged} == {"nee_sites"}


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
    # the whole-record paragraph
    assert "seeds per fold, the temporal model's params.yaml configuration; fill variants" in text
    assert (tmp_path / SITE / "gaps_mae_met.csv").exists()
    # a study of other models than params.yaml lists is refused, not reported
    changed = copy.deepcopy(site_params)
    changed["nee_sites"][SITE]["models"] = ["pernn_met"]
    changed["nee_sites"][SITE]["record_models"] = []
    with pytest.raises(DataError, match="ran other settings.*models: ran"):
        sites.site_inputs(changed, SITE, sites.load_sites(changed)[SITE], root)
    reseeded = copy.deepcopy(site_params)
    reseeded["nee_sites"][SITE]["seeds"] = [0, 1]
    with pytest.raises(DataError, match=r"seeds: ran \[0\], params \[0, 1\]"):
        sites.site_inputs(reseeded, SITE, sites.load_sites(reseeded)[SITE], root)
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
        (lambda s: s[SITE].update(gaps={"counts": {"2d": 1}}), r"nee_sites.SYN2.gaps: counts"),
        (lambda s: s[SITE].update(gaps={"counts": {"1d": -1}}), "expected a count >= 0"),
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
    # a count overrides its label only: the others keep nee_gaps' counts
    one = sites.SiteStudyConfig(models=("pernn_met",), gaps={"counts": {"1d": 5}})
    assert sites.site_params(site_params, SITE, one)["nee_gaps"]["counts"] == {"1d": 5, "1w": 2}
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


def test_whole_record_configuration_is_named_per_model():
    tuned, untuned = {"config": {"tuned": True}}, {"config": {"tuned": False}}
    assert report._record_config({"a": tuned}) == "the temporal model's tuned configuration"
    assert "params.yaml" in report._record_config({"a": untuned, "b": {}})
    mixed = report._record_config({"a": tuned, "b": untuned})
    assert mixed.endswith("(tuned: a; others params.yaml)")


def test_the_site_stage_depends_on_every_training_key_but_the_main_sites_models():
    """dvc.yaml lists train_nee's keys one by one for nee_sites (the site sets its own models,
    seeds and tuning), so that adding a main-site model does not rerun every site; a new
    training key must be added there too, else changing it would not rerun the site."""
    import dataclasses

    import yaml

    dvc = yaml.safe_load((Path(__file__).parents[3] / "dvc.yaml").read_text())
    declared = dvc["stages"]["nee_sites"]["do"]["params"]
    keys = {p.removeprefix("train_nee.") for p in declared if p.startswith("train_nee.")}
    assert "train_nee" not in declared
    written = set(load_params()["train_nee"])  # a key params.yaml does not write is at default
    assert written <= {f.name for f in dataclasses.fields(sites.nc.TrainNeeConfig)}
    # workers: how many processes train the seeds, not what they compute (identical networks)
    assert keys == written - {"models", "seeds", "use_tuned", "workers"}
