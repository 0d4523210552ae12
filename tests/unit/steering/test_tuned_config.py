"""The steering configuration tree that tuning overrides: the real params.yaml, every model's
space reproduces it in the default trial, overrides reach the typed configuration, typos are
errors."""

from __future__ import annotations

import pytest

from pernn.config import load_params
from pernn.errors import ConfigError
from pernn.steering import config as scfg
from pernn.tune.casestudy import load_case_study

PARAMS = load_params()


def test_tree_has_the_model_entry_training_settings_and_phases_by_name():
    tree = scfg.config_tree(PARAMS, "pernn")
    assert set(tree) == {"model", "train", "phase"}
    assert tree["model"]["net"]["residual"]["block"]["hidden"] == [32, 16, 8, 4]
    assert list(tree["phase"]) == ["perception", "end_to_end"]
    assert tree["train"]["lr"] == PARAMS["train_steering"]["lr"]
    assert not {"models", "seeds", "schedules", "use_tuned"} & set(tree["train"])
    assert list(scfg.config_tree(PARAMS, "fcnn_medium")["phase"]) == ["fit"]
    with pytest.raises(ConfigError, match="no 'nope'"):
        scfg.config_tree(PARAMS, "nope")


def test_overrides_change_widths_training_and_one_phase_only():
    overrides = {
        "model.net.encoder.hidden": [24, 12],
        "model.net.residual.block.hidden": [8],
        "model.net.heads.theta.block.hidden": [6],
        "train.lr": 0.004,
        "train.batch_size": 1024,
        "phase.end_to_end.early_stopping.patience": 3,
    }
    entry, train = scfg.configured(PARAMS, "pernn", overrides)
    assert entry.net.encoder.hidden == (24, 12)
    assert entry.net.residual is not None and entry.net.residual.block.hidden == (8,)
    assert entry.net.heads["theta"].block.hidden == (6,)
    assert entry.net.heads["lookahead"].block.hidden == ()
    assert train.lr == 0.004 and train.batch_size == 1024
    phases = {p.name: p for p in train.train_config("physics_encoded").phases}
    assert phases["end_to_end"].early_stopping.patience == 3
    assert phases["perception"].early_stopping.patience == 5  # untouched
    base = scfg.load("train_steering", scfg.TrainSteeringConfig, PARAMS)
    assert train.schedules["fcnn"] == base.schedules["fcnn"]  # other schedules untouched
    assert scfg.load_models(PARAMS)["pernn"].net.encoder.hidden == (32, 16, 8)  # params intact


def test_an_unknown_key_is_a_config_error():
    for bad in ("train.lrr", "model.net.encoder.widths", "phase.warm_start.epochs"):
        with pytest.raises(ConfigError, match="override"):
            scfg.configured(PARAMS, "pernn", {bad: 1})
    with pytest.raises(ConfigError, match="model.net.residual"):  # PENN has no residual
        scfg.configured(PARAMS, "penn", {"model.net.residual.block.hidden": [4]})


def test_every_model_has_a_space_whose_default_trial_is_the_params_configuration():
    case = load_case_study("steering", PARAMS)
    base = scfg.load("train_steering", scfg.TrainSteeringConfig, PARAMS)
    for model in PARAMS["train_steering"]["models"]:
        space = case.space(model)
        defaults = space.default_values()
        assert set(defaults) == {n for p in space.params for n in p.optuna_names()}, model
        entry, train = scfg.configured(PARAMS, model, space.overrides(defaults))
        assert entry == scfg.load_models(PARAMS)[model], model
        assert train.train_config(entry.schedule) == base.train_config(entry.schedule), model
    names = {m: [p.name for p in case.space(m).params] for m in ("penn", "pernn", "pinn")}
    assert "residual" in names["pernn"] and "residual" not in names["penn"]
    assert "physics_weight" in names["pinn"]
    # the paper's linear heads are depth 0 of the heads parameter
    assert case.space("penn").default_values()["heads.depth"] == 0
