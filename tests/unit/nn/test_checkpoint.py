"""Saved models: the same weights give the same bytes (DVC hashes a model by its bytes)."""

import torch

import pernn  # noqa: F401 - first, so the pinned numerics apply before torch loads
from pernn.nn.blocks import MLPConfig
from pernn.nn.checkpoint import load_model, save_model
from pernn.nn.registry import HeadConfig, NeuralModelConfig, ProblemSpec, Stats, build_model


def _model():
    torch.manual_seed(0)
    problem = ProblemSpec(
        inputs={"x": Stats((0.0, 0.0), (1.0, 1.0))},
        variables={"y": Stats((0.0,), (1.0,))},
        output="y",
    )
    cfg = NeuralModelConfig(encoder=MLPConfig(hidden=(4,)), direct=HeadConfig(("y",)))
    return build_model(cfg, problem), cfg, problem


def test_the_same_model_saved_twice_is_byte_identical_and_loads_back(tmp_path):
    net, cfg, problem = _model()
    a = save_model(net, tmp_path / "a" / "model.pt", cfg, problem, meta={"seed": 0})
    b = save_model(net, tmp_path / "elsewhere" / "model.pt", cfg, problem, meta={"seed": 0})
    # the first version named the archive after its random temporary file: never equal
    assert a.read_bytes() == b.read_bytes()
    assert sorted(p.name for p in a.parent.iterdir()) == ["model.pt"]  # no temporary left
    loaded, info = load_model(b)
    x = {"x": torch.randn(5, 2)}
    torch.testing.assert_close(loaded(x)["y"], net.eval()(x)["y"], rtol=0, atol=0)
    assert info["meta"] == {"seed": 0}
