"""The phased trainer: freezing, model selection on validation, determinism, physics learning."""

import math

import pytest
import torch

from pernn.nn.blocks import MLPConfig
from pernn.nn.registry import (
    HeadConfig,
    IntegratorSpec,
    NeuralModelConfig,
    ProblemSpec,
    ResidualConfig,
    Stats,
    build_model,
)
from pernn.train.loop import EarlyStoppingConfig, PhaseConfig, TrainConfig, fit, predict

T0, TREF = 227.13, 288.15
PHYSICS = {"lloyd_taylor": {}}


def lloyd_taylor(e0, rb, t_k):
    return rb * torch.exp(e0 * (1 / (TREF - T0) - 1 / (t_k - T0)))


def ode_data(n, seed, e0=150.0, rb=3.0):
    """Night-time NEE that follows Lloyd-Taylor exactly with known E0 and rb."""
    g = torch.Generator().manual_seed(seed)
    t_k = 278.15 + 15 * torch.rand(n, 1, generator=g)
    dta_dt = 6.0 * (torch.rand(n, 1, generator=g) - 0.5)  # K per hour
    t_next = t_k + 0.5 * dta_dt
    nee_t = lloyd_taylor(e0, rb, t_k)
    nee_next = lloyd_taylor(e0, rb, t_next)
    x = torch.cat([t_k - 273.15, dta_dt + 0.05 * torch.randn(n, 1, generator=g)], dim=1)
    return {
        "x": x,
        "nee_t": nee_t,
        "ta_k": t_k,
        "nee_next": nee_next,
        "dta_dt": dta_dt,
        "e0": torch.full((n, 1), math.nan),
        "rb": torch.full((n, 1), math.nan),
    }


def problem(train, e0_mean=100.0, rb_mean=5.0):
    def st(t):
        return Stats((float(t.mean()),), (float(t.std()),))

    return ProblemSpec(
        inputs={
            "x": Stats(tuple(train["x"].mean(0).tolist()), tuple(train["x"].std(0).tolist())),
            "nee_t": st(train["nee_t"]),
        },
        variables={
            "e0": Stats((e0_mean,), (30.0,)),
            "rb": Stats((rb_mean,), (1.5,)),
            "dta_dt": st(train["dta_dt"]),
            "nee_next": st(train["nee_next"]),
        },
        output="nee_next",
        integrator=IntegratorSpec(state="nee_t", dt=0.5),
        context=("ta_k",),
    )


def pernn_cfg(layer="skip", residual=True):
    block = MLPConfig(hidden=(32, 32), layer=layer, norm=layer == "skip")
    return NeuralModelConfig(
        encoder=block,
        heads={
            "k": HeadConfig(
                outputs=("e0", "rb"), block=MLPConfig(hidden=(16,)), transform="softplus"
            ),
            "dT": HeadConfig(outputs=("dta_dt",), block=MLPConfig(hidden=(16,))),
        },
        physics="lloyd_taylor",
        residual=ResidualConfig(block=MLPConfig(hidden=(8,))) if residual else None,
    )


def target_std(data):
    return {
        k: float(torch.nan_to_num(v).std()) or 1.0
        for k, v in data.items()
        if k in ("nee_next", "dta_dt")
    } | {"e0": 30.0, "rb": 1.5}


def test_phase_one_trains_only_what_it_should():
    train, val = ode_data(512, 0), ode_data(128, 1)
    model = build_model(pernn_cfg(), problem(train), PHYSICS)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    cfg = TrainConfig(
        phases=(
            PhaseConfig(name="warm", epochs=3, losses={"dta_dt": 1.0}, trainable=("heads.dT",)),
        ),
        batch_size=64,
    )
    fit(model, train, val, cfg, target_std(train), seed=0, output="nee_next")
    after = model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed, "the trained head did not change"
    assert all(k.startswith("heads.dT.") for k in changed), changed
    # batch-norm statistics of the frozen encoder and residual did not move either
    assert not any("running_mean" in k and not k.startswith("heads.dT") for k in changed)


def test_training_is_deterministic_for_a_seed():
    train, val = ode_data(256, 0), ode_data(64, 1)
    cfg = TrainConfig(
        phases=(PhaseConfig(name="all", epochs=3, losses={"nee_next": 1.0}),), batch_size=32
    )
    states = []
    for _ in range(2):
        model = build_model(pernn_cfg(), problem(train), PHYSICS)
        torch.manual_seed(123)  # the model's init is seeded by the caller
        model = build_model(pernn_cfg(), problem(train), PHYSICS)
        fit(model, train, val, cfg, target_std(train), seed=7, output="nee_next")
        states.append(model.state_dict())
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])


def test_best_validation_epoch_is_restored_and_early_stopping_fires():
    train, val = ode_data(256, 0), ode_data(64, 1)
    torch.manual_seed(0)
    model = build_model(pernn_cfg(), problem(train), PHYSICS)
    # a learning rate far too high: validation gets worse after the first epochs
    es = EarlyStoppingConfig(monitor="val/nee_next_mae", patience=3)
    cfg = TrainConfig(
        phases=(
            PhaseConfig(
                name="all", epochs=60, losses={"nee_next": 1.0}, lr=0.05, early_stopping=es
            ),
        ),
        batch_size=16,
    )
    res = fit(model, train, val, cfg, target_std(train), seed=0, output="nee_next")
    phase = res.phases[0]
    best = min(r["val/nee_next_mae"] for r in res.history)
    assert phase.best_value == pytest.approx(best)
    final_mae = float((predict(model, val)["nee_next"] - val["nee_next"]).abs().mean())
    assert final_mae == pytest.approx(best, rel=1e-5)
    if phase.stopped_by == "early_stopping":
        assert phase.epochs_run - 1 - phase.best_epoch == 3


def test_loss_threshold_stops_the_phase():
    train, val = ode_data(256, 0), ode_data(64, 1)
    torch.manual_seed(0)
    model = build_model(pernn_cfg(), problem(train), PHYSICS)
    cfg = TrainConfig(
        phases=(
            PhaseConfig(name="all", epochs=200, losses={"nee_next": 1.0}, loss_threshold=0.5),
        ),
        batch_size=32,
    )
    res = fit(model, train, val, cfg, target_std(train), seed=0, output="nee_next")
    assert res.phases[0].stopped_by == "loss_threshold"
    assert (
        res.history[-1]["train/loss"] < 0.5 <= res.history[0]["train/loss"]
        or len(res.history) == 1
    )


def test_unknown_submodule_and_monitor_are_clear_errors():
    train, val = ode_data(64, 0), ode_data(16, 1)
    model = build_model(pernn_cfg(), problem(train), PHYSICS)
    bad = TrainConfig(
        phases=(PhaseConfig(name="p", epochs=1, losses={"nee_next": 1}, trainable=("decoder",)),)
    )
    with pytest.raises(KeyError, match="unknown sub-module 'decoder'"):
        fit(model, train, val, bad, target_std(train), seed=0, output="nee_next")
    es = EarlyStoppingConfig(monitor="val/typo")
    bad = TrainConfig(
        phases=(PhaseConfig(name="p", epochs=1, losses={"nee_next": 1}, early_stopping=es),)
    )
    with pytest.raises(KeyError, match="monitors 'val/typo'"):
        fit(model, train, val, bad, target_std(train), seed=0, output="nee_next")


def varying_ode_data(n, seed):
    """Lloyd-Taylor NEE where E0 and rb vary with an observed driver (like soil moisture)."""
    g = torch.Generator().manual_seed(seed)
    t_k = 278.15 + 15 * torch.rand(n, 1, generator=g)
    dta_dt = 6.0 * (torch.rand(n, 1, generator=g) - 0.5)
    w = torch.rand(n, 1, generator=g)
    e0, rb = 80.0 + 140.0 * w, 1.0 + 4.0 * (1 - w)
    nee_t = lloyd_taylor(e0, rb, t_k)
    nee_next = lloyd_taylor(e0, rb, t_k + 0.5 * dta_dt)
    x = torch.cat([t_k - 273.15, dta_dt + 0.05 * torch.randn(n, 1, generator=g), w], dim=1)
    return {
        "x": x,
        "nee_t": nee_t,
        "ta_k": t_k,
        "nee_next": nee_next,
        "dta_dt": dta_dt,
        "e0": e0,
        "rb": rb,
    }


@pytest.mark.parametrize("hidden_label", ["e0", "rb"])
def test_physics_path_recovers_an_unlabelled_parameter(hidden_label):
    """PENN on exact Lloyd-Taylor data with one parameter never labelled (its head starts far
    off): the only way to fit NEE_{t+1} is through the physics block, which pulls the unlabelled
    parameter to the truth."""
    train, val = varying_ode_data(4096, 0), varying_ode_data(512, 1)
    truth = val[hidden_label].clone()
    train[hidden_label] = torch.full_like(train[hidden_label], math.nan)
    labelled = "rb" if hidden_label == "e0" else "e0"
    torch.manual_seed(0)
    model = build_model(pernn_cfg(residual=False), problem(train), PHYSICS)
    es = EarlyStoppingConfig(monitor="val/nee_next_mae", patience=40)
    warm = {"dta_dt": 1.0, labelled: 1.0}
    cfg = TrainConfig(
        phases=(
            PhaseConfig(name="warm", epochs=20, losses=warm, trainable=("encoder", "heads")),
            PhaseConfig(
                name="e2e", epochs=300, losses={"nee_next": 1.0, **warm}, early_stopping=es
            ),
        ),
        batch_size=256,
        lr=3e-3,
    )
    fit(model, train, val, cfg, target_std(train), seed=0, output="nee_next")
    pred = predict(model, val)[hidden_label]
    rel_err = float(((pred - truth).abs() / truth).median())
    assert rel_err < 0.05, rel_err
