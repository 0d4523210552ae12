"""`pernn steering clean` (and pipelines/clean_torcs.py) run by hand clean only the table that
validate_torcs passed, as the DVC pipeline's order does: no outcome, a failed outcome or an
outcome for another table is a one-line error, and nothing is written."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from typer.testing import CliRunner

from pernn import io
from pernn.cli import app
from pernn.config import PROJECT_ROOT
from pernn.steering import cli as steering_cli
from pernn.steering import columns as sc

INGESTED, CLEAN = steering_cli.INGESTED, steering_cli.CLEAN
VALIDATION = steering_cli.VALIDATION


def run(*args: str):
    return CliRunner().invoke(app, ["steering", *args])


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the CLI's default paths are relative; params from the repo
    return tmp_path


def test_clean_by_hand_refuses_a_table_whose_validation_failed(here, table):
    bad = table.copy()
    bad.loc[[3, 4], sc.STEER] = 1.5
    io.write_parquet(bad, INGESTED)

    r = run("clean")  # never validated
    assert r.exit_code == 1
    assert f"error: {INGESTED}: not validated: no validation outcome {VALIDATION}" in r.output

    assert run("validate").exit_code == 1  # range.steer fails; the outcome is written
    assert io.read_json(VALIDATION)["success"] is False
    r = run("clean")
    assert r.exit_code == 1, r.output
    assert (
        f"error: {INGESTED}: validation failed (1 critical check: range.steer); clean_torcs "
        "cleans only a table that passed" in r.output
    )
    assert not CLEAN.exists()

    io.write_parquet(table, INGESTED)  # fixed, but not validated again
    r = run("clean")
    assert r.exit_code == 1 and "validation failed" in r.output

    assert run("validate").exit_code == 0
    r = run("clean")
    assert r.exit_code == 0, r.output
    kept = io.read_parquet(CLEAN)
    assert 0 < len(kept) < len(table) and f"kept {len(kept)} of 360 rows" in r.output

    changed = table.copy()
    changed.loc[10, sc.SPEED_X] += 1.0  # one value changed after the validation
    io.write_parquet(changed, INGESTED)
    r = run("clean")
    assert r.exit_code == 1
    assert f"the validation outcome {VALIDATION} is for another table" in r.output


def test_the_stage_script_checks_the_outcome_too(here, table, capsys):
    spec = importlib.util.spec_from_file_location(
        "clean_torcs_script", PROJECT_ROOT / "pipelines" / "clean_torcs.py"
    )
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    io.write_parquet(table, INGESTED)
    io.write_json({"success": False, "checks": {}}, here / "v.json")
    with pytest.raises(SystemExit) as stop:
        script.main(INGESTED, here / "clean.parquet", here / "clean.json", here / "v.json")
    assert stop.value.code == 1
    assert "validation failed; clean_torcs cleans only" in capsys.readouterr().err
    assert not (here / "clean.parquet").exists()
    assert run("validate").exit_code == 0
    script.main(INGESTED, here / "clean.parquet", here / "clean.json", VALIDATION)
    assert io.read_json(here / "clean.json")["rows_in"] == 360
    assert np.isfinite(io.read_parquet(here / "clean.parquet")[sc.TIME]).all()


def test_an_outcome_without_a_table_digest_is_not_trusted(here, table):
    io.write_parquet(table, INGESTED)
    io.write_json({"success": True, "checks": {}}, VALIDATION)  # an older validation.json
    r = run("clean")
    assert r.exit_code == 1 and "does not say which table it checked" in r.output
