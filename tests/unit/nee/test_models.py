"""Every configured NEE model builds, runs forward and backward; ablation structure is right."""

import pytest
import torch

from pernn.config import get_section, load_params
from pernn.nee import config as nc
from pernn.nee.data import load_splits, problem_spec
from pernn.nn.blocks import SkipLayer
from pernn.nn.registry import build_model

PARAMS = load_params()
ENTRIES = nc.load_models(PARAMS)
NEURAL = sorted(k for k, v in ENTRIES.items() if isinstance(v, nc.NeuralEntry))


@pytest.fixture(scope="module")
def problem_and_batch(processed_root):
    cfg = nc.NeeDataConfig(
        site="SYN", processed_dir=processed_root, features=("ta_degc", "sw_in_w_m2", "vpd_hpa")
    )
    train = load_splits(cfg)["train"]
    batch = {k: v[:4] for k, v in train.tensors.items()}
    return problem_spec(train), batch


@pytest.mark.parametrize("name", NEURAL)
def test_every_configured_network_builds_forwards_and_backprops(name, problem_and_batch):
    problem, batch = problem_and_batch
    torch.manual_seed(0)
    model = build_model(ENTRIES[name].net, problem, get_section(PARAMS, "physics"))
    out = model(batch)
    assert out["nee_next"].shape == (4, 1)
    assert torch.isfinite(out["nee_next"]).all()
    out["nee_next"].sum().backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_ablations_differ_exactly_in_what_their_names_say(problem_and_batch):
    problem, _ = problem_and_batch
    physics = get_section(PARAMS, "physics")
    m = {n: build_model(ENTRIES[n].net, problem, physics) for n in NEURAL}
    assert m["pernn"].residual is not None and m["penn"].residual is None
    assert m["pernn_noskip"].residual is not None and m["penn_noskip"].residual is None
    has_skip = {
        n: any(isinstance(x, SkipLayer) for x in model.modules()) for n, model in m.items()
    }
    paper = {n: v for n, v in has_skip.items() if not n.endswith("_met")}
    assert paper == {
        "fcnn": True,
        "penn": True,
        "penn_noskip": False,
        "pernn": True,
        "pernn_noskip": False,
        "pinn": True,
    }
    # the gap-filling entries are their paper twins on other drivers, nothing else
    for n in (k for k in NEURAL if k.endswith("_met")):
        twin = n.removesuffix("_met")
        assert ENTRIES[n].features == "met" and ENTRIES[twin].features is None
        assert (
            ENTRIES[n].net == ENTRIES[twin].net and ENTRIES[n].schedule == ENTRIES[twin].schedule
        )
    assert m["pinn"].physics_mode == "loss_only" and m["pinn"].direct is not None
    assert m["fcnn"].physics is None and len(m["fcnn"].heads) == 0
    # PERNN = PENN + the residual block's parameters
    n = {k: sum(p.numel() for p in v.parameters()) for k, v in m.items()}
    assert n["pernn"] - n["penn"] == sum(p.numel() for p in m["pernn"].residual.parameters())
