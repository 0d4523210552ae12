"""The steering stages end to end on a small real slice: a tiny expert collection in real
TORCS -> ingest -> validate -> clean -> split -> train -> live evaluation -> report, with MLflow
(parent run per model, nested run per seed) in a temporary store."""

from __future__ import annotations

import copy

import mlflow
import pandas as pd
import pytest

from pernn import io
from pernn.config import load_params
from pernn.steering import dagger_stage, stages
from pernn.torcs.collect import collect
from pernn.torcs.config import CollectConfig, ScenarioConfig

pytestmark = [pytest.mark.torcs, pytest.mark.slow]

TRAIN, VAL, TEST = "g-track-1", "e-track-5", "mixed-1"
MODELS = ["fcnn_small", "pernn"]


def small_params(root):
    p = copy.deepcopy(load_params())
    p["tracking"] = {"uri": "sqlite:///ignored.db", "enabled": True}
    p["ingest_torcs"] = {"sources": [{"path": str(root / "raw"), "format": "scr_csv"}]}
    p["split_steering"].update(
        test_categories=[], test_tracks=[TEST], val_tracks=[VAL], train_sets={"small": [TRAIN]}
    )
    t = p["train_steering"]
    t.update(models=MODELS, seeds=[0, 1], stride=2, max_epochs=2)
    p["evaluate_steering"].update(max_distance_m=120.0, test_stride=2)
    p["report_steering"]["trace_track"] = TEST
    p["dagger_steering"].update(
        models=["pernn"], rounds=2, beta=[1.0, 0.0], max_ticks_per_round=1600, max_distance_m=120.0
    )
    return p


@pytest.fixture(scope="module")
def run(tmp_path_factory, torcs_cfg):
    root = tmp_path_factory.mktemp("steering")
    mp = pytest.MonkeyPatch()
    mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
    mp.chdir(root)  # MLflow artifacts land in the temporary folder
    ccfg = CollectConfig(
        out_dir=root / "raw",
        tracks=(TRAIN, VAL, TEST),
        seed=0,
        workers=2,
        max_time_s=15.0,
        scenarios={
            "D1": ScenarioConfig(episodes=2, laps=1, clean_episodes=1, steer_noise_std=0.05),
            "D2": ScenarioConfig(
                episodes=1, laps=1, opponents=(2, 2), opponent_indices=(4, 5), clean_episodes=1
            ),
        },
    )
    collect(ccfg, torcs_cfg, progress=False)
    p = small_params(root)
    m, d = root / "metrics", root / "metrics" / "data"
    out = {"ingest": stages.run_ingest(p, root / "ingested.parquet", d / "ingest.json")}
    out["validate"] = stages.run_validate(
        p, root / "ingested.parquet", d / "validation.json", d / "validation.md"
    )
    out["clean"] = stages.run_clean(
        p, root / "ingested.parquet", root / "clean.parquet", d / "clean.json"
    )
    out["split"] = stages.run_split(
        p, root / "clean.parquet", root / "processed", d / "split.json"
    )
    for model in MODELS:
        out[f"train/{model}"] = stages.run_train(
            p, model, None, root / "processed", d / "split.json", root / "models" / model,
            m / "train" / f"{model}.json", m / "curves" / model,
        )  # fmt: skip
        out[f"eval/{model}"] = stages.run_evaluate(
            p, model, root / "models" / model, root / "processed", d / "split.json",
            m / "train" / f"{model}.json", root / "results" / model, m / "eval" / f"{model}.json",
            progress=False,
        )  # fmt: skip
    out["dagger/pernn"] = dagger_stage.run_dagger(
        p, "pernn", root / "processed", d / "split.json", root / "models_dagger" / "pernn",
        root / "dagger_data" / "pernn", m / "dagger" / "pernn.json", progress=False,
    )  # fmt: skip
    out["eval_dagger/pernn"] = stages.run_evaluate(
        p, "pernn", root / "models_dagger" / "pernn", root / "processed", d / "split.json",
        m / "dagger" / "pernn.json", root / "results_dagger" / "pernn",
        m / "eval_dagger" / "pernn.json", progress=False,
    )  # fmt: skip
    out["eval/expert"] = stages.run_evaluate_expert(
        p, d / "split.json", root / "results" / "expert", m / "eval" / "expert.json", False
    )
    out["report"] = stages.run_report(
        p, m, root / "results", root / "models", d / "split.json", root / "steering.md",
        root / "figures", root / "summary.json",
    )  # fmt: skip
    yield root, out
    mp.undo()


def test_data_stages(run):
    root, out = run
    ing = out["ingest"]
    assert ing["files"] == 9 and ing["by_scenario"]["D1"]["episodes"] == 6
    assert out["validate"]["success"] and out["validate"]["n_critical_failed"] == 0
    assert 0 < out["clean"]["rows_out"] < out["clean"]["rows_in"]
    assert out["clean"]["rules"]["start_transient"]["dropped"] >= 9 * 49  # held grid ticks
    split = out["split"]
    assert split["tracks"] == {"train": [TRAIN], "val": [VAL], "test": [TEST], "unused": []}
    assert split["entropy_alpha_cmd"] > 0 and split["entropy_alpha_episodes"] == 1
    for s, track in (("train", TRAIN), ("val", VAL), ("test", TEST)):
        df = pd.read_parquet(root / "processed" / f"{s}.parquet", columns=["track"])
        assert set(df["track"].astype(str)) == {track}


def test_training_and_evaluation(run):
    root, out = run
    t = out["train/pernn"]
    assert t["car"]["wheelbase_m"] == pytest.approx(2.64) and t["tracks"] == [TRAIN]
    assert [p["name"] for p in t["seeds"]["0"]["phases"]] == ["perception", "end_to_end"]
    assert t["seeds"]["0"]["parameters"]["total"] == 5611
    for seed in (0, 1):
        d = root / "models" / "pernn" / f"seed_{seed}"
        assert (d / "model.pt").exists() and (d / "policy.npz").exists()
        assert len(pd.read_csv(root / "metrics" / "curves" / "pernn" / f"seed_{seed}.csv")) == 4
    e = out["eval/pernn"]
    s = e["summary"]
    assert s["test/mae"]["n"] == 2 and s["test/mae"]["mean"] > 0
    assert 0 < s["empty/distance_m"]["mean"] <= 125 and s["traffic/episodes"]["mean"] == 1
    assert "test/theta_mae_deg" in s and e["live_speed"]["episodes"] == 4
    episodes = pd.read_csv(root / "results" / "pernn" / "episodes.csv")
    assert len(episodes) == 4 and set(episodes["seed"]) == {0, 1}
    assert (root / "results" / "pernn" / "intermediates.parquet").exists()
    assert not (root / "results" / "fcnn_small" / "intermediates.parquet").exists()
    ex = out["eval/expert"]["summary"]
    assert ex["empty/on_policy_mae"]["mean"] == pytest.approx(0.0, abs=1e-5)  # its own steering


def test_report_and_mlflow(run):
    root, out = run
    text = (root / "steering.md").read_text()
    assert "## Table 2 (empty road)" in text and "| PERNN |" in text and "FCNN-small" in text
    assert "Expert (berniw 3)" in text and "## Findings" in text
    assert "0.0214" in text  # the paper's PERNN MAE beside ours (Table 2, pernn.steering.paper)
    for f in (
        "table2.md",
        "table2.csv",
        "table2.tex",
        "distance_vs_jerk.png",
        "intermediate_variables.png",
        "mae_vs_parameters.png",
        "learning_curves.png",
    ):
        assert (root / "figures" / f).exists(), f
    table = pd.read_csv(root / "figures" / "table2.csv")
    assert set(table["model"]) >= {"PERNN", "FCNN-small"}
    summary = io.read_json(root / "summary.json")
    assert summary["pernn/test/mae"] == pytest.approx(
        out["eval/pernn"]["summary"]["test/mae"]["mean"]
    )
    client = mlflow.MlflowClient()
    exp = client.get_experiment_by_name("steering")
    runs = client.search_runs([exp.experiment_id])
    parents = {r.data.tags["model"]: r for r in runs if r.data.tags.get("pernn.role") == "parent"}
    assert set(parents) == set(MODELS)
    kids = [
        r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents["pernn"].info.run_id
    ]
    assert sorted(r.data.tags["seed"] for r in kids) == ["0", "1"]
    kid = kids[0]
    assert kid.data.tags["residual"] == "yes" and kid.data.tags["residual_source"] == "input"
    assert kid.data.tags["train_tracks"] == "1"
    assert kid.data.metrics["parameters"] == 5611
    assert "empty/distance_m" in kid.data.metrics and "test/mae" in kid.data.metrics
    assert "empty/distance_m" in parents["pernn"].data.metrics
    arts = [a.path for a in client.list_artifacts(parents["pernn"].info.run_id, "live")]
    assert "live/per_track.csv" in arts
    expert = [r for r in runs if r.data.tags.get("model") == "expert"]
    assert len(expert) == 1


def test_dagger_rounds_on_the_training_track_with_mlflow_and_report(run):
    root, out = run
    dg = out["dagger/pernn"]
    assert dg["training"] == "dagger" and dg["tracks"] == [TRAIN]  # never val or test
    for seed in ("0", "1"):
        rounds = dg["seeds"][seed]["rounds"]
        assert [r["round"] for r in rounds] == [0, 1, 2]  # two rounds and the final drive
        assert rounds[0]["beta"] == 1.0 and rounds[1]["beta"] == 0.0 and rounds[2]["final"]
        assert rounds[1]["train_rows"] > rounds[0]["train_rows"]  # the aggregate grows
        assert rounds[1]["empty"]["policy_mae"] >= 0  # round 1 drove round 0's policy
        # params.yaml's select: val_distance: each round's policy drove the validation track
        # (empty road and traffic), the farthest is returned (a tie: the later round)
        drives = [r["val_drive"] for r in rounds[:2]]
        assert all(v["tracks"] == [VAL] for v in drives)
        chosen = dg["seeds"][seed]["selected_round"]
        dist = [v["distance_m"] for v in drives]
        assert dist[chosen] == max(dist) and (chosen == 1 or dist[1] < dist[0])
        d = root / "models_dagger" / "pernn" / f"seed_{seed}"
        want = (d / "rounds" / str(chosen) / "policy.npz").read_bytes()
        assert (d / "policy.npz").read_bytes() == want
    rows = sorted(p.name for p in (root / "dagger_data" / "pernn").glob("*.parquet"))
    assert rows == [
        "round_0.parquet", "round_1_seed_0.parquet", "round_1_seed_1.parquet",
        "validation.parquet",
    ]  # fmt: skip
    ticks = pd.read_parquet(root / "dagger_data" / "pernn" / "round_1_seed_0.parquet")
    assert set(ticks["track"].astype(str)) == {TRAIN} and (ticks["round"] == 1).all()
    assert {"takeover", "policy_steer"} <= set(ticks.columns)
    # validation: the expert alone in the harness on the validation track, never training data
    val = pd.read_parquet(root / "dagger_data" / "pernn" / "validation.parquet")
    assert set(val["track"].astype(str)) == {VAL}
    for name in rows[:-1]:
        part = pd.read_parquet(root / "dagger_data" / "pernn" / name, columns=["track"])
        assert VAL not in set(part["track"].astype(str)), name
    e = out["eval_dagger/pernn"]["summary"]
    assert e["empty/episodes"]["mean"] == 1 and e["empty/distance_m"]["mean"] > 0
    client = mlflow.MlflowClient()
    exp = client.get_experiment_by_name("steering")
    runs = client.search_runs([exp.experiment_id], "tags.training = 'dagger'")
    per_round = [r for r in runs if "round" in r.data.tags]
    assert sorted(r.data.tags["round"] for r in per_round) == ["0", "0", "1", "1"]
    assert all(r.data.tags["mlflow.parentRunId"] for r in per_round)
    assert any(
        "empty/policy_mae" in r.data.metrics for r in per_round if r.data.tags["round"] == "1"
    )
    bc = client.search_runs([exp.experiment_id], "tags.training = 'bc'")
    assert bc  # BC runs side by side, told apart by the tag
    text = (root / "steering.md").read_text()
    assert "## DAgger: on-policy data with the hosted expert" in text
    assert "| PERNN | DAgger |" in text and "### Per round, on the training tracks" in text
