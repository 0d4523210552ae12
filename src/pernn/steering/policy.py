"""Steering policies for live driving: a trained network as a plain numpy function.

:func:`export` turns a :class:`~pernn.nn.pernn.PhysicsEncodedNet` (any steering variant: FCNN,
PINN, PENN, PERNN, with plain or skip layers, batch norm in eval mode) into a
:class:`NumpyNet`: the normalisers, every linear layer, batch norm as a per-feature affine map,
the activations, the heads' output transforms and the pure-pursuit physics, evaluated with
numpy in float32. It gives the torch model's outputs (a test checks it to 1e-5) at a fraction of
the per-tick cost (batch of one, ``benchmarks/steering_policy.py``), and the live evaluation then
needs no torch at all. Its matrix products run in numpy's own loops (:func:`matmul`), not in
BLAS: the OpenBLAS kernel depends on the processor and on ``OPENBLAS_CORETYPE``, and a different
kernel's last bits become different laps once a live episode has amplified them.
:meth:`NumpyNet.save` / :meth:`NumpyNet.load` keep it in one ``.npz``
(arrays plus a JSON spec, loaded without pickle).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pernn import io
from pernn.steering import columns as sc
from pernn.torcs.policies import Observation

F32 = np.float32
Array = NDArray[np.float32]
Op = tuple[Any, ...]  # ("linear", W, b) | ("affine", scale, shift) | ("act", name) | ("skip", ..)


def _act(name: str, x: Array) -> Array:
    return np.asarray(_act_any(name, x), dtype=F32)


def _act_any(name: str, x: Array) -> NDArray[Any]:
    if name == "relu":
        return np.maximum(x, F32(0.0))
    if name == "leaky_relu":
        return np.where(x > 0, x, x * F32(0.01))
    if name == "tanh":
        return np.tanh(x)
    if name == "elu":
        return np.where(x > 0, x, np.expm1(np.minimum(x, F32(0.0))))
    if name == "silu":
        return x / (F32(1.0) + np.exp(-x))
    if name == "gelu":
        erf = np.vectorize(math.erf, otypes=[np.float32])
        return (F32(0.5) * x * (F32(1.0) + erf(x / F32(math.sqrt(2.0))))).astype(F32)
    raise ValueError(f"activation {name!r} is not exported")


def matmul(x: Array, w: Array) -> Array:
    """``x @ w`` in numpy's own loops (``einsum``), not through BLAS: OpenBLAS picks its kernel
    per processor (``OPENBLAS_CORETYPE`` changes it), and a kernel with another summation order
    gives other last bits, which the live episodes amplify into other laps."""
    return np.einsum("...j,jk->...k", x, w)


def run_ops(ops: Sequence[Op], x: Array) -> Array:
    for op in ops:
        kind = op[0]
        if kind == "linear":
            x = matmul(x, op[1]) + op[2]
        elif kind == "affine":
            x = x * op[1] + op[2]
        elif kind == "act":
            x = _act(op[1], x)
        elif kind == "skip":  # ("skip", mode, W, b, norm_ops, act, proj_ops)
            _, mode, w, b, norm_ops, act, proj_ops = op
            h = matmul(x, w) + b
            a = _act(act, run_ops(norm_ops, h))
            x = (
                run_ops(proj_ops, np.concatenate([h, a], axis=-1))
                if mode == "concat"
                else (a + run_ops(proj_ops, x))
            )
        else:  # pragma: no cover - the exporter only emits the kinds above
            raise ValueError(f"unknown op {kind!r}")
    return x


@dataclass
class NumpyHead:
    names: tuple[str, ...]
    ops: list[Op]
    mean: Array
    std: Array
    transform: str

    def __call__(self, z: Array) -> Array:
        h = run_ops(self.ops, z)
        if self.transform == "none":
            return h
        v = self.mean + self.std * h
        if self.transform == "softplus":  # torch's softplus (threshold 20)
            v = np.where(v > 20.0, v, np.log1p(np.exp(np.minimum(v, F32(20.0)))))
        return np.asarray(v, dtype=F32)


@dataclass
class PurePursuitNp:
    wheelbase: float
    steer_lock: float
    sign: float
    saturation: str
    min_lookahead: float

    def __call__(self, theta: Array, lookahead: Array) -> Array:
        la = np.maximum(lookahead, F32(self.min_lookahead))
        cmd = self.sign * np.arctan(2.0 * self.wheelbase * np.sin(theta) / la) / self.steer_lock
        cmd = np.asarray(cmd, dtype=F32)
        if self.saturation == "clip":
            cmd = np.clip(cmd, F32(-1.0), F32(1.0))
        elif self.saturation == "tanh":
            cmd = np.tanh(cmd)
        return np.asarray(cmd, dtype=F32)


@dataclass
class NumpyNet:
    """A steering network in numpy: ``forward(x)`` on raw features (n, d) -> named outputs."""

    mean: Array
    std: Array
    encoder: list[Op]
    heads: list[NumpyHead]
    physics: PurePursuitNp | None
    residual: list[Op] | None
    residual_from: str
    direct: NumpyHead | None
    output: str = "steer"

    @property
    def n_inputs(self) -> int:
        return int(self.mean.size)

    def forward(self, x: NDArray[Any]) -> dict[str, Array]:
        x = (np.asarray(x, dtype=F32) - self.mean) / self.std
        z = run_ops(self.encoder, x)
        out: dict[str, Array] = {}
        for head in self.heads:
            v = head(z)
            for i, name in enumerate(head.names):
                out[name] = v[..., i : i + 1]
        if self.physics is not None:
            phys = self.physics(out["theta"], out["lookahead"])
            out["steer_physics"] = phys
            if self.direct is None:
                core = phys
                if self.residual is not None:
                    res = run_ops(self.residual, z if self.residual_from == "latent" else x)
                    out["residual"] = res
                    core = core + res
                out[self.output] = core
        if self.direct is not None:
            out[self.output] = self.direct(z)
        return out

    def steer(self, x: NDArray[Any]) -> float:
        """The steering command for one feature vector (batch of one), unclipped."""
        return float(self.forward(x)[self.output].reshape(-1)[0])

    # --- persistence ---------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        arrays: dict[str, NDArray[Any]] = {"mean": self.mean, "std": self.std}

        def pack(ops: Sequence[Op], prefix: str) -> list[Any]:
            spec: list[Any] = []
            for i, op in enumerate(ops):
                key = f"{prefix}{i}"
                if op[0] in ("linear", "affine"):
                    arrays[f"{key}_a"], arrays[f"{key}_b"] = op[1], op[2]
                    spec.append([op[0], key])
                elif op[0] == "act":
                    spec.append(["act", op[1]])
                else:
                    _, mode, w, b, norm_ops, act, proj_ops = op
                    arrays[f"{key}_a"], arrays[f"{key}_b"] = w, b
                    spec.append(
                        [
                            "skip",
                            key,
                            mode,
                            pack(norm_ops, f"{key}n"),
                            act,
                            pack(proj_ops, f"{key}p"),
                        ]
                    )
            return spec

        def head_spec(h: NumpyHead, key: str) -> dict[str, Any]:
            arrays[f"{key}_mean"], arrays[f"{key}_std"] = h.mean, h.std
            return {
                "names": list(h.names),
                "ops": pack(h.ops, f"{key}o"),
                "transform": h.transform,
                "key": key,
            }

        spec = {
            "format": "pernn-numpy-steering-v1",
            "output": self.output,
            "encoder": pack(self.encoder, "enc"),
            "heads": [head_spec(h, f"head{i}") for i, h in enumerate(self.heads)],
            "physics": None if self.physics is None else vars(self.physics),
            "residual": None if self.residual is None else pack(self.residual, "res"),
            "residual_from": self.residual_from,
            "direct": None if self.direct is None else head_spec(self.direct, "direct"),
        }
        arrays["spec"] = np.array(json.dumps(spec))
        path = Path(path)
        with io.atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]
        return path

    @classmethod
    def load(cls, path: str | Path) -> NumpyNet:
        with np.load(Path(path), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        spec = json.loads(str(arrays["spec"]))
        if spec.get("format") != "pernn-numpy-steering-v1":
            raise ValueError(f"{path}: not a numpy steering policy")

        def unpack(items: list[Any]) -> list[Op]:
            ops: list[Op] = []
            for item in items:
                if item[0] in ("linear", "affine"):
                    ops.append((item[0], arrays[f"{item[1]}_a"], arrays[f"{item[1]}_b"]))
                elif item[0] == "act":
                    ops.append(("act", item[1]))
                else:
                    _, key, mode, norm, act, proj = item
                    w, b = arrays[f"{key}_a"], arrays[f"{key}_b"]
                    ops.append(("skip", mode, w, b, unpack(norm), act, unpack(proj)))
            return ops

        def head(h: dict[str, Any] | None) -> NumpyHead | None:
            if h is None:
                return None
            key = h["key"]
            return NumpyHead(
                tuple(h["names"]),
                unpack(h["ops"]),
                arrays[f"{key}_mean"],
                arrays[f"{key}_std"],
                h["transform"],
            )

        heads = [head(h) for h in spec["heads"]]
        return cls(
            mean=arrays["mean"],
            std=arrays["std"],
            encoder=unpack(spec["encoder"]),
            heads=[h for h in heads if h is not None],
            physics=None if spec["physics"] is None else PurePursuitNp(**spec["physics"]),
            residual=None if spec["residual"] is None else unpack(spec["residual"]),
            residual_from=spec["residual_from"],
            direct=head(spec["direct"]),
            output=spec["output"],
        )


# --- export from torch ---------------------------------------------------------------------
def _np(t: Any) -> Array:
    return t.detach().cpu().numpy().astype(F32)


def _linear(m: Any) -> Op:
    return ("linear", _np(m.weight).T.copy(), _np(m.bias))


def _norm_ops(m: Any) -> list[Op]:
    from torch import nn

    if isinstance(m, nn.Identity):
        return []
    if isinstance(m, nn.BatchNorm1d):  # eval mode: y = (x - mu) / sqrt(var + eps) * g + b
        scale = _np(m.weight) / np.sqrt(_np(m.running_var) + F32(m.eps))
        return [("affine", scale.astype(F32), (_np(m.bias) - _np(m.running_mean) * scale))]
    raise TypeError(f"cannot export normalisation layer {type(m).__name__}")


def _act_name(m: Any) -> str:
    from torch import nn

    table = {nn.ReLU: "relu", nn.Tanh: "tanh", nn.ELU: "elu", nn.SiLU: "silu", nn.GELU: "gelu"}
    if isinstance(m, nn.LeakyReLU):
        if abs(m.negative_slope - 0.01) > 1e-12:
            raise TypeError("only LeakyReLU(0.01) is exported")
        return "leaky_relu"
    for cls, name in table.items():
        if isinstance(m, cls):
            return name
    raise TypeError(f"cannot export activation {type(m).__name__}")


def _mlp_ops(mlp: Any) -> list[Op]:
    from torch import nn

    from pernn.nn.blocks import PlainLayer, SkipLayer

    ops: list[Op] = []
    for layer in mlp:
        if isinstance(layer, nn.Linear):
            ops.append(_linear(layer))
        elif isinstance(layer, nn.Identity):
            continue
        elif isinstance(layer, PlainLayer):
            ops += [_linear(layer.linear), *_norm_ops(layer.norm), ("act", _act_name(layer.act))]
        elif isinstance(layer, SkipLayer):
            lin = _linear(layer.linear)
            proj = [] if isinstance(layer.proj, nn.Identity) else [_linear(layer.proj)]
            ops.append(
                (
                    "skip",
                    layer.mode,
                    lin[1],
                    lin[2],
                    _norm_ops(layer.norm),
                    _act_name(layer.act),
                    proj,
                )
            )
        else:
            raise TypeError(f"cannot export layer {type(layer).__name__}")
    return ops


def _head(h: Any) -> NumpyHead:
    if h.transform not in ("affine", "softplus", "none"):
        raise TypeError(f"cannot export a head with transform {h.transform!r}")
    return NumpyHead(tuple(h.names), _mlp_ops(h.block), _np(h.mean), _np(h.std), h.transform)


def export(model: Any) -> NumpyNet:
    """The numpy twin of a steering :class:`~pernn.nn.pernn.PhysicsEncodedNet`."""
    from pernn.nn.physics import PurePursuit

    if model.integrator is not None:
        raise TypeError("steering networks have no integrator; cannot export this model")
    keys = list(model.normalizers.keys())
    if keys != ["x"]:
        raise TypeError(f"expected one input 'x', got {keys}")
    norm = model.normalizers["x"]
    physics = None
    if model.physics is not None:
        p = model.physics
        if not isinstance(p, PurePursuit):
            raise TypeError(f"cannot export physics {type(p).__name__}")
        physics = PurePursuitNp(
            float(p.wheelbase),
            float(p.steer_lock),
            float(p.sign),
            p.saturation,
            float(p.min_lookahead),
        )
    residual = None if model.residual is None else _mlp_ops(model.residual)
    net = NumpyNet(
        mean=_np(norm.mean),
        std=_np(norm.std),
        encoder=_mlp_ops(model.encoder),
        heads=[_head(h) for h in model.heads.values()],
        physics=physics,  # with a direct head (PINN) it is only computed, not the prediction
        residual=residual,
        residual_from=model.residual_from,
        direct=None if model.direct is None else _head(model.direct),
        output=model.output,
    )
    return net


# --- a live policy ---------------------------------------------------------------------------
class NetSteer:
    """``obs -> steering command`` for :class:`pernn.steering.control.Driver`: gathers the
    configured features from the observation's SCR row and runs the numpy network. Keeps the
    intermediate variables of the last tick (theta, lookahead) for the traces."""

    def __init__(self, net: NumpyNet, features: Sequence[str]) -> None:
        if len(features) != net.n_inputs:
            raise ValueError(f"the network takes {net.n_inputs} inputs, got {len(features)}")
        self.net = net
        self.idx = np.asarray([sc.INDEX[f] for f in features], dtype=np.intp)
        self.last: dict[str, float] = {}

    def __call__(self, obs: Observation) -> float:
        out = self.net.forward(obs.array[self.idx].reshape(1, -1))  # (1, d): BLAS's gemm path
        self.last = {k: float(v.reshape(-1)[0]) for k, v in out.items()}
        return self.last[self.net.output]


class TorchSteer:
    """The same with the torch model in inference mode (for the benchmark and checks)."""

    def __init__(self, model: Any, features: Sequence[str]) -> None:
        import torch

        self.torch = torch
        self.model = model.eval()
        self.idx = np.asarray([sc.INDEX[f] for f in features], dtype=np.intp)
        self.last: dict[str, float] = {}

    def __call__(self, obs: Observation) -> float:
        torch = self.torch
        with torch.inference_mode():
            x = torch.from_numpy(obs.array[self.idx].astype(np.float32)).reshape(1, -1)
            out = self.model({"x": x})
        self.last = {k: float(v.reshape(-1)[0]) for k, v in out.items()}
        return self.last[self.model.output]
