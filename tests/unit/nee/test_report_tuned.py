"""The report says which configuration each model was trained at (tuned or default), in
Markdown, CSV and LaTeX, next to the paper's values and the difference."""

import math

import pandas as pd

from pernn.nee import report


def _inputs():
    stats = {"test/mae": {"mean": 0.6, "sd": 0.01, "n": 3}, "gap_1d/mae": {"mean": 1.0, "sd": 0.1}}
    configs = {
        "pernn": {
            "tuned": True,
            "study": "nee-pernn-abc",
            "best_trial": 7,
            "best_value": 0.41,
            "default_value": 0.45,
            "n_complete": 40,
            "n_pruned": 9,
            "n_failed": 1,
            "params": {"lr": 0.0031, "encoder.width": 48},
        },
        "penn": {"tuned": False, "reason": "tune_nee.n_trials is 0 (no tuning)"},
    }
    return report.Inputs(
        summaries={"pernn": stats, "penn": stats},
        reference={"persistence": {"test/mae": 0.58, "gap_1d/mae": 1.2}},
        parameters={"pernn": 100, "penn": 80},
        gap_labels=["1d"],
        seeds=[0, 1, 2],
        configs=configs,
    )


def test_tables_mark_tuned_and_default_rows(tmp_path):
    inp, cfg = _inputs(), report.ReportNeeConfig()
    t3 = report.table3(inp, cfg)
    md = t3.markdown()
    assert md.splitlines()[0].startswith("| model | config | MMD |")
    assert "| PERNN | tuned | " in md and "| PENN | default | " in md
    assert "| Persistence | – | " in md
    t3.write(tmp_path / "t3")
    csv = pd.read_csv(tmp_path / "t3.csv")
    row = csv[csv["model"] == "PERNN"].iloc[0]
    assert row["config"] == "tuned"
    assert math.isclose(row["test/mae_diff"], 0.6 - 0.866)  # 0.866: paper Table 3, PERNN MAE
    tex = (tmp_path / "t3.tex").read_text()
    assert "PERNN & tuned & " in tex and "$\\Delta$" in tex and "-0.266" in tex
    assert "| PERNN (Reco, driver-only) |" not in report.gap_table(inp, cfg).markdown()


def test_configuration_table_lists_study_and_parameters():
    frame = report.configuration_frame(_inputs(), report.ReportNeeConfig())
    pernn = frame[frame["model"] == "PERNN"].iloc[0]
    assert pernn["config"] == "tuned" and pernn["trials (complete/pruned/failed)"] == "40/9/1"
    assert (
        "lr=0.00310" in pernn["tuned parameters"]
        and "encoder.width=48" in pernn["tuned parameters"]
    )
    penn = frame[frame["model"] == "PENN"].iloc[0]
    assert penn["config"] == "default" and "n_trials is 0" in penn["tuned parameters"]
    md = report.configuration_table(frame)
    assert "| PERNN | tuned | nee-pernn-abc | 40/9/1 | 0.450 | 0.410 | 7 |" in md
