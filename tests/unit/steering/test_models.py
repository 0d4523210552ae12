"""Every configured steering model builds, runs forward and backward, has the paper's parameter
count, and its numpy twin gives the torch model's outputs."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from pernn.config import load_params
from pernn.nn.blocks import MLPConfig
from pernn.nn.checkpoint import load_model, save_model
from pernn.nn.registry import ProblemSpec, Stats, build_model, parameter_table
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering.data import VARIABLES, physics_label
from pernn.steering.policy import NetSteer, NumpyNet, export
from pernn.steering.stages import resolve_physics
from pernn.torcs.policies import Observation
from pernn.train.runs import zero_output_layer

PARAMS = load_params()
ENTRIES = scfg.load_models(PARAMS)
PHYSICS, CAR = resolve_physics(PARAMS)
FEATURES = sc.expand_features(scfg.load("split_steering", scfg.SplitConfig, PARAMS).features)
# The paper's parameter counts (its text; pernn.steering.paper.PARAMETERS); the FCNN layer lists
# are the paper's without its 4-unit layer, as the authors' saved models (docs/steering.md, Models)
EXPECTED = {
    "fcnn_small": 6977,  # [64, 32, 16, 8, 1] on 65 inputs
    "fcnn_medium": 60801,  # [256, 128, 64, 32, 16, 8, 1]
    "fcnn_large": 767617,  # [1024, 512, ..., 8, 1]
    "pinn": 6977,  # FCNN-small + a physics loss term
    "penn": 2794,  # [32, 16, 8, 2]
    "pernn": 5611,  # 2,794 + the residual [32, 16, 8, 4, 1] on the inputs: 2,817
}


def problem() -> ProblemSpec:
    rng = np.random.default_rng(0)
    mean = tuple(float(v) for v in rng.uniform(-50, 150, len(FEATURES)))
    std = tuple(float(v) for v in rng.uniform(0.5, 60, len(FEATURES)))
    variables = {
        "steer": Stats((0.0,), (0.1,)),
        "theta": Stats((0.0,), (0.4,)),
        "lookahead": Stats((110.0,), (70.0,)),
        "steer_pp": Stats((0.0,), (0.05,)),
    }
    assert set(variables) == set(VARIABLES)
    return ProblemSpec(inputs={"x": Stats(mean, std)}, variables=variables, output="steer")


def batch(n: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, len(FEATURES), generator=g) * 200.0
    return {"x": x, "steer": torch.rand(n, 1, generator=g) * 2 - 1}


def test_the_configured_models_are_the_papers():
    assert set(ENTRIES) >= set(EXPECTED)
    assert len(FEATURES) == 65
    # TORCS car1-trb1.xml: Front Axle/xpos - Rear Axle/xpos = 1.22 - (-1.42) m; Steer/steer lock
    # 21 deg = 0.366519 rad (the authors' MAX_STEERING_ANGLE_DEG, notes/authors-code.md §1.6)
    assert CAR["car"] == "car1-trb1" and CAR["wheelbase_m"] == pytest.approx(2.64)
    assert PHYSICS["pure_pursuit"]["steer_lock_rad"] == pytest.approx(0.366519, abs=1e-6)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_model_builds_forwards_backprops_with_the_paper_count(name):
    torch.manual_seed(0)
    model = build_model(ENTRIES[name].net, problem(), PHYSICS)
    counts = parameter_table(model)
    assert counts["total"] == EXPECTED[name]
    out = model(batch())
    assert out["steer"].shape == (4, 1) and torch.isfinite(out["steer"]).all()
    out["steer"].sum().backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    if name == "pernn":
        assert counts["residual"] == 2817 and counts["encoder"] + counts["heads"] == 2794
        assert model.residual_from == "input"
    if name in ("penn", "pernn"):
        assert {"theta", "lookahead", "steer_physics"} <= set(out)


def test_pure_pursuit_output_follows_the_formula():
    model = build_model(ENTRIES["penn"].net, problem(), PHYSICS).eval()
    out = model(batch(8))
    L, lock = CAR["wheelbase_m"], PHYSICS["pure_pursuit"]["steer_lock_rad"]
    th, la = out["theta"].detach().double(), out["lookahead"].detach().double()
    want = torch.clamp(-torch.atan(2 * L * torch.sin(th) / la.clamp(min=1.0)) / lock, -1, 1)
    torch.testing.assert_close(out["steer"].detach().double(), want, atol=1e-6, rtol=1e-6)
    # the PINN's physics target is the same block on the heuristic labels
    theta, lookahead = torch.tensor([[0.3], [-0.1]]), torch.tensor([[20.0], [200.0]])
    pp = physics_label(theta, lookahead, PHYSICS).double()
    expect = -np.arctan(2 * L * np.sin([0.3, -0.1]) / np.array([20.0, 200.0])) / lock
    np.testing.assert_allclose(pp.numpy().ravel(), np.clip(expect, -1, 1), rtol=1e-5)


def test_zero_initialised_residual_makes_pernn_start_as_penn():
    torch.manual_seed(0)
    pernn = build_model(ENTRIES["pernn"].net, problem(), PHYSICS).eval()
    zero_output_layer(pernn.residual)
    out = pernn(batch())
    torch.testing.assert_close(out["residual"], torch.zeros(4, 1))
    torch.testing.assert_close(out["steer"], out["steer_physics"])


def _variants():
    base = ENTRIES["pernn"].net
    skip = dataclasses.replace(
        base,
        encoder=MLPConfig(hidden=(16, 8), layer="skip", norm=True, activation="leaky_relu"),
    )
    add = dataclasses.replace(
        base, encoder=MLPConfig(hidden=(12, 8), layer="skip", skip_mode="add", activation="tanh")
    )
    return {**{k: v.net for k, v in ENTRIES.items()}, "skip_bn": skip, "skip_add": add}


EPS32 = float(np.finfo(np.float32).eps)
TINY32 = float(np.finfo(np.float32).tiny)  # below it float32 underflows (a saturated output)


def float64_and_float32_error(model, x, draws: int = 8):
    """The outputs in float64 (the exact function) and, per element, how far a float32
    evaluation may legitimately be from them. The twin and torch compute the same function in
    float32 through different BLAS libraries (numpy's OpenBLAS, torch's MKL), whose kernels
    depend on the processor and on OPENBLAS_CORETYPE: they agree to what float32 delivers, not
    bit for bit. By backward error analysis a float32 product is the exact product with each
    weight and input changed by at most n * eps32 relatively (n = the widest layer's fan-in,
    Higham, Accuracy and Stability of Numerical Algorithms, 3.5); the scale is the largest
    change of each output over ``draws`` float64 evaluations with such random changes."""
    m64 = copy.deepcopy(model).double().eval()
    fan_in = max(p.shape[-1] for p in m64.parameters() if p.dim() == 2)
    u = fan_in * EPS32
    x64 = {k: v.double() if v.is_floating_point() else v for k, v in x.items()}
    gen = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        exact = {k: v.numpy() for k, v in m64(x64).items()}
        scale = {k: np.zeros_like(v) for k, v in exact.items()}
        base = [p.clone() for p in m64.parameters()]
        for _ in range(draws):
            for p, p0 in zip(m64.parameters(), base, strict=True):
                p.copy_(p0 * (1 + u * (2 * torch.rand(p0.shape, generator=gen) - 1)))
            xs = {
                k: v * (1 + u * (2 * torch.rand(v.shape, generator=gen) - 1))
                if v.is_floating_point()
                else v
                for k, v in x64.items()
            }
            for k, v in m64(xs).items():
                scale[k] = np.maximum(scale[k], np.abs(v.numpy() - exact[k]))
    return exact, scale


@pytest.mark.parametrize("name", sorted(_variants()))
def test_numpy_twin_equals_torch(name, tmp_path):
    torch.manual_seed(1)
    net_cfg = _variants()[name]
    model = build_model(net_cfg, problem(), PHYSICS)
    model.train()
    for _ in range(3):  # move batch-norm statistics away from their defaults
        model(batch(64, seed=5))
    with torch.no_grad():
        for p in model.parameters():  # a non-trivial, non-zero model
            p.add_(torch.randn_like(p) * 0.05)
    model.eval()
    x = batch(256, seed=7)
    with torch.inference_mode():
        ref = model(x)
    exact, scale = float64_and_float32_error(model, x)
    twin = export(model)
    got = twin.forward(x["x"].numpy())
    for key in ("steer", "theta", "lookahead", "residual", "steer_physics"):
        if key in ref:
            tol = 4 * scale[key] + 8 * EPS32 * np.abs(exact[key]) + TINY32
            assert (np.abs(ref[key].numpy() - exact[key]) <= tol).all(), ("torch", key)
            assert (np.abs(got[key] - exact[key]) <= tol).all(), ("twin", key)
    loaded = NumpyNet.load(twin.save(tmp_path / "policy.npz"))
    np.testing.assert_array_equal(loaded.forward(x["x"].numpy())["steer"], got["steer"])
    # the same through a saved checkpoint (weights_only=True)
    save_model(model, tmp_path / "model.pt", net_cfg, problem(), PHYSICS)
    reloaded, _ = load_model(tmp_path / "model.pt")
    with torch.inference_mode():
        again = reloaded(x)["steer"].numpy()
    tol = 8 * scale["steer"] + 16 * EPS32 * np.abs(exact["steer"]) + TINY32
    assert (np.abs(again - got["steer"]) <= tol).all()


def test_live_policy_reads_the_configured_features_from_the_scr_row():
    model = build_model(ENTRIES["pernn"].net, problem(), PHYSICS).eval()
    twin = export(model)
    values = np.random.default_rng(3).uniform(0, 200, 89)
    steer = NetSteer(twin, FEATURES)
    x = np.array([values[sc.INDEX[f]] for f in FEATURES], dtype=np.float32)
    with torch.inference_mode():
        want = float(model({"x": torch.from_numpy(x).reshape(1, -1)})["steer"])
    assert steer(Observation(values)) == pytest.approx(want, rel=1e-5, abs=1e-6)
    assert set(steer.last) >= {"steer", "theta", "lookahead"}
    assert steer.idx[:36].tolist() == list(range(8, 44))  # opponents first, as the authors


TWIN_PROBE = """
import hashlib, sys
import numpy as np
import pernn  # noqa: F401
from pernn.steering.policy import NumpyNet

net = NumpyNet.load(sys.argv[1])
x = np.random.default_rng(3).uniform(0.0, 200.0, size=(256, net.n_inputs)).astype(np.float32)
h = hashlib.sha256()
for n in (1, 256):  # one tick as the live policy runs, and a batch
    out = net.forward(x[:n])
    for k in sorted(out):
        h.update(np.ascontiguousarray(out[k]).tobytes())
print(h.hexdigest())
"""


@pytest.mark.parametrize("name", ["fcnn_medium", "pernn"])
def test_the_live_policy_gives_the_same_bits_whatever_blas_kernel_the_host_picks(name, tmp_path):
    """The numpy twin drives every live episode, which amplifies last bits into other laps: its
    matrix products run in numpy's own loops, so OPENBLAS_CORETYPE (which a host may set, and
    which changed the twin's float32 outputs in the 7th digit through BLAS) changes nothing."""
    import os
    import subprocess
    import sys

    torch.manual_seed(2)
    model = build_model(ENTRIES[name].net, problem(), PHYSICS).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    path = export(model).save(tmp_path / "policy.npz")
    hashes = {}
    for core in (None, "Prescott", "Sandybridge"):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        if core:
            env["OPENBLAS_CORETYPE"] = core
        out = subprocess.run(
            [sys.executable, "-c", TWIN_PROBE, str(path)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
            timeout=120,
        )
        hashes[core] = out.stdout.strip().splitlines()[-1]
    assert len(set(hashes.values())) == 1, hashes
