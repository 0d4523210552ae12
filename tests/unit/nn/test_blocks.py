import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from pernn.nn.blocks import MLP, MLPConfig, SkipLayer, count_parameters


@settings(max_examples=40, deadline=None)
@given(
    batch=st.integers(2, 7),
    d_in=st.integers(1, 9),
    hidden=st.lists(st.integers(1, 12), min_size=0, max_size=3),
    out=st.one_of(st.none(), st.integers(1, 4)),
    layer=st.sampled_from(["skip", "plain"]),
    mode=st.sampled_from(["concat", "add"]),
    norm=st.booleans(),
)
def test_mlp_shapes_for_every_layer_type(batch, d_in, hidden, out, layer, mode, norm):
    cfg = MLPConfig(hidden=tuple(hidden), layer=layer, skip_mode=mode, norm=norm)
    mlp = MLP(d_in, cfg, out_dim=out)
    y = mlp(torch.randn(batch, d_in))
    expected = out if out is not None else (hidden[-1] if hidden else d_in)
    assert y.shape == (batch, expected) == (batch, mlp.out_features)
    if any(True for _ in mlp.parameters()):
        y.sum().backward()


def test_skip_layer_concatenates_linear_and_activated_paths():
    layer = SkipLayer(3, 4, activation="relu", norm=False, mode="concat")
    x = torch.randn(5, 3)
    h = layer.linear(x)
    expected = layer.proj(torch.cat([h, torch.relu(h)], dim=-1))
    torch.testing.assert_close(layer(x), expected)
    # parameters: W (3x4 + 4) and the projection (8x4 + 4)
    assert count_parameters(layer) == 16 + 36


def test_skip_layer_add_mode_is_the_authors_residual_block():
    layer = SkipLayer(3, 4, activation="relu", norm=False, mode="add")
    x = torch.randn(5, 3)
    torch.testing.assert_close(layer(x), torch.relu(layer.linear(x)) + layer.proj(x))


@pytest.mark.parametrize(
    ("hidden", "out", "expected"),
    [
        ((64, 32, 16, 8), 1, 6_977),  # the authors' FCNN-small (65-64-32-16-8-1)
        ((64, 32, 16, 8, 4), 1, 7_009),  # the paper's listed [64, 32, 16, 8, 4, 1]
        ((1024, 512, 256, 128, 64, 32, 16, 8), 1, 767_617),  # FCNN-large
        ((32, 16, 8, 4), 1, 2_817),  # PERNN's steering residual block on the 65 inputs
    ],
)
def test_plain_mlp_parameter_counts_match_the_steering_paper(hidden, out, expected):
    mlp = MLP(65, MLPConfig(hidden=hidden, layer="plain", norm=False, activation="relu"), out)
    assert count_parameters(mlp) == expected


def test_invalid_activation_is_rejected():
    with pytest.raises(ValueError, match="unknown activation 'swishy'"):
        MLPConfig(activation="swishy")
