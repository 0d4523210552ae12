"""A toy case study with a known optimum and a controllable trial duration.

Used by the tests of the tuning machinery (workers, kills, resume) where what matters is the
bookkeeping, not the model: a "training" of ``epochs`` steps of ``epoch_s`` seconds each whose
validation loss decays towards ``(x - 2)^2 + (y - 1)^2 / 10 + penalty(kind)``.

Params (section ``toy``): ``epochs``, ``epoch_s``, and a configuration tree
``{model: {x, y, kind}}`` that the ``tune_toy.spaces.toy`` space targets.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from pernn.overrides import apply_overrides
from pernn.tune.casestudy import CaseStudy, TrialContext

PENALTY = {"good": 0.0, "bad": 3.0}


class ToyCaseStudy(CaseStudy):
    name = "toy"

    def models(self) -> tuple[str, ...]:
        return ("quadratic",)

    def family(self, model: str) -> str:
        return "toy"

    def tree(self, model: str) -> dict[str, Any]:
        return {"model": dict(self.params["toy"]["model"])}

    def check(self, model: str, overrides: Mapping[str, Any]) -> None:
        apply_overrides(self.tree(model), overrides)

    def data_version(self) -> str:
        return "toy"

    def tags(self, model: str) -> dict[str, str]:
        return {"case_study": "toy", "model": model}

    def objective(self, model: str, overrides: Mapping[str, Any], ctx: TrialContext) -> float:
        cfg = apply_overrides(self.tree(model), overrides)["model"]
        final = (
            (float(cfg["x"]) - 2.0) ** 2
            + (float(cfg["y"]) - 1.0) ** 2 / 10.0
            + PENALTY[str(cfg["kind"])]
        )
        epochs = int(self.params["toy"]["epochs"])
        value = final
        for epoch in range(epochs):
            time.sleep(float(self.params["toy"]["epoch_s"]))
            value = final + 2.0 ** (-epoch)
            ctx.run.log_metrics({"val/loss": value}, step=epoch)
            ctx.report(epoch, value)
        return value


def toy_params(n_trials: int = 3, epoch_s: float = 0.0, epochs: int = 3) -> dict[str, Any]:
    """A complete params mapping for the toy study (x, y in [-5, 5]; random sampler, no
    pruner; short heartbeats): for tests and benchmarks of the machinery."""
    return {
        "tracking": {"enabled": True, "uri": "sqlite:///mlflow.db"},
        "tune": {"heartbeat_s": 1, "grace_s": 5, "poll_s": 0.1},
        "toy": {
            "epochs": epochs,
            "epoch_s": epoch_s,
            "model": {"x": 0.0, "y": 0.0, "kind": "good"},
        },
        "tune_toy": {
            "n_trials": n_trials,
            "metric": "val/loss",
            "sampler": {"kind": "random"},
            "pruner": {"kind": "none"},
            "spaces": {
                "toy": {
                    "x": {"type": "float", "low": -5, "high": 5, "targets": ["model.x"]},
                    "y": {"type": "float", "low": -5, "high": 5, "targets": ["model.y"]},
                }
            },
        },
    }
