"""The reproducibility check finds real differences, tolerates what it states, skips run data."""

import json
import subprocess

import pytest

from pernn import repro


@pytest.fixture
def repo(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    git("config", "user.email", "t@example.invalid")
    git("config", "user.name", "t")
    (tmp_path / "metrics").mkdir()
    (tmp_path / "reports" / "nee").mkdir(parents=True)
    (tmp_path / "metrics" / "a.json").write_text(
        json.dumps({"test": {"mae": 0.5, "r2": 0.8}, "seconds": 12.0, "run_id": "abc"})
    )
    (tmp_path / "reports" / "nee" / "t.csv").write_text("model,mae\nPERNN,0.5\nMDS,0.7\n")
    git("add", ".")
    git("commit", "-qm", "base")
    return tmp_path


def _status(repo_path, **kw):
    return {r.path: r for r in repro.check(repo_path, **kw)}


def test_an_unchanged_tree_is_identical(repo):
    res = _status(repo)
    assert {r.status for r in res.values()} == {"identical"}


def test_run_data_is_skipped_and_tiny_noise_tolerated(repo):
    (repo / "metrics" / "a.json").write_text(
        json.dumps({"test": {"mae": 0.5 + 1e-13, "r2": 0.8}, "seconds": 99.0, "run_id": "xyz"})
    )
    res = _status(repo)
    assert res["metrics/a.json"].status == "within_tolerance"


def test_a_real_difference_is_reported_with_where_and_both_values(repo):
    (repo / "metrics" / "a.json").write_text(
        json.dumps({"test": {"mae": 0.51, "r2": 0.8}, "seconds": 12.0, "run_id": "abc"})
    )
    (repo / "reports" / "nee" / "t.csv").write_text("model,mae\nPERNN,0.5\nMDS,0.9\n")
    res = _status(repo)
    (d,) = res["metrics/a.json"].differences
    assert (d.where, d.committed, d.now) == ("test.mae", 0.5, 0.51)
    (c,) = res["reports/nee/t.csv"].differences
    assert c.where == "row 1 mae" and c.now == 0.9
    assert _status(repo, rtol=0.5)["metrics/a.json"].status == "within_tolerance"


def test_missing_and_new_files_are_named(repo):
    (repo / "reports" / "nee" / "t.csv").unlink()
    (repo / "metrics" / "b.json").write_text("{}")
    res = _status(repo)
    assert res["metrics/b.json"].status == "new"
    assert res["reports/nee/t.csv"].status == "missing"  # committed, no longer written


def test_files_git_ignores_are_not_compared(repo):
    (repo / ".gitignore").write_text("/metrics/cached.json\n")
    (repo / "metrics" / "cached.json").write_text(json.dumps({"mae": 1.0}))
    (repo / "metrics" / "fresh.json").write_text(json.dumps({"mae": 1.0}))
    res = _status(repo)
    assert "metrics/cached.json" not in res  # a DVC-cached output: git holds no copy
    assert res["metrics/fresh.json"].status == "new"  # not ignored: named


def test_a_further_sites_tables_are_compared(repo):
    (repo / "reports" / "nee" / "FR-Hes").mkdir()
    (repo / "reports" / "nee" / "FR-Hes" / "g.csv").write_text("model,mae\nPERNN,2.3\n")
    assert _status(repo)["reports/nee/FR-Hes/g.csv"].status == "new"


def test_a_failing_git_is_an_error_not_an_empty_answer(tmp_path):
    with pytest.raises(RuntimeError, match="git check-ignore .* failed"):
        repro.ignored(tmp_path / "not-a-repo", ["metrics/a.json"])


def test_pipeline_outputs_do_not_make_the_commit_dirty_but_code_does(repo):
    from pernn.tracking import git_commit

    (repo / "src").mkdir()
    (repo / "src" / "m.py").write_text("x = 1\n")
    subprocess.run(["git", "-C", str(repo), "add", "."], check=True)
    subprocess.run(["git", "-C", str(repo), "commit", "-qm", "code"], check=True)
    clean = git_commit(repo)
    assert not clean.endswith("-dirty") and clean != "unknown"
    (repo / "metrics" / "a.json").write_text("{}")  # a stage rewrote its metrics
    (repo / "reports" / "nee" / "t.csv").write_text("model,mae\n")
    assert git_commit(repo) == clean
    (repo / "src" / "m.py").write_text("x = 2\n")  # an uncommitted code change
    assert git_commit(repo) == f"{clean}-dirty"


@pytest.mark.parametrize(
    "key",
    [
        "seconds",
        "samples_per_second",
        "trials_per_minute",
        "ticks_per_s",
        "wall_s",
        "run_id",
        "git_commit",
    ],
)
def test_timing_and_run_keys_are_volatile(key):
    assert repro.VOLATILE.search(key), key


@pytest.mark.parametrize("key", ["mae", "val_mae", "distance_m", "per_track", "secondary"])
def test_result_keys_are_compared(key):
    assert not repro.VOLATILE.search(key), key
