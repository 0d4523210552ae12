"""The NEE stages end to end on generated data (tiny epochs): files, metrics, MLflow."""

import numpy as np
import pandas as pd
import pytest

from pernn import io, schema
from pernn.config import from_dict
from pernn.errors import DataError
from pernn.nee import gaps as gapfill
from pernn.nee import scoring_stages, stages
from pernn.nee.config import GapsConfig, NeeDataConfig
from pernn.nee.data import read_model_table


def test_gaps_are_seeded_non_overlapping_inside_their_split_and_observed(small_params, tmp_path):
    gaps = stages.run_gaps(small_params, tmp_path / "gaps.parquet")
    again = stages.run_gaps(small_params, tmp_path / "gaps2.parquet")
    pd.testing.assert_frame_equal(gaps, again)
    table = read_model_table(from_dict(NeeDataConfig, small_params["nee_data"]))
    ts, split = table[schema.TIMESTAMP_START], table[schema.SPLIT]
    for g in gaps.itertuples():
        inside = split[(ts >= g.start) & (ts < g.end)]
        assert (inside == g.split).all(), g.gap_id  # wholly inside its own split
    counts = gaps.groupby(["split", "replicate", "label"]).size()
    assert counts.to_dict() == {
        (s, r, lb): n for s in ("test", "val") for r in (0, 1) for lb, n in (("1d", 4), ("1w", 2))
    }
    for _, part in gaps.groupby(["split", "replicate", "label"]):
        part = part.sort_values("start")
        assert (part["start"].iloc[1:].to_numpy() >= part["end"].iloc[:-1].to_numpy()).all()
    # the placements differ from each other
    r0 = gaps[(gaps["replicate"] == 0) & (gaps["split"] == "test")]["start"].to_numpy()
    r1 = gaps[(gaps["replicate"] == 1) & (gaps["split"] == "test")]["start"].to_numpy()
    assert not np.array_equal(r0, r1)
    assert (gaps["n_scored"] > 0).all()
    assert ((gaps["end"] - gaps["start"]) == pd.to_timedelta(gaps["length_days"], unit="D")).all()


def test_gaps_stay_inside_test_months_of_a_month_split_site(processed_root):
    """A split by months (as FR-Hes): no gap may reach into a training month, and a length
    that no test month holds is not placed."""
    table = read_model_table(NeeDataConfig(site="SYN", processed_dir=processed_root, features=()))
    month = table[schema.TIMESTAMP_START].dt.month
    table[schema.SPLIT] = np.where(month.isin([3, 6]), "test", "train")
    cfg = GapsConfig(
        lengths_days={"1d": 1, "1m": 28, "1q": 91}, counts={"1d": 5, "1m": 1, "1q": 1}, seed=3
    )
    gaps = gapfill.place_gaps(table, cfg)
    assert set(gaps["label"]) == {"1d", "1m"}  # no 91-day run of test months
    ts = table[schema.TIMESTAMP_START]
    for g in gaps.itertuples():
        months = ts[(ts >= g.start) & (ts < g.end)].dt.month
        assert months.isin([3, 6]).all() and months.nunique() == 1, g.gap_id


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


@pytest.mark.parametrize("model", ["pernn", "pinn", "fcnn", "rf", "rf_drivers", "pernn_met"])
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
    for key in ("test/mae", "test/r2", "test/mmd", "test/wasserstein", "test/kl"):
        assert np.isfinite(seed0[key]), key
    assert seed0["gap_rollout/coverage"] > 0.9  # synthetic drivers are all present
    modes = {p.name for p in (root / "eval" / model).glob("gapfill_*_seed_0.parquet")}
    if model in ("pernn", "pinn", "pernn_met"):  # E0/rb heads: intermediates, driver-only fill
        assert np.isfinite(seed0["test/e0_mae"])
        assert modes == {f"gapfill_{m}_seed_0.parquet" for m in ("rollout", "reco", "reco_cal")}
    else:
        assert modes == {"gapfill_rollout_seed_0.parquet"}
    fills = io.read_parquet(root / "eval" / model / "gapfill_rollout_seed_0.parquet")
    assert set(fills["split"]) == {"val", "test"}
    assert result["summary"]["test/mae"]["n"] == 1
    assert result["missing_seeds"] == []


def test_evaluate_scores_the_seeds_that_exist_and_names_the_missing(trained, caplog):
    params, root, _ = trained
    params = {**params, "train_nee": {**params["train_nee"], "seeds": [0, 7]}}
    result = stages.run_evaluate(
        params,
        "fcnn",
        root / "models" / "fcnn",
        root / "train" / "fcnn.json",
        root / "gaps.parquet",
        root / "eval_missing" / "fcnn",
        root / "metrics_missing" / "fcnn.json",
    )
    assert set(result["seeds"]) == {"0"} and result["missing_seeds"] == [7]
    assert "seeds [7] are configured" in caplog.text
    params["train_nee"]["seeds"] = [7, 8]
    with pytest.raises(DataError, match=r"none of the configured seeds \[7, 8\]"):
        stages.run_evaluate(
            params,
            "fcnn",
            root / "models" / "fcnn",
            root / "train" / "fcnn.json",
            root / "gaps.parquet",
            root / "eval_missing2" / "fcnn",
            root / "metrics_missing2" / "fcnn.json",
        )


def test_reference_gap_fillers(trained):
    params, root, _ = trained
    res = stages.run_reference(params, root / "gaps.parquet", root / "ref", root / "ref.json")
    assert set(res) == {"persistence", "mds", "lloyd_taylor", "lloyd_taylor_cal", "partition_reco"}
    for name, m in res.items():
        assert m["gap/coverage"] > 0.9, name
    fills = {
        n: io.read_parquet(root / "ref" / f"gapfill_{n}.parquet").query("split == 'test'")
        for n in res
    }

    def mae(n):
        f = fills[n].dropna(subset=["predicted"])
        return float((f["predicted"] - f["observed"]).abs().mean())

    # the generated night NEE is Lloyd-Taylor + noise: the physics alone is near the truth
    assert mae("partition_reco") < mae("persistence")
    assert mae("lloyd_taylor") < mae("persistence")
    assert mae("lloyd_taylor_cal") < mae("persistence")
    assert mae("mds") < mae("persistence")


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
    scored = scoring_stages.run_score(
        params, results, metrics_root / "train", root / "scores.csv", metrics_root / "gaps.json"
    )
    assert set(scored["choices"]["pernn"]) == {"1d", "1w"}
    out = root / "reports" / "nee.md"
    text = scoring_stages.run_report(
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
        "PERNN-met",
        "RF-met",
        "Physics alone (Lloyd-Taylor)",
        "Calibration alone (Lloyd-Taylor)",
        "PERNN [Reco, calibrated]",
        "PERNN-met [roll-out]",
    ):
        assert f"| {row} |" in text, row
    assert "own %" in text and "Scored points: 1d: 2 placements" in text
    assert "chosen on validation gaps" in text
    assert "models on meteorology only" in text and "models on the paper's drivers" in text
    table3_rows = text.split("## Table 3")[1].split("###")[0]
    assert "PERNN-met" not in table3_rows  # Table 3 is the paper's driver set only
    # 0.866: the paper's Table 3, PERNN MAE (pernn.nee.paper; the authors' best single run)
    assert "| 0.866 |" in text  # the paper's PERNN MAE sits beside ours
    for f in (
        "table3.md",
        "table3.csv",
        "table3.tex",
        "gaps_mae.csv",
        "gaps_mae_common.csv",
        "gaps_variants_val.csv",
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
