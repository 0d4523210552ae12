"""Learning blocks: one MLP builder with the paper's two layer types.

- ``skip``: the paper's skip-connection layer. A linear layer's output ``h`` is concatenated with
  ``act(BN(h))`` and projected back to the layer width by a second linear layer:
  ``y = W_p [h ; act(BN(h))] + b_p``. With ``skip_mode="add"`` it is instead the authors' code
  (``climate/models``: ``y = act(BN(W x)) + P x``, ``P`` a projection when widths differ).
- ``plain``: the conventional layer ``y = act(W x)`` (optionally with batch norm before the
  activation). The paper's "NoSkip" ablations use it.

An :class:`MLP` stacks hidden layers of one type and, when ``out_dim`` is given, ends in a linear
output layer (no activation). Without ``out_dim`` its output is the last hidden layer's features:
that is how encoders (learning-block trunks) are built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

ACTIVATIONS: dict[str, Callable[[], nn.Module]] = {
    "relu": nn.ReLU,
    "leaky_relu": lambda: nn.LeakyReLU(0.01),
    "tanh": nn.Tanh,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "elu": nn.ELU,
}


@dataclass(frozen=True)
class MLPConfig:
    """One block's architecture, as written in params.yaml."""

    hidden: tuple[int, ...] = ()
    layer: Literal["skip", "plain"] = "skip"
    skip_mode: Literal["concat", "add"] = "concat"
    norm: bool = True  # batch norm (the skip layer's BN; optional for plain layers)
    activation: str = "leaky_relu"
    dropout: float = 0.0
    init: Literal["default", "xavier", "he"] = "default"

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"unknown activation {self.activation!r}; expected one of {sorted(ACTIVATIONS)}"
            )
        if any(w <= 0 for w in self.hidden):
            raise ValueError(f"hidden widths must be positive, got {self.hidden}")


class SkipLayer(nn.Module):
    """The paper's skip-connection layer (see module docstring)."""

    def __init__(
        self,
        d_in: int,
        d_out: int,
        activation: str = "leaky_relu",
        norm: bool = True,
        mode: Literal["concat", "add"] = "concat",
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.mode = mode
        self.linear = nn.Linear(d_in, d_out)
        self.norm: nn.Module = nn.BatchNorm1d(d_out) if norm else nn.Identity()
        self.act = ACTIVATIONS[activation]()
        self.drop: nn.Module = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        self.proj: nn.Module
        if mode == "concat":
            self.proj = nn.Linear(2 * d_out, d_out)
        else:
            self.proj = nn.Linear(d_in, d_out) if d_in != d_out else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        h = self.linear(x)
        a = self.drop(self.act(self.norm(h)))
        if self.mode == "concat":
            out: Tensor = self.proj(torch.cat([h, a], dim=-1))
            return out
        return a + self.proj(x)


class PlainLayer(nn.Module):
    """Conventional layer: ``act(BN?(W x))``."""

    def __init__(
        self,
        d_in: int,
        d_out: int,
        activation: str = "leaky_relu",
        norm: bool = False,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.linear = nn.Linear(d_in, d_out)
        self.norm: nn.Module = nn.BatchNorm1d(d_out) if norm else nn.Identity()
        self.act = ACTIVATIONS[activation]()
        self.drop: nn.Module = nn.Dropout(dropout) if dropout > 0 else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.drop(self.act(self.norm(self.linear(x))))
        return out


class MLP(nn.Sequential):
    """Hidden layers of one type, then an optional linear output layer.

    >>> MLP(4, MLPConfig(hidden=(8, 8)), out_dim=1)(torch.zeros(3, 4)).shape
    torch.Size([3, 1])
    >>> MLP(4, MLPConfig(hidden=(8, 6))).out_features
    6
    """

    def __init__(self, in_dim: int, cfg: MLPConfig, out_dim: int | None = None) -> None:
        layers: list[nn.Module] = []
        d = in_dim
        for width in cfg.hidden:
            if cfg.layer == "skip":
                layers.append(
                    SkipLayer(d, width, cfg.activation, cfg.norm, cfg.skip_mode, cfg.dropout)
                )
            else:
                layers.append(PlainLayer(d, width, cfg.activation, cfg.norm, cfg.dropout))
            d = width
        if out_dim is not None:
            layers.append(nn.Linear(d, out_dim))
            d = out_dim
        if not layers:
            layers.append(nn.Identity())
        super().__init__(*layers)
        self.in_features = in_dim
        self.out_features = d
        _initialise(self, cfg.init, cfg.activation)


def _initialise(module: nn.Module, scheme: str, activation: str) -> None:
    if scheme == "default":
        return
    for m in module.modules():
        if isinstance(m, nn.Linear):
            if scheme == "xavier":
                nn.init.xavier_uniform_(m.weight)
            else:
                if activation == "leaky_relu":
                    nn.init.kaiming_normal_(m.weight, a=0.01, nonlinearity="leaky_relu")
                else:
                    nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            nn.init.zeros_(m.bias)


def count_parameters(module: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameters (buffers such as normaliser statistics are not counted)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)
