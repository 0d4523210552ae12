"""Build any configured model from params.yaml: ablations are entries, never copied classes.

A case study describes its data with a :class:`ProblemSpec` (encoder inputs with their training
statistics, the named variables with theirs, the prediction's name and the integrator). A model
entry (:class:`NeuralModelConfig`) says which blocks to use. :func:`build_model` assembles the
:class:`~pernn.nn.pernn.PhysicsEncodedNet`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from torch import nn

from pernn.nn.blocks import MLP, MLPConfig, count_parameters
from pernn.nn.pernn import EulerStep, Head, Normalizer, PhysicsEncodedNet, Transform
from pernn.nn.physics import build_physics


@dataclass(frozen=True)
class Stats:
    """Training statistics of one named quantity (per column for multi-column inputs)."""

    mean: tuple[float, ...]
    std: tuple[float, ...]

    @property
    def dim(self) -> int:
        return len(self.mean)


@dataclass(frozen=True)
class IntegratorSpec:
    state: str  # batch key of the current state (e.g. "nee_t")
    dt: float  # one step, in the time unit of the physics tendency (hours for NEE)


@dataclass(frozen=True)
class ProblemSpec:
    """What a case study's data look like to a model."""

    inputs: dict[str, Stats]  # encoder inputs, in order: batch key -> per-column stats
    variables: dict[str, Stats]  # every named scalar (heads, targets) -> stats (1 column)
    output: str  # the prediction's name, e.g. "nee_next"
    integrator: IntegratorSpec | None = None
    context: tuple[str, ...] = ()  # raw batch keys the physics block may read (e.g. "ta_k")


@dataclass(frozen=True)
class HeadConfig:
    """A head: a small MLP from the latent features to one or more named variables."""

    outputs: tuple[str, ...]
    block: MLPConfig = field(default_factory=MLPConfig)
    transform: Transform = "affine"
    # transform relative: output -> the context key of its prior (v = prior * exp(h))
    priors: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ResidualConfig:
    block: MLPConfig
    source: Literal["latent", "input"] = "latent"  # branch from the learning block's features


@dataclass(frozen=True)
class NeuralModelConfig:
    """One neural model variant (PERNN, PENN, PINN, FCNN and their NoSkip forms)."""

    encoder: MLPConfig
    heads: dict[str, HeadConfig] = field(default_factory=dict)
    physics: str | None = None  # key into the params ``physics:`` section
    physics_mode: Literal["forward", "loss_only"] = "forward"
    residual: ResidualConfig | None = None
    direct: HeadConfig | None = None  # direct prediction head (PINN, FCNN)


def build_model(
    cfg: NeuralModelConfig,
    problem: ProblemSpec,
    physics_params: Mapping[str, Mapping[str, Any]] | None = None,
) -> PhysicsEncodedNet:
    """Assemble the network for ``cfg`` on ``problem``.

    ``physics_params`` is the params ``physics:`` section: ``{name: {kind: ..., **kwargs}}``
    (``kind`` defaults to the name)."""
    normalizers = nn.ModuleDict(
        {key: Normalizer(s.mean, s.std) for key, s in problem.inputs.items()}
    )
    in_dim = sum(s.dim for s in problem.inputs.values())
    encoder = MLP(in_dim, cfg.encoder)
    latent = encoder.out_features

    def head(hc: HeadConfig) -> Head:
        missing = [n for n in hc.outputs if n not in problem.variables]
        if missing:
            raise KeyError(f"no statistics for head outputs {missing}; have {problem.variables}")
        stats = [problem.variables[n] for n in hc.outputs]
        if hc.transform == "relative" or hc.priors:
            unset = [n for n in hc.outputs if n not in hc.priors]
            undeclared = [k for k in hc.priors.values() if k not in problem.context]
            if hc.transform != "relative" or unset or undeclared:
                raise ValueError(
                    f"head {list(hc.outputs)}: transform {hc.transform!r}, priors "
                    f"{hc.priors}: a relative head needs a prior for every output "
                    f"(missing {unset}), each a declared context key (not in "
                    f"{list(problem.context)}: {undeclared})"
                )
        return Head(
            MLP(latent, hc.block, out_dim=len(hc.outputs)),
            hc.outputs,
            mean=[s.mean[0] for s in stats],
            std=[s.std[0] for s in stats],
            transform=hc.transform,
            priors=[hc.priors[n] for n in hc.outputs] if hc.priors else (),
        )

    heads = nn.ModuleDict({name: head(hc) for name, hc in cfg.heads.items()})
    physics = None
    if cfg.physics is not None:
        entries = dict(physics_params or {})
        if cfg.physics not in entries:
            raise KeyError(f"model uses physics {cfg.physics!r}; params physics: has {entries}")
        entry = dict(entries[cfg.physics])
        physics = build_physics(str(entry.pop("kind", cfg.physics)), entry)
    residual = None
    if cfg.residual is not None:
        res_in = latent if cfg.residual.source == "latent" else in_dim
        residual = MLP(res_in, cfg.residual.block, out_dim=1)
    direct = None
    if cfg.direct is not None:
        if cfg.direct.outputs not in ((), (problem.output,)):
            raise ValueError(f"the direct head predicts {problem.output!r} only")
        out_stats = problem.variables[problem.output]
        direct = Head(
            MLP(latent, cfg.direct.block, out_dim=1),
            (problem.output,),
            mean=out_stats.mean,
            std=out_stats.std,
            transform=cfg.direct.transform,
        )
    integrator = None
    if problem.integrator is not None:
        integrator = EulerStep(problem.integrator.state, problem.integrator.dt)
    return PhysicsEncodedNet(
        normalizers=normalizers,
        encoder=encoder,
        heads=heads,
        output=problem.output,
        physics=physics,
        physics_mode=cfg.physics_mode,
        residual=residual,
        residual_from=cfg.residual.source if cfg.residual else "latent",
        integrator=integrator,
        direct=direct,
        context=problem.context,
    )


def parameter_table(model: nn.Module) -> dict[str, int]:
    """Parameter count per top-level block and in total (for logs and reports)."""
    table = {name: count_parameters(child) for name, child in model.named_children()}
    table["total"] = count_parameters(model)
    return {k: v for k, v in table.items() if v or k == "total"}
