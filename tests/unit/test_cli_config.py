"""`pernn config show|profile`: what a stage runs with, and a profile's DVC arguments."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from pernn.cli import app
from pernn.config import PROJECT_ROOT


@pytest.fixture
def at_root(monkeypatch):
    monkeypatch.chdir(PROJECT_ROOT)


def test_show_prints_the_stage_params_and_the_models_resolved_configuration(at_root):
    result = CliRunner().invoke(app, ["config", "show", "train_steering@pernn"])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "train_steering.use_tuned: true" in out
    assert "# params/resolved/steering/pernn.yaml" in out
    assert "train_set: small" in out and "stride:" in out  # from the resolved file
    bad = CliRunner().invoke(app, ["config", "show", "train_steering@nope"])
    assert bad.exit_code == 1 and "no stage 'train_steering@nope'" in bad.output


def test_profile_prints_dvc_exp_arguments(at_root):
    result = CliRunner().invoke(app, ["config", "profile", "paper"])
    assert result.exit_code == 0, result.output
    assert "-S tune_nee.n_trials=50" in result.output
    assert "-S 'train_steering.seeds=[0, 1, 2, 3, 4]'" in result.output
    missing = CliRunner().invoke(app, ["config", "profile", "nope"])
    assert missing.exit_code == 1
