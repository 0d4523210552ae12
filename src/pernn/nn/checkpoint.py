"""Save and load models as plain tensors + config (loadable with ``weights_only=True``)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from pernn.config import from_dict, to_dict
from pernn.io import atomic_path
from pernn.nn.pernn import PhysicsEncodedNet
from pernn.nn.registry import NeuralModelConfig, ProblemSpec, build_model


def save_model(
    model: PhysicsEncodedNet,
    path: str | Path,
    cfg: NeuralModelConfig,
    problem: ProblemSpec,
    physics_params: Mapping[str, Mapping[str, Any]] | None = None,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write weights, the model config and the problem spec atomically to ``path``.

    Saved through a file object: torch names the zip archive's root folder after a file it
    is given by name (here the random temporary name), so the same model gave different bytes
    on every save; through a file object the root is always ``archive``."""
    payload = {
        "format": "pernn-model-v1",
        "state_dict": model.state_dict(),
        "model_config": to_dict(cfg),
        "problem": to_dict(problem),
        "physics": to_dict(dict(physics_params or {})),
        "meta": to_dict(dict(meta or {})),
    }
    path = Path(path)
    with atomic_path(path, suffix=".pt") as tmp, tmp.open("wb") as fh:
        torch.save(payload, fh)
    return path


def load_model(path: str | Path) -> tuple[PhysicsEncodedNet, dict[str, Any]]:
    """Rebuild a saved model (in eval mode) and return it with its payload's metadata."""
    payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    if payload.get("format") != "pernn-model-v1":
        raise ValueError(f"{path}: not a pernn model file")
    cfg = from_dict(NeuralModelConfig, payload["model_config"], where=f"{path}:model_config")
    problem = from_dict(ProblemSpec, payload["problem"], where=f"{path}:problem")
    model = build_model(cfg, problem, payload["physics"])
    model.load_state_dict(payload["state_dict"])
    model.eval()
    return model, {"config": cfg, "problem": problem, "meta": payload["meta"]}
