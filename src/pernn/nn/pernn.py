"""One composition for every physics-encoded variant: learning -> physics (+ residual).

:class:`PhysicsEncodedNet` reads a dict of raw (physical-unit) tensors and returns a dict of
named outputs:

- each learning-block variable (``e0``, ``rb``, ``dta_dt``; ``theta``, ``lookahead``) in
  physical units;
- ``<physics.output>`` (``dnee_dt``, ``steer_physics``): the physics block's result;
- ``residual`` (when the model has a residual block) and ``core`` = physics + residual;
- ``<output>`` (``nee_next``, ``steer``): the final prediction.

The ablations are configurations of this one class (see :mod:`pernn.nn.registry`):

========================  ==========  =================  ==========  ====================
variant                   layers      physics            residual    prediction
========================  ==========  =================  ==========  ====================
PERNN                     skip        in forward         yes         integrate(physics+res)
PERNN-NoSkip              plain       in forward         yes         integrate(physics+res)
PENN / PENN-NoSkip        skip/plain  in forward         no          integrate(physics)
PINN                      any         loss only          no          direct head
FCNN                      any         none               no          direct head
========================  ==========  =================  ==========  ====================

With ``physics_mode="loss_only"`` (PINN) the physics result is still computed from the
learning block's variables and exposed as ``<output>_physics`` (e.g. the NEE one step later
implied by the ODE), so a loss term can tie the direct prediction to it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

import torch
from torch import Tensor, nn

from pernn.nn.blocks import MLP
from pernn.nn.physics import PhysicsBlock

Transform = Literal["affine", "softplus", "none", "relative"]
# a relative head's factor stays within exp(+-2) = 0.14 ... 7.4 (smoothly: b tanh(h / b)), so
# a driver outside the training range cannot scale a physical parameter without bound
RELATIVE_MAX_LOG_FACTOR = 2.0


class Normalizer(nn.Module):
    """``(x - mean) / std`` with the training statistics stored as buffers, so a saved model
    takes raw physical inputs and can never be fed a different scaling."""

    mean: Tensor
    std: Tensor

    def __init__(self, mean: Sequence[float], std: Sequence[float]) -> None:
        super().__init__()
        std_t = torch.as_tensor(std, dtype=torch.float32)
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.where(std_t > 0, std_t, torch.ones_like(std_t)))

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean) / self.std


class Head(nn.Module):
    """A small MLP from the latent features to named scalar variables in physical units.

    ``affine``: ``v = mean + std * h``; ``softplus``: ``v = softplus(mean + std * h)``, which is
    positive and equal to the affine map away from zero (positivity of E0 and rb);
    ``none``: ``v = h``; ``relative``: ``v = prior * exp(2 tanh(h / 2))`` with ``prior`` a
    value the batch brings (``priors``: one declared context key per output, e.g. a parameter
    estimated outside a gap), so the head corrects a physical estimate by a bounded factor and,
    with its output layer zeroed at construction, starts exactly at the prior. ``mean``/``std``
    are the training labels' statistics (buffers), so the network works in standardised units
    while its outputs are physical."""

    mean: Tensor
    std: Tensor

    def __init__(
        self,
        block: MLP,
        names: Sequence[str],
        mean: Sequence[float],
        std: Sequence[float],
        transform: Transform = "affine",
        priors: Sequence[str] = (),
    ) -> None:
        super().__init__()
        if block.out_features != len(names):
            raise ValueError(f"head block has {block.out_features} outputs for {list(names)}")
        if (transform == "relative") != bool(priors) or (priors and len(priors) != len(names)):
            raise ValueError(
                f"head {list(names)}: transform {transform!r} with priors {list(priors)}; a "
                "relative head needs one prior per output, other transforms none"
            )
        self.block = block
        self.names = tuple(names)
        self.transform = transform
        self.priors = tuple(priors)
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))
        if transform == "relative":
            last = [m for m in block.modules() if isinstance(m, nn.Linear)][-1]
            with torch.no_grad():
                last.weight.zero_()
                last.bias.zero_()

    def forward(self, z: Tensor, batch: Mapping[str, Tensor] | None = None) -> dict[str, Tensor]:
        h = self.block(z)
        if self.transform == "relative":
            if batch is None:
                raise ValueError(f"head {list(self.names)} is relative: it needs the batch")
            prior = torch.cat([batch[k].reshape(-1, 1) for k in self.priors], dim=-1)
            b = RELATIVE_MAX_LOG_FACTOR
            v = prior * torch.exp(b * torch.tanh(h / b))
        elif self.transform == "none":
            v = h
        else:
            v = self.mean + self.std * h
            if self.transform == "softplus":
                v = nn.functional.softplus(v)
        return {name: v[:, i : i + 1] for i, name in enumerate(self.names)}


class EulerStep(nn.Module):
    """``y_next = state + dt * tendency`` (explicit Euler over one step of ``dt``)."""

    dt: Tensor

    def __init__(self, state_key: str, dt: float) -> None:
        super().__init__()
        self.state_key = state_key
        self.register_buffer("dt", torch.tensor(float(dt)))

    def forward(self, tendency: Tensor, env: Mapping[str, Tensor]) -> Tensor:
        return env[self.state_key] + self.dt * tendency


class PhysicsEncodedNet(nn.Module):
    """learning block (normalisers -> encoder -> heads) -> physics block (+ residual)."""

    def __init__(
        self,
        *,
        normalizers: nn.ModuleDict,
        encoder: nn.Module,
        heads: nn.ModuleDict,
        output: str,
        physics: PhysicsBlock | None = None,
        physics_mode: Literal["forward", "loss_only"] = "forward",
        residual: nn.Module | None = None,
        residual_from: Literal["latent", "input"] = "latent",
        integrator: EulerStep | None = None,
        direct: Head | None = None,
        context: Sequence[str] = (),
    ) -> None:
        super().__init__()
        if physics is None and direct is None:
            raise ValueError("a model needs a physics block or a direct prediction head")
        if physics is None:
            physics_mode = "loss_only"  # nothing to predict through: the direct head predicts
        if physics_mode == "forward" and direct is not None:
            raise ValueError(
                "physics_mode='forward' predicts through physics: drop the direct head"
            )
        if physics_mode == "loss_only" and direct is None:
            raise ValueError("physics_mode='loss_only' (PINN) and FCNN need a direct head")
        if residual is not None and physics_mode != "forward":
            raise ValueError(
                "a residual block adds to the physics path: needs physics_mode=forward"
            )
        self.normalizers = normalizers
        self.encoder = encoder
        self.heads = heads
        self.physics = physics
        self.physics_mode = physics_mode
        self.residual = residual
        self.residual_from = residual_from
        self.integrator = integrator
        self.direct = direct
        self.output = output
        self.context = tuple(context)

    @property
    def input_keys(self) -> tuple[str, ...]:
        return tuple(self.normalizers.keys())

    def encode_inputs(self, batch: Mapping[str, Tensor]) -> Tensor:
        return torch.cat([norm(batch[key]) for key, norm in self.normalizers.items()], dim=-1)

    def _finish(self, core: Tensor, env: Mapping[str, Tensor]) -> Tensor:
        return self.integrator(core, env) if self.integrator is not None else core

    def forward(self, batch: Mapping[str, Tensor]) -> dict[str, Tensor]:
        x = self.encode_inputs(batch)
        z = self.encoder(x)
        out: dict[str, Tensor] = {}
        for head in self.heads.values():
            out.update(head(z, batch))
        if self.physics is not None:
            # the physics reads only declared context (e.g. temperature) and the model's own
            # outputs: never a target that happens to share a name with a variable
            env = {**{k: batch[k] for k in self.context}, **out}
            phys = self.physics(env)
            out[self.physics.output] = phys
            if self.physics_mode == "forward":
                core = phys
                if self.residual is not None:
                    res = self.residual(z if self.residual_from == "latent" else x)
                    out["residual"] = res
                    core = core + res
                out["core"] = core
                out[self.output] = self._finish(core, batch)
            else:
                out[f"{self.output}_physics"] = self._finish(phys, batch)
        if self.direct is not None:
            out.update(self.direct(z))
        return out

    @property
    def flags(self) -> dict[str, str]:
        """Ablation flags, for run tags and tables."""
        return {
            "physics": "none" if self.physics is None else type(self.physics).__name__,
            "physics_mode": self.physics_mode if self.physics is not None else "none",
            "residual": "yes" if self.residual is not None else "no",
        }
