"""Search spaces against the real params.yaml: every NEE model tunes, defaults are the params
values, overrides reach the typed configuration the trainer gets, typos are errors."""

import optuna
import pytest

from pernn.config import from_dict, load_params
from pernn.errors import ConfigError
from pernn.nee import config as nc
from pernn.overrides import (
    TunedFile,
    apply_overrides,
    read_tuned,
    tuned_choice,
    write_tuned,
)
from pernn.tune.casestudy import load_case_study
from pernn.tune.config import ExecutionConfig, ParamSpec, resolve_storage
from pernn.tune.space import resolve_space


@pytest.fixture(scope="module")
def nee():
    return load_case_study("nee", load_params())


def test_every_nee_model_has_a_space_whose_defaults_are_the_params_values(nee):
    params = load_params()
    for model in params["train_nee"]["models"]:
        space = nee.space(model)
        defaults = space.default_values()
        # the default trial reproduces params.yaml exactly: every parameter is representable
        assert set(defaults) == {n for p in space.params for n in p.optuna_names()}, model
        entry, train = nc.configured(params, model, space.overrides(defaults))
        assert entry == nc.load_models(params)[model], model
        base = nc.load("train_nee", nc.TrainNeeConfig, params)
        if isinstance(entry, nc.NeuralEntry):
            assert train.train_config(entry.schedule) == base.train_config(entry.schedule)
    assert "residual" in [p.name for p in nee.space("pernn").params]
    assert "residual" not in [p.name for p in nee.space("penn").params]  # optional: no residual


def test_sampled_overrides_reach_the_typed_configuration(nee):
    params = load_params()
    space = nee.space("pernn")
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    trial = study.ask()
    overrides = space.suggest(trial)
    entry, train = nc.configured(params, "pernn", overrides)
    w, d = trial.params["encoder.width"], trial.params["encoder.depth"]
    assert entry.net.encoder.hidden == (w,) * d
    rw, rd = trial.params["residual.width"], trial.params["residual.depth"]
    assert entry.net.residual.block.hidden == tuple(max(1, round(rw * 0.5**i)) for i in range(rd))
    assert entry.net.heads["k"].block.hidden == entry.net.heads["dT"].block.hidden
    phases = {p.name: p for p in train.train_config("physics_encoded").phases}
    assert phases["warm_start"].epochs == trial.params["warm_start_epochs"]
    e2e = phases["end_to_end"]
    assert e2e.losses["e0"] == e2e.losses["rb"] == trial.params["aux_weight"]
    assert e2e.losses["dnee"].weight == trial.params["dnee_weight"]
    assert e2e.early_stopping.patience == trial.params["patience"]
    assert train.lr == trial.params["lr"] and train.batch_size == trial.params["batch_size"]
    # other models' schedules are untouched (PENN shares physics_encoded)
    base = nc.load("train_nee", nc.TrainNeeConfig, params)
    assert train.schedules["pinn"] == base.schedules["pinn"]


def test_a_target_typo_is_an_error_and_optional_targets_are_skipped():
    tree = {"model": {"net": {"encoder": {"hidden": [8]}, "residual": None}}, "train": {"lr": 1}}
    bad = {"lr": ParamSpec(type="float", low=1e-4, high=1e-2, targets=("train.lrr",))}
    with pytest.raises(ConfigError, match="train.lrr"):
        resolve_space(bad, tree, "tune_x.spaces.f")
    opt = {
        "res": ParamSpec(
            type="layers",
            width=(4, 8),
            depth=(1, 2),
            targets=("model.net.residual.block.hidden",),
            optional=True,
        )
    }
    assert not resolve_space(opt, tree, "w")
    with pytest.raises(ConfigError):
        apply_overrides(tree, {"train.momentum": 0.9})
    with pytest.raises(ConfigError, match="low <= high"):
        ParamSpec(type="int", low=5, high=1, targets=("train.lr",))


def test_tuned_file_round_trips(tmp_path):
    t = TunedFile(
        "nee",
        "pernn",
        True,
        study="nee-pernn-1",
        best_trial=3,
        best_value=0.5,
        params={"lr": 0.001, "encoder.width": 24},
        overrides={"train.lr": 0.001, "model.net.encoder.hidden": [24, 24]},
    )
    path = write_tuned(t, tmp_path / "t.yaml")
    assert read_tuned(path) == t
    assert "model.net.encoder.hidden: [24, 24]" in path.read_text()
    with pytest.raises(ConfigError, match="not found"):
        read_tuned(tmp_path / "missing.yaml")


def test_storage_resolution(monkeypatch):
    cfg = from_dict(ExecutionConfig, {"storage": "sqlite:///optuna.db"})
    monkeypatch.delenv("PERNN_OPTUNA_STORAGE", raising=False)
    assert resolve_storage(None, cfg).endswith("/optuna.db")
    assert resolve_storage(None, cfg).startswith("sqlite:////")  # from the repository root
    monkeypatch.setenv("PERNN_OPTUNA_STORAGE", "postgresql://u@127.0.0.1:5/o")
    assert resolve_storage(None, cfg) == "postgresql+psycopg2://u@127.0.0.1:5/o"
    assert resolve_storage("sqlite:////tmp/x.db", cfg) == "sqlite:////tmp/x.db"


def test_a_configuration_tuned_on_other_data_is_refused_not_applied(tmp_path):
    """Tuned on US-Tw3, asked for FR-Hes (or for US-Tw3 data that changed since): refuse."""
    t = TunedFile(
        "nee",
        "pernn",
        True,
        study="nee-pernn-1",
        data_source="US-Tw3",
        data_version="abc123",
        overrides={"train.lr": 0.001},
    )
    path = write_tuned(t, tmp_path / "pernn.yaml")
    tuned, info = tuned_choice(path, "nee", "pernn", True, "US-Tw3", "abc123")
    assert tuned == t and info["tuned"]
    with pytest.raises(ConfigError, match=r"tuned on data source 'US-Tw3'.*'FR-Hes'.*retune"):
        tuned_choice(path, "nee", "pernn", True, "FR-Hes", "abc123")
    with pytest.raises(ConfigError, match=r"data version 'abc123'.*'def456'"):
        tuned_choice(path, "nee", "pernn", True, "US-Tw3", "def456")
    # use_tuned: false trains the params.yaml configuration whatever the file says
    assert tuned_choice(path, "nee", "pernn", False, "FR-Hes", "x")[0] is None
    # a tuned file that does not say what it was tuned on is refused too
    legacy = write_tuned(
        TunedFile("nee", "pernn", True, overrides={"train.lr": 0.001}), tmp_path / "old.yaml"
    )
    with pytest.raises(ConfigError, match=r"\(not recorded\)"):
        tuned_choice(legacy, "nee", "pernn", True, "US-Tw3", "abc123")
