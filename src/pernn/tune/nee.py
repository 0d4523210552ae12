"""The NEE case study behind the tuning interface.

A trial trains one configuration for ``tune_nee.trial_seed`` on the training split, exactly as
``train_nee`` does (same :func:`pernn.nee.train.train_neural` / ``train_tree``), and returns the
validation metric at the epoch the last phase restores. The test split is never loaded. The
pruner gets one report per epoch of the schedule's last phase (the phase that optimises the
objective; step = epoch in that phase, so trials with different warm-start lengths compare
like with like). Trees have no epochs and are never pruned.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pernn.nee import config as nc
from pernn.nee.data import NeeSplit, load_splits
from pernn.nee.stages import data_version
from pernn.nee.train import model_tags, train_seed
from pernn.tune.casestudy import CaseStudy, TrialContext


class NeeCaseStudy(CaseStudy):
    name = "nee"

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        self.data_cfg: nc.NeeDataConfig = nc.load("nee_data", nc.NeeDataConfig, params)
        self.train_cfg: nc.TrainNeeConfig = nc.load("train_nee", nc.TrainNeeConfig, params)
        self.entries = nc.load_models(params)
        self._splits: dict[tuple[str, ...], dict[str, NeeSplit]] = {}
        self._data_version: str | None = None

    def models(self) -> tuple[str, ...]:
        return tuple(self.entries)

    def family(self, model: str) -> str:
        entry = self.entries[model]
        return entry.schedule if isinstance(entry, nc.NeuralEntry) else entry.kind

    def tree(self, model: str) -> dict[str, Any]:
        return nc.config_tree(self.params, model)

    def check(self, model: str, overrides: Mapping[str, Any]) -> None:
        entry, train_cfg = nc.configured(self.params, model, overrides)
        if isinstance(entry, nc.NeuralEntry):
            train_cfg.train_config(entry.schedule)

    def data_version(self) -> str:
        if self._data_version is None:
            self._data_version = data_version(self.data_cfg)
        return self._data_version

    def data_source(self) -> str:
        return self.data_cfg.site

    def tags(self, model: str) -> dict[str, str]:
        return {"case_study": "nee", **model_tags(model, self.entries[model])}

    def splits(self, features: tuple[str, ...] | None = None) -> dict[str, NeeSplit]:
        """Train and validation only, for one driver set (loaded once per worker)."""
        key = self.data_cfg.features if features is None else features
        if key not in self._splits:
            self._splits[key] = load_splits(self.data_cfg, ("train", "val"), key)
        return self._splits[key]

    def objective(self, model: str, overrides: Mapping[str, Any], ctx: TrialContext) -> float:
        entry, train_cfg = nc.configured(self.params, model, overrides)
        splits = self.splits(self.data_cfg.resolve(entry.features))
        callbacks = []
        if isinstance(entry, nc.NeuralEntry):
            last = train_cfg.train_config(entry.schedule).phases[-1].name
            callbacks.append(self.pruning_callback(ctx, last))
        physics = nc.model_physics(self.params, entry)
        with tempfile.TemporaryDirectory(prefix="pernn-trial-") as tmp:
            summary = train_seed(
                model,
                entry,
                splits,
                train_cfg,
                physics,
                ctx.seed,
                Path(tmp),
                ctx.run,
                callbacks=callbacks,
            )
        if not isinstance(entry, nc.NeuralEntry):  # no per-epoch history: log the result
            ctx.run.log_metrics({f"val/{k}": v for k, v in summary["val"].items()})
        return self.objective_value(model, summary)
