"""A small collection run (one short track, D1 and D2) writes valid logs and a manifest; the
stage script does the same through DVC's command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest

from pernn.config import PROJECT_ROOT
from pernn.torcs import scr
from pernn.torcs.collect import MANIFEST, collect, expert_table, summary
from pernn.torcs.config import CollectConfig, ScenarioConfig

pytestmark = pytest.mark.torcs

TRACK = "mixed-1"  # 1 km, the shortest track


def small_config(out_dir) -> CollectConfig:
    return CollectConfig(
        out_dir=out_dir,
        tracks=(TRACK,),
        seed=10,
        workers=2,
        max_time_s=300,
        scenarios={
            "D1": ScenarioConfig(episodes=2, laps=1, clean_episodes=1, steer_noise_std=0.05),
            "D2": ScenarioConfig(
                episodes=1, laps=1, opponents=(2, 2), opponent_indices=(4, 5), clean_episodes=1
            ),
        },
    )


def test_collection_writes_logs_and_manifest(torcs_cfg, tmp_path):
    out = tmp_path / "torcs"
    manifest = collect(small_config(out), torcs_cfg, progress=False)
    on_disk = pd.read_csv(out / MANIFEST, keep_default_na=False)
    assert len(on_disk) == len(manifest) == 3
    expected_cols = {"track", "category", "scenario", "seed", "laps", "ticks", "status", "reason"}
    assert expected_cols | {"damage", "distance_m", "file"} <= set(on_disk.columns)
    assert list(on_disk["scenario"]) == ["D1", "D1", "D2"]
    assert list(on_disk["seed"]) == [10, 11, 10]
    assert set(on_disk["track"]) == {TRACK} and set(on_disk["category"]) == {"dirt"}
    assert list(on_disk["steer_noise_std"]) == [0.0, 0.05, 0.0]
    assert on_disk.loc[0, "status"] == "finished" and on_disk.loc[0, "laps"] == 1
    d2 = on_disk.iloc[2]
    assert d2["drivers"].count("berniw") == 2 and "pernnbot 0" in d2["drivers"]
    for row in on_disk.itertuples():
        path = out / row.file
        assert path.parent == out / row.scenario / TRACK
        log = scr.read_csv(path)
        assert len(log) == row.ticks > 1000
        assert path.read_text().splitlines()[0] == scr.HEADER
    d2_log = scr.read_csv(out / d2["file"])
    assert (d2_log[scr.OPPONENTS].min(axis=1) < 200).mean() > 0.5  # traffic is seen
    assert not list(tmp_path.glob(".torcs.*"))  # the atomic build folder is gone
    s = summary(on_disk, 10.0)
    assert s["episodes"] == 3 and s["failed"] == 0
    assert s["D1"]["expert_clean_tracks"] == 1 and s["D1"]["tracks"] == 1
    table = expert_table(on_disk)
    assert list(table["track"]) == [TRACK] and table["laps"].iloc[0] == 1


def test_stage_script(torcs_cfg, tmp_path):
    params = tmp_path / "params.yaml"
    import yaml

    data = yaml.safe_load((PROJECT_ROOT / "params.yaml").read_text())
    data["torcs"]["local_dir"] = str(torcs_cfg.local_dir)
    data["collect_torcs"].update(
        tracks=[TRACK], scenarios={"D1": {"episodes": 1, "laps": 1, "opponents": [0, 0]}}
    )
    params.write_text(yaml.safe_dump(data))
    out, report = tmp_path / "raw", tmp_path / "report.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(PROJECT_ROOT / "pipelines" / "collect_torcs.py"),
            str(out),
            str(report),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics = json.loads(report.read_text())
    assert metrics["episodes"] == 1 and metrics["D1"]["by_status"] == {"finished": 1}
    assert (out / "D1" / TRACK / "episode-000.csv").exists()
