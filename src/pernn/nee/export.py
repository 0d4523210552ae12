"""A flat-input view of an NEE network, for MLflow (signature, input example, torch.export).

The exported module takes one ``float32`` matrix whose columns are the configured drivers,
then NEE_t (µmol m-2 s-1), then air temperature (K), and returns NEE one step later.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from pernn.nee.data import NeeSplit
from pernn.nn.pernn import Normalizer, PhysicsEncodedNet


class FlatNEE(nn.Module):
    def __init__(self, model: PhysicsEncodedNet, n_features: int) -> None:
        super().__init__()
        self.model = model
        self.n_features = n_features

    def forward(self, inputs: Tensor) -> Tensor:
        f = self.n_features
        batch = {
            "x": inputs[:, :f],
            "nee_t": inputs[:, f : f + 1],
            "ta_k": inputs[:, f + 1 : f + 2],
        }
        out: Tensor = self.model(batch)[self.model.output]
        return out


def flat_model(model: PhysicsEncodedNet) -> FlatNEE:
    norm = model.normalizers["x"]
    assert isinstance(norm, Normalizer)
    n_features = int(norm.mean.numel())
    return FlatNEE(model, n_features).eval()


def input_example(split: NeeSplit, n: int = 5) -> NDArray[np.float32]:
    t = split.tensors
    return torch.cat([t["x"][:n], t["nee_t"][:n], t["ta_k"][:n]], dim=1).numpy()
