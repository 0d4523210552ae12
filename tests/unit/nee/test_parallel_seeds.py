"""Seeds trained in worker processes (``train_nee.workers``) give what one by one gives."""

import hashlib
import logging
import os
from pathlib import Path

import pytest

from pernn.errors import DataError, PernnError
from pernn.nee import stages
from pernn.tracking import Run, Tracker, TrackingConfig
from pernn.train import runs
from tests.unit.nee.conftest import make_small_params

VARYING = ("seconds", "samples_per_second", "run_id", "parent_run_id")


def _without_timings(obj):
    """A summary without what differs between any two runs (clock, MLflow ids)."""
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items() if k not in VARYING}
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


def _digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("model.pt"))
    }


def test_seeds_in_worker_processes_equal_seeds_one_by_one(processed_root, tmp_path, caplog):
    params = make_small_params(processed_root)
    params["train_nee"]["seeds"] = [0, 1, 2]
    results = {}
    for workers in (1, 2):
        params["train_nee"]["workers"] = workers
        out = tmp_path / f"w{workers}"
        with caplog.at_level(logging.INFO, logger="pernn.train.runs"):
            results[workers] = stages.run_train(
                params, "pernn_met", None, out / "models", out / "train.json"
            )
    assert "3 seeds in 2 worker processes" in caplog.text
    assert _without_timings(results[2]) == _without_timings(results[1])
    one, two = _digests(tmp_path / "w1" / "models"), _digests(tmp_path / "w2" / "models")
    assert len(one) == 3 and two == one  # the saved networks are byte-identical


def _fail_on_seed_one(seed: int, out: Path, run: Run) -> dict:
    """A seed trainer that pickles into a worker; seed 1's data is unusable."""
    if seed == 1:
        raise DataError("train.parquet", f"no usable rows (worker pid {os.getpid()})")
    (out / "model.pt").write_bytes(b"weights")
    return {"val": {"loss": 1.0}, "parameters": {"total": 1}}


def _no_params(seed: int) -> dict:
    return {}


def test_a_seed_failing_in_a_worker_fails_the_stage_and_leaves_no_folder(tmp_path):
    tracker = Tracker(TrackingConfig(enabled=False), "nee")
    ctx = runs.RunContext("nee", "v", "c")
    out = tmp_path / "models"
    with pytest.raises(PernnError, match=r"train\.parquet: no usable rows") as err:
        runs.train_seeds(
            "m", [0, 1, 2], out, _fail_on_seed_one, tracker, ctx, {}, {}, _no_params, {}, workers=2
        )
    assert f"pid {os.getpid()})" not in str(err.value)  # it failed in a worker process
    assert not out.exists()


def test_evaluation_predicts_at_the_pinned_threads_whatever_ran_before(processed_root, tmp_path):
    """Training in this process leaves torch at ``train_nee.threads``; training in workers
    leaves the default: evaluation sets its own count, so both evaluate alike (nee_sites)."""
    import torch

    from pernn.numerics import PINNED

    params = make_small_params(processed_root)
    params["train_nee"].update(seeds=[0], workers=1, threads=1)
    stages.run_gaps(params, tmp_path / "gaps.parquet")
    stages.run_train(params, "pernn_met", None, tmp_path / "m", tmp_path / "t.json")
    assert torch.get_num_threads() == 1  # what one-by-one training leaves behind
    results = []
    for before in (1, 3):
        torch.set_num_threads(before)
        results.append(
            stages.run_evaluate(
                params,
                "pernn_met",
                tmp_path / "m",
                tmp_path / "t.json",
                tmp_path / "gaps.parquet",
                tmp_path / f"r{before}",
                tmp_path / f"e{before}.json",
            )
        )
        assert torch.get_num_threads() == int(PINNED["OMP_NUM_THREADS"])
    assert results[0]["seeds"] == results[1]["seeds"]
