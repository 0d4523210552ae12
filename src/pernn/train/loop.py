"""One training loop, driven by a list of phases from params.yaml.

Each phase names the sub-modules it trains (``trainable``: ``encoder``, ``heads``, ``heads.k``,
``residual``, ``direct`` or ``all``), its loss terms, its epoch budget, early stopping on a
validation metric and an optional loss-threshold stop (the paper's Algorithm 1). Everything not
trainable in a phase is frozen: no gradients, and its batch-norm statistics do not move.

- Mini-batches are slices of tensors permuted once per epoch (no per-sample ``DataLoader``).
- Validation runs in ``model.eval()`` under ``torch.inference_mode()`` every epoch; the best
  epoch's weights (by the phase's monitored validation metric) are restored at the end of the
  phase. The test split never enters here.
- Seeded and deterministic on CPU (``torch.use_deterministic_algorithms``, fixed thread count).
"""

from __future__ import annotations

import copy
import logging
import math
import random
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor, nn

from pernn.progress import EpochProgress
from pernn.train.losses import OUTPUT_PREFIX, LossSet, LossTermConfig, build_losses

log = logging.getLogger(__name__)

TensorDict = dict[str, Tensor]
EpochCallback = Callable[[str, int, int, Mapping[str, float]], None]
"""``callback(phase_name, epoch_in_phase, global_epoch, metrics)``; may raise to stop (pruning)."""


@dataclass(frozen=True)
class EarlyStoppingConfig:
    monitor: str = "val/loss"
    patience: int = 20
    min_delta: float = 0.0
    mode: Literal["min", "max"] = "min"


@dataclass(frozen=True)
class SchedulerConfig:
    """ReduceLROnPlateau on the phase's monitored validation metric."""

    factor: float = 0.5
    patience: int = 10
    min_lr: float = 1e-6


@dataclass(frozen=True)
class PhaseConfig:
    name: str
    epochs: int
    losses: dict[str, float | LossTermConfig]
    trainable: tuple[str, ...] = ("all",)
    lr: float | None = None
    early_stopping: EarlyStoppingConfig | None = None
    loss_threshold: float | None = None  # stop the phase once the train loss falls below
    restore_best: bool = True


@dataclass(frozen=True)
class TrainConfig:
    phases: tuple[PhaseConfig, ...]
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    loss_scale: Literal["standard", "raw"] = "standard"
    grad_clip: float | None = None
    scheduler: SchedulerConfig | None = None
    threads: int = 1
    eval_batch_size: int = 16384


@dataclass
class PhaseResult:
    name: str
    epochs_run: int
    best_epoch: int
    best_value: float
    stopped_by: str  # "epochs" | "early_stopping" | "loss_threshold"
    seconds: float


@dataclass
class FitResult:
    history: list[dict[str, Any]] = field(default_factory=list)
    phases: list[PhaseResult] = field(default_factory=list)

    @property
    def samples_per_second(self) -> float:
        n = sum(r.get("train_samples", 0) for r in self.history)
        t = sum(r.get("train_seconds", 0.0) for r in self.history)
        return n / t if t > 0 else math.nan


def seed_everything(seed: int, threads: int = 1) -> torch.Generator:
    """Seed Python, NumPy and torch; deterministic CPU kernels; return a torch generator."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - libraries draw from the global RNG
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    gen = torch.Generator()
    gen.manual_seed(seed)
    return gen


def set_trainable(model: nn.Module, names: Sequence[str]) -> list[nn.Parameter]:
    """Freeze everything except the named sub-modules; return the trainable parameters."""
    if "all" in names:
        selected: list[nn.Module] = [model]
    else:
        selected = []
        for name in names:
            try:
                selected.append(model.get_submodule(name))
            except AttributeError:
                children = [n for n, _ in model.named_modules() if n and n.count(".") < 2]
                raise KeyError(
                    f"phase trains unknown sub-module {name!r}; model has {children}"
                ) from None
    for p in model.parameters():
        p.requires_grad_(False)
    params: list[nn.Parameter] = []
    seen: set[int] = set()
    for module in selected:
        for p in module.parameters():
            if id(p) not in seen:
                p.requires_grad_(True)
                params.append(p)
                seen.add(id(p))
    if not params:
        raise ValueError(f"phase trains {list(names)}, which have no parameters")
    return params


def _freeze_frozen_norms(model: nn.Module) -> None:
    """Batch-norm layers whose parameters are all frozen keep their running statistics."""
    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            ps = list(m.parameters())
            if ps and not any(p.requires_grad for p in ps):
                m.eval()


def _n_rows(data: Mapping[str, Tensor]) -> int:
    sizes = {v.shape[0] for v in data.values()}
    if len(sizes) != 1:
        raise ValueError(f"tensors of one split must have the same number of rows, got {sizes}")
    return sizes.pop()


def predict(model: nn.Module, data: Mapping[str, Tensor], batch_size: int = 16384) -> TensorDict:
    """Model outputs on ``data`` in eval mode, concatenated over chunks."""
    was_training = model.training
    model.eval()
    n = _n_rows(data)
    chunks: dict[str, list[Tensor]] = {}
    with torch.inference_mode():
        for i in range(0, n, batch_size):
            out = model({k: v[i : i + batch_size] for k, v in data.items()})
            for k, v in out.items():
                chunks.setdefault(k, []).append(v)
    model.train(was_training)
    return {k: torch.cat(v) for k, v in chunks.items()}


def _evaluate(
    model: nn.Module, data: Mapping[str, Tensor], losses: LossSet, batch_size: int, output: str
) -> dict[str, float]:
    out = predict(model, data, batch_size)
    total, parts = losses(out, data)
    metrics = {"loss": float(total)}
    metrics.update({k: float(v) for k, v in parts.items()})
    keys = {output, *(t.pred for t in losses.terms if not t.target.startswith(OUTPUT_PREFIX))}
    for key in sorted(keys):
        target = data.get(key)
        if key in out and target is not None:
            pred = out[key].reshape(-1)
            tgt = target.reshape(-1)
            ok = torch.isfinite(tgt)
            if bool(ok.any()):
                metrics[f"{key}_mae"] = float((pred[ok] - tgt[ok]).abs().mean())
    return metrics


def fit(
    model: nn.Module,
    train: Mapping[str, Tensor],
    val: Mapping[str, Tensor],
    cfg: TrainConfig,
    target_std: Mapping[str, float],
    seed: int,
    output: str,
    callbacks: Iterable[EpochCallback] = (),
    progress: bool | EpochProgress = True,
) -> FitResult:
    """Train ``model`` through ``cfg.phases`` with model selection on ``val``.

    ``progress`` shows epochs as they finish (:mod:`pernn.progress`: a bar on a terminal, a
    log line every 30 s otherwise, ``$PERNN_PROGRESS`` decides); ``False`` shows nothing."""
    if isinstance(progress, EpochProgress):
        reporter = progress
    else:
        reporter = EpochProgress() if progress else EpochProgress("off")
    with reporter:  # closes a phase's bar when training raises (a pruned trial)
        return _fit(model, train, val, cfg, target_std, seed, output, callbacks, reporter)


def _fit(
    model: nn.Module,
    train: Mapping[str, Tensor],
    val: Mapping[str, Tensor],
    cfg: TrainConfig,
    target_std: Mapping[str, float],
    seed: int,
    output: str,
    callbacks: Iterable[EpochCallback],
    reporter: EpochProgress,
) -> FitResult:
    gen = seed_everything(seed, cfg.threads)
    callbacks = list(callbacks)
    n = _n_rows(train)
    result = FitResult()
    global_epoch = 0
    for phase in cfg.phases:
        losses = build_losses(phase.losses, target_std, cfg.loss_scale)
        train_losses = losses.densified(train)
        params = set_trainable(model, phase.trainable)
        opt = torch.optim.Adam(params, lr=phase.lr or cfg.lr, weight_decay=cfg.weight_decay)
        es = phase.early_stopping or EarlyStoppingConfig()
        sign = 1.0 if es.mode == "min" else -1.0
        sched = None
        if cfg.scheduler is not None:
            sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
                opt,
                mode=es.mode,
                factor=cfg.scheduler.factor,
                patience=cfg.scheduler.patience,
                min_lr=cfg.scheduler.min_lr,
            )
        best_value, best_epoch, best_state, wait = math.inf, -1, None, 0
        stopped_by = "epochs"
        t_phase = time.perf_counter()
        reporter.start_phase(phase.name, phase.epochs, es.monitor, es.mode)
        epoch = -1
        for epoch in range(phase.epochs):
            t0 = time.perf_counter()
            model.train()
            _freeze_frozen_norms(model)
            perm = torch.randperm(n, generator=gen)
            shuffled = {k: v[perm] for k, v in train.items()}
            sums = {name: torch.zeros(()) for name in ["loss", *losses.names]}
            seen = 0
            for i in range(0, n, cfg.batch_size):
                size = min(cfg.batch_size, n - i)
                if size < 2 and seen:  # batch norm cannot train on one row
                    break
                batch = {k: v[i : i + size] for k, v in shuffled.items()}
                out = model(batch)
                loss, parts = train_losses(out, batch)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip is not None:
                    nn.utils.clip_grad_norm_(params, cfg.grad_clip)
                opt.step()
                with torch.no_grad():
                    sums["loss"] += loss * size
                    for k, v in parts.items():
                        sums[k] += v * size
                seen += size
            train_seconds = time.perf_counter() - t0
            metrics = {f"train/{k}": float(v) / max(seen, 1) for k, v in sums.items()}
            val_metrics = _evaluate(model, val, losses, cfg.eval_batch_size, output)
            metrics.update({f"val/{k}": v for k, v in val_metrics.items()})
            metrics["lr"] = opt.param_groups[0]["lr"]
            row: dict[str, Any] = {
                "phase": phase.name,
                "epoch": epoch,
                "global_epoch": global_epoch,
                "train_samples": seen,
                "train_seconds": train_seconds,
                **metrics,
            }
            result.history.append(row)
            for cb in callbacks:
                cb(phase.name, epoch, global_epoch, metrics)
            reporter.epoch(epoch, metrics)
            global_epoch += 1
            if not math.isfinite(metrics["train/loss"]):
                log.warning("%s: non-finite train loss at epoch %d; stopping", phase.name, epoch)
                stopped_by = "non_finite"
                break
            if es.monitor not in metrics:
                raise KeyError(
                    f"phase {phase.name!r} monitors {es.monitor!r}, not among {sorted(metrics)}"
                )
            value = sign * metrics[es.monitor]
            if sched is not None:
                sched.step(metrics[es.monitor])
            if value < best_value - es.min_delta:
                best_value, best_epoch, wait = value, epoch, 0
                if phase.restore_best:
                    best_state = copy.deepcopy(model.state_dict())
            else:
                wait += 1
            if phase.loss_threshold is not None and metrics["train/loss"] < phase.loss_threshold:
                stopped_by = "loss_threshold"
                break
            if phase.early_stopping is not None and wait >= es.patience:
                stopped_by = "early_stopping"
                break
        reporter.end_phase(stopped_by)
        if best_state is not None:
            model.load_state_dict(best_state)
        result.phases.append(
            PhaseResult(
                phase.name,
                epoch + 1,
                best_epoch,
                sign * best_value,
                stopped_by,
                time.perf_counter() - t_phase,
            )
        )
        log.info(
            "phase %s: %d epochs (%s), best %s=%.5g at epoch %d",
            phase.name,
            epoch + 1,
            stopped_by,
            es.monitor,
            sign * best_value,
            best_epoch,
        )
    for p in model.parameters():
        p.requires_grad_(True)
    model.eval()
    return result
