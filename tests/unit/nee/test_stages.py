"""The NEE stages end to end on generated data (tiny epochs): files, metrics, MLflow."""

import numpy as np
import pandas as pd
import pytest

from pernn import io, schema
from pernn.config import from_dict
from pernn.nee import gaps as gapfill
from pernn.nee import stages
from pernn.nee.config import GapsConfig, NeeDataConfig
from pernn.nee.data import read_model_table


def test_gaps_are_seeded_non_overlapping_inside_test_and_observed(small_params, tmp_path):
    gaps = stages.run_gaps(small_params, tmp_path / "gaps.parquet")
    again = stages.run_gaps(small_params, tmp_path / "gaps2.parquet")
    pd.testing.assert_frame_equal(gaps, again)
    table = read_model_table(from_dict(NeeDataConfig, small_params["nee_data"]))
    test_start = table.loc[table[schema.SPLIT] == "test", schema.TIMESTAMP_START].min()
    assert (gaps["start"] >= test_start).all()
    assert gaps["label"].value_counts().to_dict() == {"1w": 2, "1d": 4}
    for _, part in gaps.groupby("label"):
        part = part.sort_values("start")
        assert (part["start"].iloc[1:].to_numpy() >= part["end"].iloc[:-1].to_numpy()).all()
    assert (gaps["n_scored"] > 0).all()
    assert ((gaps["end"] - gaps["start"]) == pd.to_timedelta(gaps["length_days"], unit="D")).all()


def test_gap_placement_fails_clearly_without_a_test_split(processed_root):
    table = read_model_table(NeeDataConfig(site="SYN", processed_dir=processed_root, features=()))

    table[schema.SPLIT] = "train"
    with pytest.raises(Exception, match="no rows in split 'test'"):
        gapfill.place_gaps(table, GapsConfig(lengths_days={"1d": 1}, counts={"1d": 1}))


@pytest.fixture(scope="module")
def trained(tmp_path_factory, processed_root):
    import copy

    from tests.unit.nee.conftest import make_small_params

    params = make_small_params(processed_root)
    root = tmp_path_factory.mktemp("nee")
    stages.run_gaps(params, root / "gaps.parquet")
    summaries = {}
    for model in params["train_nee"]["models"]:
        result = stages.run_train(
            params, model, None, root / "models" / model, root / "train" / f"{model}.json"
        )
        summaries[model] = result["seeds"]["0"]
    return copy.deepcopy(params), root, summaries


def test_train_writes_models_history_and_summary(trained):
    _params, root, summaries = trained
    for model, summary in summaries.items():
        d = root / "models" / model / "seed_0"
        assert (d / ("model.pt" if summary["parameters"]["total"] else "model.joblib")).exists()
        saved = io.read_json(root / "train" / f"{model}.json")["seeds"]["0"]
        assert saved["val"]["nee_next_mae"] > 0
        assert len(pd.read_csv(d / "history.csv")) >= 1
    assert summaries["pernn"]["parameters"]["total"] > summaries["penn"]["parameters"]["total"]
    assert [p["name"] for p in summaries["pernn"]["phases"]] == ["warm_start", "end_to_end"]


@pytest.mark.parametrize("model", ["pernn", "pinn", "fcnn", "rf", "xgb_drivers"])
def test_evaluate_reports_one_step_and_gap_metrics(trained, model):
    params, root, _ = trained
    result = stages.run_evaluate(
        params,
        model,
        root / "models" / model,
        root / "train" / f"{model}.json",
        root / "gaps.parquet",
        root / "eval" / model,
        root / "metrics" / f"{model}.json",
    )
    seed0 = result["seeds"]["0"]
    for key in (
        "test/mae",
        "test/r2",
        "test/mmd",
        "test/wasserstein",
        "test/kl",
        "gap_1d/mae",
        "gap_1w/mae",
        "gap_1w/coverage",
    ):
        assert np.isfinite(seed0[key]), key
    assert seed0["gap_1d/coverage"] == 1.0
    if model in ("pernn", "pinn"):  # models with E0/rb heads: intermediates and driver-only fill
        assert np.isfinite(seed0["test/e0_mae"]) and np.isfinite(seed0["gap_reco_1w/mae"])
    else:
        assert "gap_reco_1w/mae" not in seed0
    assert (root / "eval" / model / "gapfill_rollout_seed_0.parquet").exists()
    assert result["summary"]["test/mae"]["n"] == 1


def test_reference_gap_fillers(trained):
    params, root, _ = trained
    res = stages.run_reference(params, root / "gaps.parquet", root / "ref", root / "ref.json")
    assert set(res) == {"persistence", "mds", "partition_reco"}
    for name, m in res.items():
        assert m["gap_1d/coverage"] == 1.0, name
    # the generated night NEE is Lloyd-Taylor + noise: the partitioning's Reco is near-perfect
    assert res["partition_reco"]["gap_1w/mae"] < res["persistence"]["gap_1w/mae"]
    assert res["mds"]["gap_1w/mae"] < res["persistence"]["gap_1w/mae"]


def test_report_has_every_row_and_the_paper_beside_ours(trained):
    params, root, _ = trained
    metrics_root, results = root / "m", root / "results"
    for model in params["train_nee"]["models"]:
        stages.run_evaluate(
            params,
            model,
            root / "models" / model,
            root / "train" / f"{model}.json",
            root / "gaps.parquet",
            results / model,
            metrics_root / "eval" / f"{model}.json",
        )
    (metrics_root / "train").mkdir(parents=True, exist_ok=True)
    for model in params["train_nee"]["models"]:
        src = root / "train" / f"{model}.json"
        (metrics_root / "train" / f"{model}.json").write_text(src.read_text())
    stages.run_reference(
        params, root / "gaps.parquet", results / "reference", metrics_root / "reference.json"
    )
    out = root / "reports" / "nee.md"
    text = stages.run_report(
        params,
        metrics_root,
        results,
        root / "models",
        root / "gaps.parquet",
        out,
        root / "reports" / "nee",
        root / "reports" / "nee_summary.json",
    )
    for row in (
        "PERNN",
        "PERNN-NoSkip",
        "PENN",
        "PENN-NoSkip",
        "PINN",
        "FCNN",
        "RF",
        "XGB",
        "Persistence",
        "MDS",
        "RF (drivers only)",
        "PERNN (Reco, driver-only)",
    ):
        assert f"| {row} |" in text, row
    assert "| 0.866 |" in text  # the paper's PERNN MAE sits beside ours
    for f in (
        "table3.md",
        "table3.csv",
        "table3.tex",
        "gaps_mae.csv",
        "gap_1d.png",
        "gap_1w.png",
        "trace_1w.csv",
        "learning_curves.png",
        "physics_vs_observed.png",
    ):
        assert (root / "reports" / "nee" / f).exists(), f
    csv = pd.read_csv(root / "reports" / "nee" / "table3.csv")
    row = csv[csv["model"] == "PERNN"].iloc[0]
    assert row["test/mae_paper"] == 0.866
    assert row["test/mae_diff"] == pytest.approx(row["test/mae_mean"] - 0.866)
