"""The steering report's DAgger section: BC beside DAgger on the same harness, clean laps
counted from the episodes, and the per-round figures averaged over seeds."""

from __future__ import annotations

import dataclasses

from pernn.steering import report
from tests.unit.steering.test_report_text import CFG, _inputs


def _with_laps(inp: report.Inputs, laps: dict[str, float]) -> report.Inputs:
    e = inp.episodes.copy()
    e["laps"] = e["driver"].map(laps).fillna(0.0)
    return dataclasses.replace(inp, episodes=e)


def test_bc_beside_dagger_with_clean_laps_from_the_episodes(tmp_path):
    bc = _with_laps(_inputs(), {report.EXPERT: 2.0})
    dg = _with_laps(_inputs(models=["pernn"]), {"pernn": 1.0})
    # DAgger's PERNN: one of its three test tracks without a lap
    dg.episodes.loc[
        (dg.episodes["driver"] == "pernn") & (dg.episodes["track"] == "dirt-1"), "laps"
    ] = 0
    assert report.clean_lap_fraction(dg, "pernn", "empty") == 2 / 3
    assert report.clean_lap_fraction(bc, "pernn", "empty") == 0.0
    table = report.bc_vs_dagger_table(bc, dg, CFG)
    lines = table.splitlines()
    bc_pernn = next(ln for ln in lines if "| BC |" in ln and "PERNN" in ln)
    dg_pernn = next(ln for ln in lines if "| DAgger |" in ln)
    assert "| 450 ± 50 |" in bc_pernn and "| 0% |" in bc_pernn
    assert "| 67% |" in dg_pernn
    assert lines[-1].startswith("| Expert (berniw 3)") and "| 100% |" in lines[-1]
    assert len([ln for ln in lines if "| BC |" in ln]) == len(bc.models)


def test_rounds_table_means_over_seeds_and_names_the_driving_policy():
    def rnd(r, mae, dist, final=False, takeover=False):
        out = {
            "round": r,
            "beta": 1.0 if r == 0 else 0.0,
            "ticks": 1000 * (r + 1),
            "empty": {"policy_mae": mae, "distance_m_mean": dist},
            "traffic": {"policy_mae": mae, "distance_m_mean": dist / 2},
        }
        if takeover:  # the policy's own distance: to the first takeover
            for scen, ticks in (("empty", 300), ("traffic", 100)):
                out[scen].update(  # type: ignore[attr-defined]
                    policy_distance_m_mean=dist / 4, ticks=ticks, takeover_fraction=0.5
                )
        if final:
            out["final"] = True
        else:
            out["train_rows"] = 5000 + r
            out["val"] = {"steer_mae": 0.04}
        return out

    rounds = {
        "pernn": {
            "seeds": {
                "0": {
                    "rounds": [rnd(0, float("nan"), 900), rnd(1, 0.3, 500), rnd(2, 0.1, 800, True)]
                },
                "1": {
                    "rounds": [
                        rnd(0, float("nan"), 900),
                        rnd(1, 0.5, 700),
                        rnd(2, 0.2, 1000, True),
                    ]
                },
            }
        }
    }
    text = report.rounds_table(rounds, ["pernn"], CFG)
    lines = [ln for ln in text.splitlines() if ln.startswith("| PERNN")]
    assert len(lines) == 3
    assert "| 0 | 1 | expert | – |" in lines[0]  # the expert drove: no policy error
    assert "| 1 | 0 | round 0 | 0.400 | 0.400 | 600 | 300 | – | 2000 | 5001 |" in lines[1]
    assert "| 2 | 0 | final | 0.150 | 0.150 | 900 | 450 | – | 3000 |" in lines[2]
    rounds["pernn"]["seeds"]["1"]["rounds"][1] = rnd(1, 0.5, 700, takeover=True)
    text = report.rounds_table(rounds, ["pernn"], CFG)
    line = [ln for ln in text.splitlines() if ln.startswith("| PERNN")][1]
    # seed 0: 500 m, no takeover data; seed 1: to its first takeover, 700 / 4 m
    assert "| 1 | 0 | round 0 | 0.400 | 0.400 | 338 | 212 | 50% | 2000 | 5001 |" in line


def test_dagger_goal_states_the_share_of_the_expert_and_the_clean_laps_per_track():
    bc = _with_laps(_inputs(), {report.EXPERT: 2.0})
    dg = _with_laps(_inputs(models=["pernn"]), {"pernn": 1.0})
    dg.episodes.loc[
        (dg.episodes["driver"] == "pernn") & (dg.episodes["track"] == "dirt-1"), "laps"
    ] = 0
    rounds = {"pernn": {"seeds": {"0": {"selected_round": 3}, "1": {"selected_round": 2}}}}
    lines = report.dagger_goal(bc, dg, rounds, CFG)
    dist = report._stat(dg, "pernn", "empty/distance_m")[0]
    expert = report._stat(bc, report.EXPERT, "empty/distance_m")[0]
    assert lines[0].startswith(f"Distance as a share of the expert's (empty road, {expert:.0f} m)")
    assert f"PERNN {dist / expert:.0%} (1.0× its BC distance)" in lines[0]
    goal = next(ln for ln in lines if ln.startswith("Goal"))
    assert "a clean lap with most seeds on 2 of 3 test tracks, with at least one seed on 2" in goal
    assert lines[-1].endswith("PERNN rounds 3, 2.")
    missing = next(ln for ln in lines if ln.startswith("No DAgger in this run for"))
    assert "PERNN" not in missing.split(" (")[0] and len(bc.models) > 1
