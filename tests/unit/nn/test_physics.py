import math

import pytest
import torch

from pernn.nn.physics import LloydTaylorTendency, PurePursuit, build_physics
from pernn.schema import LLOYD_TAYLOR_T0_K, LLOYD_TAYLOR_TREF_K


def _lt_env(n=50, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "e0": 50 + 300 * torch.rand(n, 1, generator=g, dtype=torch.float64),
        "rb": 0.5 + 8 * torch.rand(n, 1, generator=g, dtype=torch.float64),
        "ta_k": 263.15 + 40 * torch.rand(n, 1, generator=g, dtype=torch.float64),
        "dta_dt": torch.randn(n, 1, generator=g, dtype=torch.float64),
    }


def test_lloyd_taylor_tendency_equals_autograd_derivative_of_reco():
    block = LloydTaylorTendency().double()
    env = _lt_env()
    t = env["ta_k"].clone().requires_grad_(True)
    reco = block.reco(env["e0"], env["rb"], t)
    (dreco_dt,) = torch.autograd.grad(reco.sum(), t)
    torch.testing.assert_close(block(env), dreco_dt * env["dta_dt"], rtol=1e-10, atol=1e-12)


def test_lloyd_taylor_reference_values_in_kelvin():
    block = LloydTaylorTendency().double()
    e0, rb = torch.tensor([[120.0]], dtype=torch.float64), torch.tensor([[4.0]])
    t_ref = torch.tensor([[LLOYD_TAYLOR_TREF_K]], dtype=torch.float64)
    assert float(block.reco(e0, rb, t_ref)) == pytest.approx(4.0, rel=1e-12)  # R(Tref) == rb
    t = torch.tensor([[273.15 + 25.0]], dtype=torch.float64)
    # Lloyd & Taylor (1994) as REddyProc's fLloydTaylor and the paper: Tref = 15 degC = 288.15 K,
    # T0 = -46.02 degC = 227.13 K (docs/partitioning.md; notes/authors-code.md §3 item 12)
    expected = 4.0 * math.exp(120.0 * (1 / (288.15 - 227.13) - 1 / (298.15 - 227.13)))
    assert float(block.reco(e0, rb, t)) == pytest.approx(expected, rel=1e-12)
    assert float(block.t0) == pytest.approx(LLOYD_TAYLOR_T0_K)


def test_authors_compat_reproduces_their_sign_error():
    block = LloydTaylorTendency(authors_compat=True).double()
    # their code: T in degC, (T - 46.02) and Tref = 10 degC (climate/models/*.py in the authors'
    # repository, notes/authors-code.md §2.2)
    e0, rb, t_c = 100.0, 2.0, 12.0
    expected = rb * math.exp(e0 * (1 / (10 - 46.02) - 1 / (t_c - 46.02)))
    got = block.reco(
        torch.tensor(e0), torch.tensor(rb), torch.tensor(273.15 + t_c, dtype=torch.float64)
    )
    assert float(got) == pytest.approx(expected, rel=1e-9)


def test_pure_pursuit_geometry_and_sign():
    # 0.366519 rad = 21 deg: car1-trb1's steer lock (the authors' MAX_STEERING_ANGLE_DEG = 21)
    pp = PurePursuit(wheelbase_m=2.5, steer_lock_rad=0.366519, saturation="none").double()
    theta = torch.tensor([[0.0], [0.1], [-0.1]], dtype=torch.float64)
    look = torch.tensor([[30.0], [30.0], [30.0]], dtype=torch.float64)
    out = pp({"theta": theta, "lookahead": look})
    delta = math.atan(2 * 2.5 * math.sin(0.1) / 30.0)
    assert out[0, 0] == 0.0
    # look-ahead point to the right (theta > 0, clockwise) -> negative (right) steering command
    assert float(out[1, 0]) == pytest.approx(-delta / 0.366519, rel=1e-12)
    assert float(out[2, 0]) == pytest.approx(delta / 0.366519, rel=1e-12)


def test_pure_pursuit_saturation_clips_to_command_range():
    pp = PurePursuit(wheelbase_m=2.5, saturation="clip")
    out = pp({"theta": torch.tensor([[1.2]]), "lookahead": torch.tensor([[2.0]])})
    assert float(out) == -1.0


def test_physics_blocks_are_parameter_free_and_registered():
    for kind, params in [("lloyd_taylor", {}), ("pure_pursuit", {"wheelbase_m": 2.4})]:
        block = build_physics(kind, params)
        assert sum(p.numel() for p in block.parameters()) == 0
        assert len(list(block.buffers())) >= 2
    with pytest.raises(KeyError, match="unknown physics block 'ohm'"):
        build_physics("ohm", {})


# --- the light response (Lasslop et al. 2010), as the daytime partitioning fits it ---------


def _lasslop_env(n=400, seed=1):
    g = torch.Generator().manual_seed(seed)

    def u(lo, hi):
        return lo + (hi - lo) * torch.rand(n, 1, generator=g, dtype=torch.float64)

    return {
        "alpha": u(0.005, 0.1),
        "beta0": u(2.0, 60.0),
        "k": u(0.0, 0.1),
        "rb": u(0.5, 8.0),
        "e0": u(50.0, 300.0),
        "rg": u(-5.0, 1100.0),  # a few negative (a night-time sensor offset)
        "vpd": u(0.0, 40.0),  # below and above VPD0 = 10 hPa
        "ta_k": u(263.15, 308.15),
    }


def test_lasslop_equals_the_daytime_partitionings_model():
    """Against pernn.flux.daytime.nee_lrc, the numpy model whose windowed fits match
    REddyProc's sGLFluxPartition (tests/unit/flux): the same float64 formula evaluated in
    another order, so agreement to a few ulps."""
    import numpy as np

    from pernn.flux.daytime import nee_lrc

    block = build_physics("lasslop", {}).double()
    env = _lasslop_env()
    got = block(env).numpy().ravel()
    rg = np.clip(env["rg"].numpy().ravel(), 0.0, None)
    want = np.array(
        [
            nee_lrc(
                [float(env[p][i]) for p in ("k", "beta0", "alpha", "rb", "e0")],
                rg[i],
                float(env["vpd"][i]),
                float(env["ta_k"][i]),
            )
            for i in range(len(rg))
        ]
    )
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
    assert (env["vpd"] > 10).any() and (env["vpd"] <= 10).any() and (env["rg"] <= 0).any()


def test_lasslop_at_night_is_respiration_and_no_vpd_means_no_limitation():
    block = build_physics("lasslop", {}).double()
    env = _lasslop_env(n=20)
    env["rg"] = torch.zeros_like(env["rg"]) - 2.0
    env["beta0"] = torch.zeros_like(env["beta0"])  # 0 / 0 must not appear
    reco = block.reco(env["rb"], env["e0"], env["ta_k"])
    torch.testing.assert_close(block(env), reco, rtol=0, atol=0)
    t_ref = torch.full((1, 1), LLOYD_TAYLOR_TREF_K, dtype=torch.float64)
    assert float(block.reco(torch.tensor([[3.0]]), torch.tensor([[200.0]]), t_ref)) == 3.0
    day = _lasslop_env(n=20, seed=2)
    missing = {**day, "vpd": torch.full_like(day["vpd"], float("nan"))}
    dry_free = {**day, "vpd": torch.zeros_like(day["vpd"])}  # below VPD0: beta = beta0
    torch.testing.assert_close(block(missing), block(dry_free), rtol=0, atol=0)


def test_lasslop_gradients_have_the_physical_signs():
    """More light use (alpha) or capacity (beta0) lowers NEE in daylight; a stronger VPD
    limitation (k) raises it only above VPD0; more respiration (rb) raises it."""
    block = build_physics("lasslop", {}).double()
    env = _lasslop_env()
    leaves = {p: env[p].clone().requires_grad_(True) for p in ("alpha", "beta0", "k", "rb")}
    nee = block({**env, **leaves})
    grads = dict(zip(leaves, torch.autograd.grad(nee.sum(), list(leaves.values())), strict=True))
    light = env["rg"] > 0
    assert torch.isfinite(torch.stack(list(grads.values()))).all()
    assert (grads["alpha"][light] < 0).all() and (grads["beta0"][light] < 0).all()
    assert (grads["alpha"][~light] == 0).all()
    above = light & (env["vpd"] > 10)
    assert (grads["k"][above] > 0).all() and (grads["k"][env["vpd"] <= 10] == 0).all()
    assert (grads["rb"] > 0).all()


def test_lasslop_is_a_parameter_free_block_a_pernn_predicts_through():
    from pernn.nn.blocks import MLPConfig
    from pernn.nn.registry import (
        HeadConfig,
        NeuralModelConfig,
        ProblemSpec,
        ResidualConfig,
        Stats,
        build_model,
    )

    block = build_physics("lasslop", {"vpd0_hpa": 10.0})
    assert list(block.parameters()) == []
    assert {k: float(v) for k, v in block.state_dict().items()} == pytest.approx(
        {"vpd0": 10.0, "t_ref": LLOYD_TAYLOR_TREF_K, "t0": LLOYD_TAYLOR_T0_K}
    )
    names = ("alpha", "beta0", "k", "rb", "e0")
    problem = ProblemSpec(
        inputs={"x": Stats((0.0,) * 3, (1.0,) * 3)},
        variables={n: Stats((1.0,), (0.5,)) for n in (*names, "nee")},
        output="nee",
        context=("rg", "vpd", "ta_k"),
    )
    cfg = NeuralModelConfig(
        encoder=MLPConfig(hidden=(8,)),
        heads={"light": HeadConfig(names, transform="softplus")},
        physics="lasslop",
        residual=ResidualConfig(MLPConfig(hidden=(4,))),
    )
    net = build_model(cfg, problem, {"lasslop": {}})
    env = _lasslop_env(n=16)
    batch = {"x": torch.randn(16, 3), **{k: env[k].float() for k in ("rg", "vpd", "ta_k")}}
    out = net(batch)
    torch.testing.assert_close(out["nee"], out["nee_physics"] + out["residual"])
    out["nee"].sum().backward()
    assert all(p.grad is not None for p in net.heads.parameters())


def _relative_pernn(priors=None, context=("rg", "vpd", "ta_k", "alpha_p", "beta0_p", "rb_p")):
    from pernn.nn.blocks import MLPConfig
    from pernn.nn.registry import (
        HeadConfig,
        NeuralModelConfig,
        ProblemSpec,
        ResidualConfig,
        Stats,
        build_model,
    )

    names = ("alpha", "beta0", "k", "rb", "e0")
    problem = ProblemSpec(
        inputs={"x": Stats((0.0,) * 3, (1.0,) * 3)},
        variables={n: Stats((1.0,), (0.5,)) for n in (*names, "nee")},
        output="nee",
        context=context,
    )
    priors = {"alpha": "alpha_p", "beta0": "beta0_p", "rb": "rb_p"} if priors is None else priors
    cfg = NeuralModelConfig(
        encoder=MLPConfig(hidden=(8,)),
        heads={
            "light": HeadConfig(
                ("alpha", "beta0", "rb"), MLPConfig(hidden=(4,)), "relative", priors
            ),
            "rest": HeadConfig(("k", "e0"), transform="softplus"),
        },
        physics="lasslop",
        residual=ResidualConfig(MLPConfig(hidden=(4,))),
    )
    torch.manual_seed(0)
    return build_model(cfg, problem, {"lasslop": {}}), cfg, problem


def test_a_relative_head_starts_at_its_prior_and_learns_a_factor():
    """transform relative: v = prior * exp(h), the output layer zeroed at construction, so a
    gap-filling PERNN starts as the physics with the parameters estimated outside the gap."""
    net, _, _ = _relative_pernn()
    env = _lasslop_env(n=32)
    priors = {"alpha_p": env["alpha"], "beta0_p": env["beta0"], "rb_p": env["rb"]}
    batch = {
        "x": torch.randn(32, 3),
        **{k: env[k].float() for k in ("rg", "vpd", "ta_k")},
        **{k: v.float() for k, v in priors.items()},
    }
    out = net(batch)
    for name in ("alpha", "beta0", "rb"):
        torch.testing.assert_close(out[name], priors[f"{name}_p"].float(), rtol=0, atol=0)
    # with the head's factor changed, the parameter moves by exactly that factor
    last = [m for m in net.heads["light"].block.modules() if isinstance(m, torch.nn.Linear)][-1]

    def raw(factor):  # the head output giving this factor: exp(2 tanh(h / 2)) = factor
        return 2.0 * math.atanh(math.log(factor) / 2.0)

    with torch.no_grad():
        last.bias.copy_(torch.tensor([raw(2.0), 0.0, raw(0.5)]))
    out = net(batch)
    torch.testing.assert_close(out["alpha"], 2.0 * priors["alpha_p"].float())
    torch.testing.assert_close(out["rb"], 0.5 * priors["rb_p"].float())
    out["nee"].sum().backward()
    assert last.weight.grad is not None and last.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="needs the batch"):
        net.heads["light"](torch.zeros(2, 8))
    # bounded: a head output far outside the training range scales by at most exp(2)
    with torch.no_grad():
        last.bias.fill_(1e6)
    assert torch.all(net(batch)["alpha"] <= math.exp(2.0) * priors["alpha_p"].float() * 1.0001)


def test_a_relative_head_needs_declared_priors_for_every_output():
    with pytest.raises(ValueError, match="missing \\['rb'\\]"):
        _relative_pernn(priors={"alpha": "alpha_p", "beta0": "beta0_p"})
    with pytest.raises(ValueError, match="rb_p"):
        _relative_pernn(context=("rg", "vpd", "ta_k", "alpha_p", "beta0_p"))


def test_a_model_with_relative_heads_saves_and_loads(tmp_path):
    from pernn.nn.checkpoint import load_model, save_model

    net, cfg, problem = _relative_pernn()
    path = save_model(net, tmp_path / "model.pt", cfg, problem, {"lasslop": {}})
    loaded, _ = load_model(path)
    env = _lasslop_env(n=8)
    batch = {
        "x": torch.randn(8, 3),
        **{k: env[k].float() for k in ("rg", "vpd", "ta_k")},
        "alpha_p": env["alpha"].float(),
        "beta0_p": env["beta0"].float(),
        "rb_p": env["rb"].float(),
    }
    torch.testing.assert_close(loaded(batch)["nee"], net.eval()(batch)["nee"], rtol=0, atol=0)
