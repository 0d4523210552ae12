"""MLflow logging against a temporary store: parent per model, nested run per seed."""

import mlflow
import pytest

from pernn.nee import scoring_stages, stages
from tests.unit.nee.conftest import make_small_params


@pytest.fixture
def mlflow_store(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("MLFLOW_DISABLE_TELEMETRY", "true")
    monkeypatch.chdir(tmp_path)  # artifacts land under the temporary directory
    return uri


def test_seeds_nest_under_one_parent_with_tags_params_metrics_and_model(
    processed_root, tmp_path, mlflow_store
):
    params = make_small_params(processed_root)
    params["tracking"] = {"uri": "sqlite:///ignored.db", "enabled": True}
    params["train_nee"]["log_model"] = True
    stages.run_train(params, "penn", [0, 1], tmp_path / "models" / "penn", tmp_path / "t.json")
    client = mlflow.MlflowClient(tracking_uri=mlflow_store)
    exp = client.get_experiment_by_name("nee")
    # tagged so MLflow 3's UI opens the model-training view (not the GenAI trace page)
    assert exp.tags["mlflow.experimentKind"] == "custom_model_development"
    runs = client.search_runs([exp.experiment_id])
    parents = [r for r in runs if r.data.tags.get("pernn.role") == "parent"]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId")]
    assert len(parents) == 1 and len(children) == 2
    parent = parents[0]
    assert {c.data.tags["mlflow.parentRunId"] for c in children} == {parent.info.run_id}
    child = children[0]
    tags = child.data.tags
    assert (
        tags["model"] == "penn" and tags["residual"] == "no" and tags["physics"] == "lloyd_taylor"
    )
    assert tags["case_study"] == "nee" and tags["seed"] in ("0", "1") and tags["git_commit"]
    assert child.data.params["seed"] in ("0", "1")
    assert child.data.params["model.net.encoder.layer"] == "skip"
    assert child.data.metrics["val/nee_next_mae"] > 0 and child.data.metrics["parameters"] > 0
    # the parent carries the model's configuration, not only tags
    assert parent.data.params["model.net.encoder.layer"] == "skip"
    assert parent.data.params["seed"] == "per run"
    # the input data as an MLflow dataset: the data version is its digest
    (dataset,) = child.inputs.dataset_inputs
    assert dataset.dataset.digest == tags["data_version"]
    assert dataset.dataset.name.endswith("train+val")
    assert {t.key: t.value for t in dataset.tags}["mlflow.data.context"] == "training"
    history = client.get_metric_history(child.info.run_id, "train/loss")
    assert len(history) >= 2  # one point per epoch
    assert [m.step for m in history] == list(range(len(history)))
    logged = mlflow.pytorch.load_model(f"runs:/{child.info.run_id}/model")
    assert logged is not None


def test_evaluation_logs_metrics_and_prediction_files_to_each_seed_run(
    processed_root, tmp_path, mlflow_store
):
    params = make_small_params(processed_root)
    params["tracking"] = {"uri": "sqlite:///ignored.db", "enabled": True}
    params["train_nee"]["seeds"] = [0]
    stages.run_gaps(params, tmp_path / "gaps.parquet")
    models, train_json = tmp_path / "models" / "penn", tmp_path / "t.json"
    summary = stages.run_train(params, "penn", None, models, train_json)
    params["train_nee"]["models"] = ["penn"]
    results = tmp_path / "results"
    stages.run_evaluate(
        params, "penn", models, train_json, tmp_path / "gaps.parquet", results / "penn",
        tmp_path / "e.json",
    )  # fmt: skip
    stages.run_reference(
        params, tmp_path / "gaps.parquet", results / "reference", tmp_path / "r.json"
    )
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "penn.json").write_text(train_json.read_text())
    scoring_stages.run_score(
        params, results, tmp_path / "train", tmp_path / "s.csv", tmp_path / "g.json"
    )
    client = mlflow.MlflowClient(tracking_uri=mlflow_store)
    run_id = summary["seeds"]["0"]["run_id"]
    run = client.get_run(run_id)
    assert run.data.metrics["test/mae"] > 0 and run.data.metrics["gap_1d/mae"] > 0
    assert run.data.metrics["gap_1w/coverage"] > 0.9
    logged = {a.path for a in client.list_artifacts(run_id, "evaluation")}
    assert "evaluation/test_predictions_seed_0.parquet" in logged
    assert "evaluation/gapfill_rollout_seed_0.parquet" in logged
    parent = client.get_run(summary["seeds"]["0"]["parent_run_id"])
    assert parent.data.metrics["test/mae"] == pytest.approx(run.data.metrics["test/mae"])
    assert parent.data.metrics["gap_1d/mae"] == pytest.approx(run.data.metrics["gap_1d/mae"])
