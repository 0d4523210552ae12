"""The steering report says which configuration each model was trained at (tuned or
default): a config column in Table 2 and a Configurations table."""

from __future__ import annotations

import pandas as pd

from pernn.steering import report
from pernn.steering.config import ReportSteeringConfig


def _inputs() -> report.Inputs:
    stats = {"test/mae": {"mean": 0.03, "sd": 0.002}, "empty/distance_m": {"mean": 2500.0}}
    configs = {
        "pernn": {
            "tuned": True,
            "study": "steering-pernn-abc",
            "best_trial": 4,
            "best_value": 0.021,
            "default_value": 0.025,
            "n_complete": 25,
            "n_pruned": 5,
            "n_failed": 0,
            "params": {"lr": 0.0021, "residual.width": 16},
        },
        "penn": {"tuned": False, "reason": "tune_steering.n_trials is 0 (no tuning)"},
    }
    models = ["penn", "pernn"]
    return report.Inputs(
        models=models,
        summaries=dict.fromkeys([*models, report.EXPERT], stats),
        per_seed={},
        parameters={"penn": 2794, "pernn": 5611},  # the paper's counts (pernn.steering.paper)
        n_tracks={"penn": 6, "pernn": 6},
        episodes=pd.DataFrame(),
        split={},
        car={},
        live_speed={},
        test_mae_per_track={},
        configs=configs,
        expert="berniw 3",
    )


def test_table2_has_a_config_column():
    md = report.table2(_inputs(), ReportSteeringConfig(), {}).markdown()
    assert md.splitlines()[0].startswith("| model | config | Test MAE |")
    assert "| PERNN | tuned | " in md and "| PENN | default | " in md
    assert "| Expert (berniw 3)† | – | " in md


def test_configuration_table_lists_study_and_parameters():
    inp = _inputs()
    frame = report.configuration_frame(
        {m: inp.configs.get(m, {}) for m in inp.models},
        lambda m: report.name(m, ReportSteeringConfig()),
    )
    pernn = frame[frame["model"] == "PERNN"].iloc[0]
    assert pernn["config"] == "tuned" and pernn["trials (complete/pruned/failed)"] == "25/5/0"
    assert "lr=0.00210" in pernn["tuned parameters"]
    md = report.configuration_table(frame)
    assert "| PERNN | tuned | steering-pernn-abc | 25/5/0 | 0.0250 | 0.0210 | 4 |" in md
    assert "| PENN | default | – | – | – | – | – | tune_steering.n_trials is 0" in md
