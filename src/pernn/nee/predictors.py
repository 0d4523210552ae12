"""One interface over every NEE model for evaluation and gap-filling.

A predictor maps drivers ``x`` (raw units, the configured feature order), NEE at ``t`` and air
temperature (K) to NEE at ``t + 30 min``. Physics-encoded models with E0 and rb heads also give
``reco``: the Lloyd-Taylor respiration at ``t`` from their own E0 and rb, a driver-only night NEE
estimate (see docs/nee.md, "Real gap-filling").
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from pernn.baselines.trees import TreeRegressor
from pernn.nn.pernn import PhysicsEncodedNet
from pernn.nn.physics import LloydTaylorTendency

Array = NDArray[np.float64]


class Predictor(Protocol):
    name: str
    uses_state: bool  # needs NEE_t as input (rolled forward through a gap)
    has_reco: bool  # can estimate night NEE from drivers alone (E0 and rb heads)

    def step(self, x: Array, nee_t: Array, ta_k: Array) -> Array: ...

    def reco(self, x: Array, nee_t: Array, ta_k: Array) -> Array: ...

    def outputs(self, x: Array, nee_t: Array, ta_k: Array) -> dict[str, Array]: ...


class NeuralPredictor:
    def __init__(self, name: str, model: PhysicsEncodedNet) -> None:
        self.name = name
        self.model = model.eval()
        self.uses_state = True
        heads = {n for h in model.heads.values() for n in getattr(h, "names", ())}
        self.has_reco = isinstance(model.physics, LloydTaylorTendency) and {"e0", "rb"} <= heads

    def _run(self, x: Array, nee_t: Array, ta_k: Array) -> dict[str, torch.Tensor]:
        batch = {
            "x": torch.as_tensor(np.asarray(x, dtype=np.float32)),
            "nee_t": torch.as_tensor(np.asarray(nee_t, dtype=np.float32).reshape(-1, 1)),
            "ta_k": torch.as_tensor(np.asarray(ta_k, dtype=np.float32).reshape(-1, 1)),
        }
        with torch.inference_mode():
            return self.model(batch)

    def step(self, x: Array, nee_t: Array, ta_k: Array) -> Array:
        out = self._run(x, nee_t, ta_k)
        return out[self.model.output].numpy().reshape(-1).astype(np.float64)

    def outputs(self, x: Array, nee_t: Array, ta_k: Array) -> dict[str, Array]:
        out = self._run(x, nee_t, ta_k)
        arrays = {k: v.numpy().reshape(-1).astype(np.float64) for k, v in out.items()}
        # the model's total tendency: physics + residual when it has one
        if "core" in arrays:
            arrays["dnee_dt_total"] = arrays["core"]
        elif "dnee_dt" in arrays:
            arrays["dnee_dt_total"] = arrays["dnee_dt"]
        return arrays

    def reco(self, x: Array, nee_t: Array, ta_k: Array) -> Array:
        if not self.has_reco:
            raise TypeError(f"{self.name} has no E0/rb heads and Lloyd-Taylor physics")
        out = self._run(x, nee_t, ta_k)
        physics = self.model.physics
        assert isinstance(physics, LloydTaylorTendency)
        t = torch.as_tensor(np.asarray(ta_k, dtype=np.float32).reshape(-1, 1))
        with torch.inference_mode():
            r = physics.reco(out["e0"], out["rb"], t)
        return r.numpy().reshape(-1).astype(np.float64)


class TreePredictor:
    def __init__(self, name: str, model: TreeRegressor) -> None:
        self.name = name
        self.model = model
        self.uses_state = model.use_nee_t
        self.has_reco = False

    def step(self, x: Array, nee_t: Array, ta_k: Array) -> Array:
        return self.model.predict(
            np.asarray(x, dtype=np.float32), np.asarray(nee_t, dtype=np.float32)
        )

    def outputs(self, x: Array, nee_t: Array, ta_k: Array) -> dict[str, Array]:
        return {"nee_next": self.step(x, nee_t, ta_k)}

    def reco(self, x: Array, nee_t: Array, ta_k: Array) -> Array:
        raise TypeError(f"{self.name} is a tree model without a respiration estimate")
