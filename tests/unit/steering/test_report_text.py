"""Every number and name in the steering report's prose comes from its inputs: the steer lock
(the car in metrics/steering/train/<model>.json), training-set sizes and tracks (same file),
the expert's name (metrics/steering/eval/expert.json) and the evaluation context. Change an
input and the text follows."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pandas as pd

from pernn.steering import report
from pernn.steering.config import ReportSteeringConfig

SMALL = ("g-track-2", "aalborg", "wheel-1", "g-track-1", "spring", "street-1")
LARGE = (*SMALL, "e-speedway", "eroad", "michigan")
MODELS = ["fcnn_small", "fcnn_large", "pinn", "penn", "pernn"]
TEST_TRACKS = ["dirt-1", "dirt-2", "alpine-2"]
DISTANCE = {"fcnn_small": 300.0, "fcnn_large": 250.0, "pinn": 600.0, "penn": 500.0}
DISTANCE |= {"pernn": 450.0, report.EXPERT: 2800.0}
# parameter counts of our configurations (they equal the paper's, pernn.steering.paper)
PARAMETERS = {"fcnn_small": 6977, "fcnn_large": 767617, "pinn": 6977, "penn": 2794, "pernn": 5611}


def _stats(m: str) -> dict[str, dict[str, float]]:
    d = DISTANCE[m]
    return {
        "test/mae": {"mean": 0.05 + d * 1e-5, "sd": 0.001},
        "empty/distance_m": {"mean": d, "sd": 50.0},
        "empty/jerk_rad_s3": {"mean": 600.0 + d, "sd": 100.0},
        "empty/on_policy_mae": {"mean": 0.35, "sd": 0.02},
        "empty/left_track": {"mean": 0.1 if m == report.EXPERT else 1.0},
        "empty/mean_speed_kmh": {"mean": 61.0},
    }


def _episodes() -> pd.DataFrame:
    rows = []
    for k, track in enumerate(TEST_TRACKS):
        for m, d in DISTANCE.items():
            for scenario in ("empty", "traffic"):
                dist = d + 10.0 * k
                rows.append(
                    {
                        "driver": m,
                        "seed": -1 if m == report.EXPERT else 0,
                        "track": track,
                        "scenario": scenario,
                        "distance_m": dist,
                        "left_track": m != report.EXPERT,
                    }
                )
    return pd.DataFrame(rows)


def _inputs(**changes: Any) -> report.Inputs:
    inp = report.Inputs(
        models=list(MODELS),
        summaries={m: _stats(m) for m in DISTANCE},
        per_seed={m: {"0": {}, "1": {}} for m in MODELS},
        parameters=PARAMETERS,
        n_tracks={"fcnn_small": 6, "fcnn_large": 9, "pinn": 6, "penn": 6, "pernn": 6},
        episodes=_episodes(),
        split={
            "tracks": {"test": TEST_TRACKS, "val": ["corkscrew"]},
            "train_sets": {"small": {"n_tracks": 6}, "large": {"n_tracks": 9}},
            "n_features": 65,
            "entropy_alpha_cmd": 0.0464,
            "categories": {"A": 3, "B": 1},
            "rows": {"test": 1000},
            "train_mean_speed_kmh": 190.6,
        },
        # as the train stage records car1-trb1: steer lock 21 deg (car1-trb1.xml, Steer/steer lock)
        car={"car": "car1-trb1", "wheelbase_m": 2.64, "steer_lock_rad": math.radians(21.0)},
        live_speed={},
        test_mae_per_track={},
        expert="berniw 3",
        train_tracks=dict.fromkeys(("fcnn_small", "pinn", "penn", "pernn"), SMALL)
        | {"fcnn_large": LARGE},
    )
    return dataclasses.replace(inp, **changes)


CFG = ReportSteeringConfig()


def test_the_expert_is_named_from_its_evaluation():
    text = "\n".join(report.findings(_inputs(), CFG))
    assert "(berniw 3 at its own pace)" in text
    assert "| Expert (berniw 3)† | – | " in report.table2(_inputs(), CFG, {}).markdown()
    other = _inputs(expert="bt 2")
    assert "(bt 2 at its own pace)" in "\n".join(report.findings(other, CFG))
    assert "| Expert (bt 2)† | – | " in report.table2(other, CFG, {}).markdown()
    assert "| Expert (bt 2)† | – | " in report.traffic_table(other, CFG).markdown()
    frame = report.per_track_frame(other, "empty")
    assert "| Expert (bt 2)† |" in report.per_track_markdown(frame, CFG, 1e-3, other)
    assert report.name(report.EXPERT, CFG) == "Expert (–)†"  # unknown: says so
    named = ReportSteeringConfig(display={report.EXPERT: "Reference"})
    assert report.name(report.EXPERT, named, other) == "Reference"  # params still win


def test_the_steer_lock_in_the_caption_is_the_cars():
    assert "(× 0.3665 for rad, the car's steer lock)" in report.table2(_inputs(), CFG, {}).caption
    car = {"car": "other", "steer_lock_rad": 0.5}
    assert (
        "(× 0.5 for rad, the car's steer lock)" in report.table2(_inputs(car=car), CFG, {}).caption
    )
    assert "(× – for rad" in report.table2(_inputs(car={}), CFG, {}).caption


def test_track_counts_in_the_findings_are_the_training_sets():
    text = "\n".join(report.findings(_inputs(), CFG))
    assert "Physics-informed models (PINN, PENN, PERNN, 6 tracks)" in text
    assert "PERNN vs PENN (both trained on the same 6 tracks)" in text
    assert "drives about as far as FCNN-large (767,617, 9 tracks)" in text
    # the PINN on a larger set: the findings say so instead of "same 6 tracks"
    inp = _inputs(
        n_tracks={"fcnn_small": 6, "fcnn_large": 9, "pinn": 9, "penn": 6, "pernn": 6},
        train_tracks={"fcnn_small": SMALL, "pinn": LARGE, "penn": SMALL, "pernn": SMALL},
    )
    text = "\n".join(report.findings(inp, CFG))
    assert "Physics-informed models (PINN, PENN, PERNN, 6/9 tracks)" in text
    assert "PERNN vs PINN (trained on 6 vs 9 tracks)" in text
    assert "PERNN vs PENN (both trained on the same 6 tracks)" in text
    # same sizes but other tracks: not "the same"
    inp = _inputs(train_tracks={"pernn": SMALL, "penn": (*SMALL[:5], "eroad")})
    assert "PERNN vs PENN (trained on 6 vs 6 tracks)" in "\n".join(report.findings(inp, CFG))


def test_speed_finding_follows_the_numbers():
    text = "\n".join(report.findings(_inputs(), CFG))
    assert "drives at 61 km/h on average" in text and "demonstrations at 191 km/h" in text
    assert "at speeds below its training data's mean" in text
    split = {**_inputs().split, "train_mean_speed_kmh": 40.0}
    text = "\n".join(report.findings(_inputs(split=split), CFG))
    assert "at speeds at or above its training data's mean" in text


def test_header_has_seeds_and_commit_and_no_profile(tmp_path):
    context = {
        "git_commit": "abc123",
        "max_distance_m": 3000.0,
        "max_time_s": 600.0,
        "stride": 10,
        "phase2_data": "d1+d2",
        "controller": {"kp": 0.1},
        "offtrack_trackpos": 1.0,
    }
    text = report.write_report(_inputs(), CFG, {}, tmp_path / "s.md", tmp_path, context)
    assert "Profile" not in text
    assert "Seeds [0, 1] (mean ± sd over seeds), commit abc123." in text
    assert "ending at the first tick with |trackPos| > 1. " in text
    assert "the expert's (berniw 3) steering" in text
    assert "Table 2 of the PERNN paper (*Physics Encoded Blocks" in text
    assert "`paper`: the parameter counts and training-set sizes as the PERNN paper" in text
    del context["offtrack_trackpos"]  # not in the context: shown as missing, not made up
    text = report.write_report(_inputs(), CFG, {}, tmp_path / "s.md", tmp_path, context)
    assert "|trackPos| > –. " in text


def test_the_claims_say_how_they_move_across_seeds():
    """Seed k of PERNN against seed k of each FCNN (the same tracks and traffic)."""
    per_seed = {m: {"0": {}, "1": {}} for m in MODELS}
    seeds = {"pernn": (450.0, 270.0), "fcnn_large": (250.0, 300.0)}
    for m, (d0, d1) in seeds.items():
        per_seed[m] = {
            "0": {"empty/distance_m": d0, "empty/jerk_rad_s3": 1000.0},
            "1": {"empty/distance_m": d1, "empty/jerk_rad_s3": 500.0},
        }
    text = "\n".join(report.findings(_inputs(per_seed=per_seed), CFG))
    # 450/250 = 1.80 holds (>= 90%), 270/300 = 0.90 holds, exactly at the bound
    assert "Across seeds (seed k against seed k): 1.80, 0.90; it holds for 2 of 2" in text
    per_seed["pernn"]["1"]["empty/distance_m"] = 240.0  # 0.80: fails on that seed
    text = "\n".join(report.findings(_inputs(per_seed=per_seed), CFG))
    assert "1.80, 0.80; it holds for 1 of 2 seed pairs" in text
    assert "Per seed against FCNN-large: 1.00, 1.00." in text
    assert "Per seed against FCNN-small" not in text  # no per-seed values: nothing claimed
