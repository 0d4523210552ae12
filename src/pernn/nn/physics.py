"""Physics blocks: differentiable, parameter-free ``nn.Module``s; constants are buffers.

A physics block reads named tensors from an environment (the batch plus the learning block's
named outputs) and returns one tensor. It declares which names it reads (``inputs``), so the
composition in :mod:`pernn.nn.pernn` stays generic. To add a new physics:

1. write a small subclass of :class:`PhysicsBlock` with ``inputs``, ``output`` and ``forward``;
2. register a builder in :data:`PHYSICS` (``name -> callable(**params) -> PhysicsBlock``);
3. add an entry under ``physics:`` in params.yaml and name it in a model's ``physics:`` key.

``docs/framework.md`` walks through an example.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from pernn.schema import LLOYD_TAYLOR_T0_K, LLOYD_TAYLOR_TREF_K, ZERO_CELSIUS_K


class PhysicsBlock(nn.Module):
    """Base class. ``inputs`` names the tensors read from the environment; ``output`` names the
    result. Subclasses must not own trainable parameters."""

    inputs: ClassVar[tuple[str, ...]] = ()
    output: ClassVar[str] = "physics"

    def forward(self, env: Mapping[str, Tensor]) -> Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def gather(self, env: Mapping[str, Tensor]) -> list[Tensor]:
        missing = [k for k in self.inputs if k not in env]
        if missing:
            raise KeyError(
                f"{type(self).__name__} needs {list(self.inputs)}; missing {missing} "
                f"(available: {sorted(env)})"
            )
        return [env[k] for k in self.inputs]


class LloydTaylorTendency(PhysicsBlock):
    """Tendency of night-time NEE (= ecosystem respiration) from the Lloyd-Taylor model.

    ``Reco(T) = rb * exp(E0 * (1/(Tref - T0) - 1/(T - T0)))`` (Lloyd & Taylor 1994), so by the
    chain rule ``dNEE/dt = dReco/dT * dT/dt = E0 / (T - T0)^2 * Reco(T) * dT/dt``.

    Units: temperatures in kelvin (``ta_k``), E0 in K, rb in µmol m-2 s-1, ``dta_dt`` in K per
    hour, result in µmol m-2 s-1 per hour. Defaults are REddyProc's: Tref = 15 °C, T0 = -46.02 °C.
    ``authors_compat=True`` gives the authors' code instead (Tref = 10 °C, T0 = +46.02 °C: a sign
    error, singular at 46 °C), for reproduction only.
    """

    inputs = ("e0", "rb", "ta_k", "dta_dt")
    output = "dnee_dt"
    t_ref: Tensor
    t0: Tensor

    def __init__(
        self,
        t_ref_k: float = LLOYD_TAYLOR_TREF_K,
        t0_k: float = LLOYD_TAYLOR_T0_K,
        authors_compat: bool = False,
    ) -> None:
        super().__init__()
        if authors_compat:
            t_ref_k, t0_k = ZERO_CELSIUS_K + 10.0, ZERO_CELSIUS_K + 46.02
        self.register_buffer("t_ref", torch.tensor(float(t_ref_k), dtype=torch.float64))
        self.register_buffer("t0", torch.tensor(float(t0_k), dtype=torch.float64))

    def reco(self, e0: Tensor, rb: Tensor, t_k: Tensor) -> Tensor:
        """Respiration at temperature ``t_k`` (the ODE's integral; used to anchor gap-filling)."""
        return rb * torch.exp(e0 * (1.0 / (self.t_ref - self.t0) - 1.0 / (t_k - self.t0)))

    def forward(self, env: Mapping[str, Tensor]) -> Tensor:
        e0, rb, t_k, dt_dt = self.gather(env)
        return e0 / (t_k - self.t0) ** 2 * self.reco(e0, rb, t_k) * dt_dt


class PurePursuit(PhysicsBlock):
    """Pure-pursuit steering: ``delta = atan(2 L sin(theta) / l)``, as a normalised command.

    ``theta`` (rad) is the heading of the look-ahead point relative to the car, ``lookahead`` (m)
    its distance, ``L`` the wheelbase. TORCS range finders are positive clockwise (to the right)
    while a positive steering command turns left, hence ``sign=-1``. The angle is divided by the
    steer lock (0.366519 rad = 21°) to give TORCS's command in [-1, 1]; ``saturation`` bounds it:
    ``clip`` (hard, zero gradient outside), ``tanh`` (smooth) or ``none``.
    """

    inputs = ("theta", "lookahead")
    output = "steer_physics"
    wheelbase: Tensor
    steer_lock: Tensor
    sign: Tensor
    min_lookahead: Tensor

    def __init__(
        self,
        wheelbase_m: float,
        steer_lock_rad: float = 0.366519,
        sign: float = -1.0,
        saturation: str = "clip",
        min_lookahead_m: float = 1e-3,
    ) -> None:
        super().__init__()
        if saturation not in ("clip", "tanh", "none"):
            raise ValueError(f"saturation must be clip, tanh or none, got {saturation!r}")
        self.saturation = saturation
        self.register_buffer("wheelbase", torch.tensor(float(wheelbase_m), dtype=torch.float64))
        self.register_buffer(
            "steer_lock", torch.tensor(float(steer_lock_rad), dtype=torch.float64)
        )
        self.register_buffer("sign", torch.tensor(float(sign), dtype=torch.float64))
        self.register_buffer(
            "min_lookahead", torch.tensor(float(min_lookahead_m), dtype=torch.float64)
        )

    def angle(self, theta: Tensor, lookahead: Tensor) -> Tensor:
        """Front-wheel angle in radians (sign convention of the steering command)."""
        lookahead = torch.clamp(lookahead, min=float(self.min_lookahead))
        return self.sign * torch.atan(2.0 * self.wheelbase * torch.sin(theta) / lookahead)

    def forward(self, env: Mapping[str, Tensor]) -> Tensor:
        theta, lookahead = self.gather(env)
        cmd = self.angle(theta, lookahead) / self.steer_lock
        if self.saturation == "clip":
            return torch.clamp(cmd, -1.0, 1.0)
        if self.saturation == "tanh":
            return torch.tanh(cmd)
        return cmd


class LasslopNEE(PhysicsBlock):
    """Day and night NEE from the light response of Lasslop et al. (2010) plus Lloyd-Taylor
    respiration, the model REddyProc's daytime partitioning fits per window::

        NEE  = Reco - GPP
        GPP  = alpha * beta * Rg / (alpha * Rg + beta)
        beta = beta0 * exp(-k * max(VPD - VPD0, 0))
        Reco = rb * exp(E0 * (1/(Tref - T0) - 1/(T - T0)))

    The learning block predicts the human-readable parameters (``alpha`` in µmol m-2 s-1 per
    W m-2, ``beta0`` in µmol m-2 s-1, ``k`` per hPa, ``rb`` in µmol m-2 s-1 at Tref, ``e0`` in
    K); the block reads global radiation ``rg`` (W m-2; negative night-time sensor offsets count
    as 0), ``vpd`` (hPa) and the air temperature in kelvin ``ta_k``, and returns NEE in
    µmol m-2 s-1 (as ``nee_physics``; with a residual block the model's NEE is that plus the
    residual). A missing VPD (NaN) means no VPD limitation, as REddyProc's refit without the
    VPD effect. Defaults as REddyProc: VPD0 = 10 hPa, Tref = 15 °C, T0 = -46.02 °C.
    """

    inputs = ("alpha", "beta0", "k", "rb", "e0", "rg", "vpd", "ta_k")
    output = "nee_physics"
    vpd0: Tensor
    t_ref: Tensor
    t0: Tensor

    def __init__(
        self,
        vpd0_hpa: float = 10.0,
        t_ref_k: float = LLOYD_TAYLOR_TREF_K,
        t0_k: float = LLOYD_TAYLOR_T0_K,
    ) -> None:
        super().__init__()
        self.register_buffer("vpd0", torch.tensor(float(vpd0_hpa), dtype=torch.float64))
        self.register_buffer("t_ref", torch.tensor(float(t_ref_k), dtype=torch.float64))
        self.register_buffer("t0", torch.tensor(float(t0_k), dtype=torch.float64))

    def gpp(self, alpha: Tensor, beta0: Tensor, k: Tensor, rg: Tensor, vpd: Tensor) -> Tensor:
        """Gross primary production (µmol m-2 s-1, positive); 0 where ``rg <= 0``."""
        excess = torch.nan_to_num(torch.clamp(vpd - self.vpd0, min=0.0), nan=0.0)
        beta = beta0 * torch.exp(-k * excess)
        rg = torch.clamp(rg, min=0.0)
        light = alpha * rg
        # alpha * Rg + beta > 0 for positive parameters; the floor only keeps 0/0 out at night
        return light * beta / torch.clamp(light + beta, min=torch.finfo(beta.dtype).tiny)

    def reco(self, rb: Tensor, e0: Tensor, t_k: Tensor) -> Tensor:
        """Ecosystem respiration (µmol m-2 s-1) at temperature ``t_k`` (kelvin)."""
        return rb * torch.exp(e0 * (1.0 / (self.t_ref - self.t0) - 1.0 / (t_k - self.t0)))

    def forward(self, env: Mapping[str, Tensor]) -> Tensor:
        alpha, beta0, k, rb, e0, rg, vpd, t_k = self.gather(env)
        return self.reco(rb, e0, t_k) - self.gpp(alpha, beta0, k, rg, vpd)


PHYSICS: dict[str, Callable[..., PhysicsBlock]] = {
    "lloyd_taylor": LloydTaylorTendency,
    "lasslop": LasslopNEE,
    "pure_pursuit": PurePursuit,
}


def build_physics(kind: str, params: Mapping[str, Any]) -> PhysicsBlock:
    """Build a registered physics block from its params.yaml entry."""
    if kind not in PHYSICS:
        raise KeyError(f"unknown physics block {kind!r}; registered: {sorted(PHYSICS)}")
    block = PHYSICS[kind](**params)
    if any(True for _ in block.parameters()):
        raise TypeError(f"physics block {kind!r} must be parameter-free (constants as buffers)")
    return block


def steer_lock_deg_to_rad(deg: float) -> float:
    return deg * math.pi / 180.0
