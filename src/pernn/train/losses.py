"""Named, weighted, scaled loss terms.

A term compares a model output (``pred``) with a target: a batch tensor (``target: nee_next``) or
another model output (``target: "out:nee_next_physics"``, e.g. the PINN's physics-consistency
term). Rows where the target is not finite, or where an optional ``mask`` batch column is 0, do
not count. Each term is divided by a scale before the error: by default the target's training
standard deviation (``scale: standard``) so that no term swamps the others because of its unit
(the authors' E0 term in K² was > 99 % of their objective); ``scale: raw`` is the paper's sum of
raw-unit errors; a number is a fixed scale.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

OUTPUT_PREFIX = "out:"


@dataclass(frozen=True)
class LossTermConfig:
    """One loss term as written in params.yaml (a bare number is shorthand for its weight)."""

    weight: float = 1.0
    pred: str | None = None  # model output; default: the term's name
    target: str | None = None  # batch key or "out:<model output>"; default: the term's name
    kind: Literal["mse", "mae", "huber"] = "mse"
    scale: Literal["standard", "raw"] | float = "standard"
    mask: str | None = None  # batch key of a 0/1 row mask (e.g. empty-road rows)


@dataclass(frozen=True)
class LossTerm:
    name: str
    pred: str
    target: str
    weight: float
    kind: str
    scale: float
    mask: str | None
    dense: bool = False  # target known to be finite everywhere and no mask: skip the masking

    def residual(
        self, out: Mapping[str, Tensor], batch: Mapping[str, Tensor]
    ) -> tuple[Tensor, Tensor]:
        """Scaled residuals and the 0/1 weight of each row."""
        pred = out[self.pred]
        if self.target.startswith(OUTPUT_PREFIX):
            target = out[self.target[len(OUTPUT_PREFIX) :]]
        else:
            target = batch[self.target]
        if target.shape != pred.shape:
            target = target.reshape(pred.shape)
        valid = torch.isfinite(target)
        if self.mask is not None:
            valid = valid & (batch[self.mask].reshape(pred.shape) > 0)
        diff = torch.where(valid, (pred - torch.nan_to_num(target)) / self.scale, 0.0)
        return diff, valid.to(pred.dtype)

    def __call__(self, out: Mapping[str, Tensor], batch: Mapping[str, Tensor]) -> Tensor:
        if self.dense:
            pred = out[self.pred]
            target = batch[self.target].reshape(pred.shape)
            d = (pred - target) / self.scale
            if self.kind == "mse":
                return (d * d).mean()
            if self.kind == "mae":
                return d.abs().mean()
        diff, w = self.residual(out, batch)
        if self.kind == "mse":
            err = diff**2
        elif self.kind == "mae":
            err = diff.abs()
        else:
            err = torch.nn.functional.huber_loss(diff, torch.zeros_like(diff), reduction="none")
        return (err * w).sum() / w.sum().clamp(min=1.0)


class LossSet:
    """The weighted sum of a phase's terms; also returns each term for logging."""

    def __init__(self, terms: list[LossTerm]) -> None:
        if not terms:
            raise ValueError("a phase needs at least one loss term")
        self.terms = terms

    def densified(self, data: Mapping[str, Tensor]) -> LossSet:
        """The same terms, with the fast unmasked path for targets that are finite in ``data``
        (checked once per phase instead of on every batch)."""
        terms = []
        for t in self.terms:
            target = data.get(t.target)
            dense = (
                t.mask is None
                and not t.target.startswith(OUTPUT_PREFIX)
                and target is not None
                and bool(torch.isfinite(target).all())
            )
            terms.append(dataclasses.replace(t, dense=dense))
        return LossSet(terms)

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.terms]

    def __call__(
        self, out: Mapping[str, Tensor], batch: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, Tensor]]:
        parts = {t.name: t(out, batch) for t in self.terms}
        total = sum((t.weight * parts[t.name] for t in self.terms), torch.zeros(()))
        return total, parts


def build_losses(
    spec: Mapping[str, float | LossTermConfig],
    target_std: Mapping[str, float],
    default_scale: Literal["standard", "raw"] = "standard",
) -> LossSet:
    """Resolve a phase's ``losses:`` mapping into terms.

    ``target_std`` gives the training standard deviation of every named target (for
    ``scale: standard``); ``default_scale`` applies to bare-number entries."""
    terms = []
    for name, entry in spec.items():
        cfg = (
            LossTermConfig(weight=entry, scale=default_scale)
            if isinstance(entry, float | int)
            else entry
        )
        pred = cfg.pred or name
        target = cfg.target or name
        if cfg.scale == "raw":
            scale = 1.0
        elif cfg.scale == "standard":
            key = target[len(OUTPUT_PREFIX) :] if target.startswith(OUTPUT_PREFIX) else target
            key = key if key in target_std else pred
            if key not in target_std:
                raise KeyError(f"loss term {name!r}: no training std for {key!r} to scale by")
            scale = float(target_std[key]) or 1.0
        else:
            scale = float(cfg.scale)
        terms.append(LossTerm(name, pred, target, float(cfg.weight), cfg.kind, scale, cfg.mask))
    return LossSet(terms)
