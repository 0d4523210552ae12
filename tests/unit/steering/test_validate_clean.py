"""GE accepts the real slices and rejects each kind of bad input with a critical failure that
names the check, the column, the rows and examples; the cleaning rules count what they drop."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from pernn import io
from pernn.checks import raise_on_critical
from pernn.config import PROJECT_ROOT
from pernn.errors import DataError
from pernn.steering import columns as sc
from pernn.steering.clean import clean
from pernn.steering.config import CleanConfig, ValidateConfig
from pernn.steering.validate import report_markdown, validate_table

CFG = ValidateConfig()


def failed(rep):
    return {c.id: c for c in rep.critical_failures}


def test_real_slices_pass(table):
    rep = validate_table(table, CFG, "fixtures")
    assert rep.success, [(c.id, c.examples) for c in rep.critical_failures]
    assert rep.stats["episodes"] == 3 and rep.stats["rows_by_scenario"] == {"D1": 240, "D2": 120}
    md = report_markdown(rep)  # the steering parts of the shared report (test_checks.py)
    assert md.startswith("# Validation of the TORCS driving logs: PASSED\n")
    assert "\n- rows: 360, episodes: 3, tracks: 2\n" in md
    assert "\n| column | min | max | mean |\n" in md
    raise_on_critical(rep)


BAD = [  # (column, value, the critical check that must catch it)
    ("track_5", -0.5, "track.finders"),  # neither 0..200 nor the off-track -1
    ("track_6", 250.0, "range.track_6"),
    ("opponents_3", 201.0, "range.opponents_3"),
    ("steer", 1.5, "range.steer"),
    ("angle", 4.0, "range.angle"),
    ("brake", -0.2, "range.brake"),
    ("trackPos", np.nan, "missing.trackPos"),
]


def test_each_bad_value_is_a_critical_failure_naming_column_and_rows(table):
    for k, (column, value, _) in enumerate(BAD):  # two rows each, different rows per value
        table.loc[[10 + 20 * k, 11 + 20 * k], column] = value
    rep = validate_table(table, CFG, "bad.parquet")
    fails = failed(rep)
    for column, _, check in BAD:
        assert check in fails, (check, sorted(fails))
        assert fails[check].unexpected_count == 2
        assert fails[check].column == column
    assert fails["track.finders"].examples[0] == "D1/dirt-1/001 tick 10: track_5 = -0.5"
    assert fails["range.steer"].examples[:2] == ["1.5", "1.5"]
    assert len(rep.critical_failures) == len(BAD)
    assert "- `range.steer`: expected within -1..1, 2 rows (0.556 %); e.g. 1.5, 1.5\n" in (
        report_markdown(rep)
    )  # shares with 3 decimals
    msg = (
        r"bad.parquet: column trackPos: validate_torcs: missing.trackPos failed \(2 rows, e.g. "
        r"nan, nan\); expected no missing value; 6 more critical check\(s\) failed"
    )
    with pytest.raises(DataError, match=msg):
        raise_on_critical(rep)


def test_time_must_increase_within_an_episode(table):
    ep = table[sc.EPISODE_ID] == "D1/g-track-1/000"
    idx = table.index[ep][10]
    table.loc[idx, sc.TIME] = table.loc[idx - 1, sc.TIME] - 0.5  # a jump back in time
    fails = failed(validate_table(table, CFG))
    assert fails["time.increasing"].unexpected_count == 1
    # a new episode restarting the clock is fine
    assert validate_table(table.drop(index=idx), CFG).success


def test_missing_columns_and_unknown_ids(table):
    rep = validate_table(table.drop(columns=["wheelSpinVel_3"]), CFG)
    assert "schema.wheelSpinVel_3" in failed(rep)
    other = table.copy()
    other[sc.SCENARIO] = other[sc.SCENARIO].cat.add_categories("D9")
    other.loc[3, sc.SCENARIO] = "D9"
    assert failed(validate_table(other, CFG))["ids.scenario"].unexpected_count == 1


def test_the_stage_script_stops_with_one_line_and_writes_the_report(table, tmp_path):
    table.loc[0, "steer"] = 2.0
    inp = io.write_parquet(table, tmp_path / "in.parquet")
    proc = subprocess.run(
        [sys.executable, str(PROJECT_ROOT / "pipelines" / "validate_torcs.py"), str(inp),
         str(tmp_path / "v.json"), str(tmp_path / "v.md")],
        capture_output=True, text=True, timeout=120, check=False, cwd=PROJECT_ROOT,
    )  # fmt: skip
    assert proc.returncode == 1
    err = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and "range.steer failed (1 row, e.g. 2)" in err[0]
    assert "Traceback" not in proc.stderr
    assert io.read_json(tmp_path / "v.json")["success"] is False
    assert "FAILED" in (tmp_path / "v.md").read_text()


def _frame(n=10, **cols):
    base = {
        sc.EPISODE_ID: ["e1"] * n,
        sc.SCENARIO: ["D1"] * n,
        sc.TIME: np.arange(n) * 0.5 - 1.0,  # -1.0 .. 3.5 s
        sc.TRACK_POS: np.zeros(n),
        sc.SPEED_X: np.full(n, 50.0),
        "gear": np.ones(n),
        sc.ANGLE: np.zeros(n),
        sc.DAMAGE: np.zeros(n),
    }
    base.update(cols)
    df = pd.DataFrame(base)
    for c in sc.TRACK_FINDERS:
        df[c] = 20.0
    return df


def test_cleaning_rules_count_what_they_flag_and_drop():
    df = _frame()
    df.loc[6, sc.TRACK_POS] = 1.2  # off track
    df.loc[7, sc.TRACK_FINDERS] = -1.0  # finders at -1: off track too
    df.loc[4, sc.SPEED_X] = 2.0  # stuck
    df.loc[1, sc.SPEED_X] = 0.0  # still held at the grid: the start rule's, not stuck
    df.loc[8, sc.DAMAGE] = 500.0  # damaged: this and every later tick
    df.loc[9, sc.DAMAGE] = 0.0
    kept, rep = clean(df, CleanConfig(start_transient_s=1.0, damage_points=100))
    r = rep["rules"]
    assert r["start_transient"]["dropped"] == 4  # t = -1, -0.5, 0, 0.5
    assert r["off_track"]["dropped"] == 2
    assert r["stuck_reversing"] == {"flagged": 1, "dropped": 1, "dropped_by_scenario": {"D1": 1}}
    assert r["after_damage"]["flagged"] == 2 and r["after_damage"]["dropped"] == 2
    assert kept[sc.TIME].tolist() == [1.5]  # only t = 1.5 s survives every rule
    assert rep["rows_in"] == 10 and rep["rows_out"] == 1


def test_damage_rule_is_per_episode():
    a = _frame(4, **{sc.DAMAGE: [0.0, 200.0, 0.0, 0.0]})
    b = _frame(4)
    b[sc.EPISODE_ID] = "e2"
    kept, rep = clean(pd.concat([a, b], ignore_index=True), CleanConfig(start_transient_s=-5))
    assert rep["rules"]["after_damage"]["dropped"] == 3
    assert kept[sc.EPISODE_ID].tolist() == ["e1", "e2", "e2", "e2", "e2"]
