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
