"""The tracking store a Tracker logs to: its own tracking.uri, unless the user set one."""

import mlflow

from pernn.tracking import Tracker, TrackingConfig


def _experiments(uri: str) -> set[str]:
    return {e.name for e in mlflow.MlflowClient(tracking_uri=uri).search_experiments()}


def test_each_tracker_in_one_process_logs_to_its_own_store(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.delenv("PERNN_TRACKING", raising=False)
    first, second = (f"sqlite:///{tmp_path / name}" for name in ("first.db", "second.db"))
    Tracker(TrackingConfig(uri=first), "nee")
    Tracker(TrackingConfig(uri=second), "steering")
    assert "nee" in _experiments(first) and "steering" not in _experiments(first)
    assert "steering" in _experiments(second) and "nee" not in _experiments(second)


def test_a_user_set_tracking_uri_wins_over_every_tracking_uri(tmp_path, monkeypatch):
    monkeypatch.delenv("PERNN_TRACKING", raising=False)
    user = f"sqlite:///{tmp_path / 'user.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", user)
    Tracker(TrackingConfig(uri=f"sqlite:///{tmp_path / 'params.db'}"), "nee")
    Tracker(TrackingConfig(uri=f"sqlite:///{tmp_path / 'other.db'}"), "steering")
    assert {"nee", "steering"} <= _experiments(user)
    assert not (tmp_path / "params.db").exists() and not (tmp_path / "other.db").exists()
