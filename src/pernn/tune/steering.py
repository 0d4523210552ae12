"""The steering case study behind the tuning interface.

A trial trains one configuration for ``tune_steering.trial_seed`` exactly as
``train_steering`` does (same :func:`pernn.steering.stages.training_data` and
:func:`pernn.steering.train.train_seed`): on the model's own training set of tracks, every
``train_steering.stride``-th tick, and returns the validation metric (the validation tracks)
at the epoch the last phase restores. The test split is never loaded. The pruner gets one
report per epoch of the schedule's last phase (``end_to_end`` for PENN and PERNN, ``fit`` for
the FCNNs and the PINN; step = epoch in that phase).

The split's location comes from params ``steering_data`` (workers rebuild the case study from
params alone).
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pernn import io
from pernn.steering import config as scfg
from pernn.steering.stages import TrainingData, data_version, training_data
from pernn.steering.train import model_tags, train_seed
from pernn.tune.casestudy import CaseStudy, TrialContext


class SteeringCaseStudy(CaseStudy):
    name = "steering"

    def __init__(self, params: Mapping[str, Any]) -> None:
        super().__init__(params)
        self.data_cfg: scfg.SteeringDataConfig = scfg.load_data_config(params)
        self.entries = scfg.load_models(params)
        self._data: dict[tuple[str, int, str], TrainingData] = {}
        self._data_version: str | None = None
        self._train_sets: dict[str, Any] | None = None

    def models(self) -> tuple[str, ...]:
        return tuple(self.entries)

    def family(self, model: str) -> str:
        return self.entries[model].schedule

    def tree(self, model: str) -> dict[str, Any]:
        return scfg.config_tree(self.params, model)

    def check(self, model: str, overrides: Mapping[str, Any]) -> None:
        entry, train_cfg = scfg.configured(self.params, model, overrides)
        train_cfg.train_config(entry.schedule)

    def data_version(self) -> str:
        if self._data_version is None:
            self._data_version = data_version(self.data_cfg.processed_dir)
        return self._data_version

    def tags(self, model: str) -> dict[str, str]:
        entry = self.entries[model]
        if self._train_sets is None:
            self._train_sets = io.read_json(self.data_cfg.split_report)["train_sets"]
        n_tracks = len(self._train_sets.get(entry.train_set, {}).get("tracks", []))
        return {"case_study": "steering", **model_tags(model, entry, n_tracks)}

    def data(
        self, model: str, entry: scfg.SteeringEntry, train_cfg: scfg.TrainSteeringConfig
    ) -> TrainingData:
        """Train and validation tensors (loaded once per worker and training set)."""
        key = (entry.train_set, train_cfg.stride, train_cfg.phase2_data)
        if key not in self._data:
            self._data[key] = training_data(
                self.params,
                model,
                entry,
                train_cfg,
                self.data_cfg.processed_dir,
                self.data_cfg.split_report,
            )
        return self._data[key]

    def objective(self, model: str, overrides: Mapping[str, Any], ctx: TrialContext) -> float:
        entry, train_cfg = scfg.configured(self.params, model, overrides)
        train_cfg = dataclasses.replace(train_cfg, export_numpy=False)  # no live policy needed
        data = self.data(model, entry, train_cfg)
        last = train_cfg.train_config(entry.schedule).phases[-1].name
        with tempfile.TemporaryDirectory(prefix="pernn-trial-") as tmp:
            summary = train_seed(
                model,
                entry,
                data.train,
                data.val,
                train_cfg,
                data.physics,
                ctx.seed,
                Path(tmp),
                ctx.run,
                callbacks=[self.pruning_callback(ctx, last)],
            )
        return self.objective_value(model, summary)
