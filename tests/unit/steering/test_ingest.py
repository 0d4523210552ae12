"""ingest_torcs on real CSV slices (the authors' exact header), header variants, the race
clock, bridge logs, and bad input refused with a message naming the file."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from pernn.errors import DataError
from pernn.steering import columns as sc
from pernn.steering.config import IngestConfig, SourceConfig
from pernn.steering.ingest import (
    BRIDGE_EXTRAS,
    bridge_frame,
    header_kind,
    ingest,
    race_time,
    write_bridge_log,
)
from pernn.torcs import scr
from pernn.torcs.bridge import Status
from pernn.torcs.episode import EpisodeLog

from .conftest import FIXTURES, ingest_fixtures


def test_csv_headers_map_to_canonical_names_with_leading_spaces_kept():
    assert scr.COLUMNS[1] == " CurrentLapTime" and scr.COLUMNS[9] == "Opponent_2"
    assert sc.CSV_TO_CANONICAL[" CurrentLapTime"] == "curLapTime"
    assert sc.CSV_TO_CANONICAL[" Opponent_1"] == "opponents_1"
    assert sc.CSV_TO_CANONICAL["Opponent_36"] == "opponents_36"
    assert sc.CSV_TO_CANONICAL[" Track_1"] == "track_1"
    assert sc.CSV_TO_CANONICAL[" Gear"] == "gear" and sc.CSV_TO_CANONICAL["Gear"] == "gear_cmd"
    assert sc.CSV_TO_CANONICAL["Steering"] == "steer"
    assert sc.INDEX["track_10"] == 58 and sc.INDEX["steer"] == 78


def test_real_slices_become_one_table_with_ids_and_race_time(ingested):
    table, report = ingested
    assert report["files"] == 3 and report["rows"] == 360
    assert report["headers"] == {"exact": 3}
    assert report["by_scenario"]["D1"] == {"rows": 240, "episodes": 2, "tracks": 2}
    assert set(table[sc.EPISODE_ID]) == {"D1/g-track-1/000", "D1/dirt-1/001", "D2/dirt-1/000"}
    assert list(table.columns[: len(sc.ID_COLUMNS)]) == list(sc.ID_COLUMNS)
    assert set(sc.SCR_NAMES) <= set(table.columns)
    g = table[table[sc.EPISODE_ID] == "D1/g-track-1/000"]
    assert g[sc.TICK].tolist() == list(range(120))
    assert g[sc.TIME].iloc[0] == pytest.approx(-0.982)  # the held grid starts at t < 0
    assert (np.diff(g[sc.TIME]) > 0).all()
    assert g[sc.CATEGORY].iloc[0] == "road"
    noise = table.groupby(sc.EPISODE_ID, observed=True)[sc.NOISE].first().to_dict()
    assert noise == {"D1/dirt-1/001": 0.05, "D1/g-track-1/000": 0.0, "D2/dirt-1/000": 0.0}
    raw = scr.read_csv(FIXTURES / "D2/dirt-1/episode-000.csv")
    d2 = table[table[sc.EPISODE_ID] == "D2/dirt-1/000"]
    np.testing.assert_array_equal(d2["steer"].to_numpy(), raw["Steering"].to_numpy())
    np.testing.assert_array_equal(d2["opponents_17"].to_numpy(), raw["Opponent_17"].to_numpy())


def test_race_time_adds_completed_laps():
    cur = np.array([10.0, 10.02, 0.004, 0.024, 0.044])
    last = np.array([0.0, 0.0, 10.03, 10.03, 10.03])
    t, lap = race_time(cur, last)
    np.testing.assert_allclose(t, [10.0, 10.02, 10.034, 10.054, 10.074])
    assert lap.tolist() == [0, 0, 1, 1, 1]


def _copy_fixtures(tmp_path):
    root = tmp_path / "raw"
    shutil.copytree(FIXTURES, root, ignore=shutil.ignore_patterns("*.py"))
    return root


def test_stripped_and_missing_headers_are_read_by_position(tmp_path):
    root = _copy_fixtures(tmp_path)
    f = root / "D1/g-track-1/episode-000.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join([",".join(c.strip() for c in scr.COLUMNS), *lines[1:]]) + "\n")
    g = root / "D2/dirt-1/episode-000.csv"
    g.write_text("\n".join(g.read_text().splitlines()[1:]) + "\n")
    assert header_kind(scr.read_raw(f)) == "stripped"
    assert header_kind(scr.read_raw(g)) == "none"
    table, report = ingest_fixtures(root)
    assert report["headers"] == {"exact": 1, "stripped": 1, "none": 1}
    assert len(table) == 360


def test_a_header_naming_other_columns_is_refused(tmp_path):
    root = _copy_fixtures(tmp_path)
    f = root / "D1/g-track-1/episode-000.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join([lines[0].replace("Steering", "Steer"), *lines[1:]]) + "\n")
    with pytest.raises(DataError, match=r"episode-000.csv: header does not name.*'Steer'"):
        ingest_fixtures(root)


def test_missing_columns_are_refused_naming_the_file(tmp_path):
    root = _copy_fixtures(tmp_path)
    f = root / "D1/dirt-1/episode-001.csv"
    lines = [",".join(line.split(",")[:-1]) for line in f.read_text().splitlines()]
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"episode-001.csv: header .* missing \['Steering'\]"):
        ingest_fixtures(root)
    f.write_text("\n".join(lines[1:]) + "\n")  # no header: mapped by position, if 79 fields
    with pytest.raises(DataError, match="episode-001.csv: rows have 78 fields; expected 79"):
        ingest_fixtures(root)


def test_unknown_track_category_without_manifest_or_torcs(tmp_path):
    root = _copy_fixtures(tmp_path)
    (root / "manifest.csv").unlink()
    with pytest.raises(DataError, match="unknown track category for 'dirt-1'"):
        ingest_fixtures(root)


def test_no_files(tmp_path):
    (tmp_path / "raw").mkdir()
    with pytest.raises(DataError, match="no episode files"):
        ingest_fixtures(tmp_path / "raw")


def test_bridge_logs_are_ingested_beside_csvs(tmp_path):
    raw = scr.read_csv(FIXTURES / "D1/g-track-1/episode-000.csv").to_numpy()
    n = len(raw)
    extras = np.column_stack(
        [np.arange(n) * 0.02 - 1.0, np.zeros(n), np.zeros((n, 3)), raw[:, 74:79]]
    )
    ep = EpisodeLog("g-track-1", "road", "B1", 0, 0, 1, "pernnbot 0", 0, Status.FINISHED, "")
    ep.values = np.hstack([raw, extras])
    path = write_bridge_log(ep, tmp_path / "bridge" / "B1" / "g-track-1" / "episode-000.parquet")
    frame = pd.read_parquet(path)
    assert list(frame.columns) == [*sc.SCR_NAMES, *BRIDGE_EXTRAS]
    cfg = IngestConfig(
        (SourceConfig(FIXTURES), SourceConfig(tmp_path / "bridge", "bridge")), workers=1
    )
    with pytest.raises(DataError, match="unknown track category"):
        ingest(cfg, data_dir=None)  # a bridge log has no manifest: the category comes from TORCS
    table, report = ingest(cfg, data_dir=None, categories={"g-track-1": "road"})
    b = table[table[sc.FORMAT] == "bridge"]
    assert len(b) == n and report["files"] == 4
    np.testing.assert_allclose(b[sc.TIME].to_numpy(), np.arange(n) * 0.02 - 1.0)
    np.testing.assert_array_equal(b["track_10"].to_numpy(), raw[:, 58])
    with pytest.raises(DataError, match="89 columns"):
        bridge_frame(np.zeros((3, 79)))


def test_the_same_episode_from_two_sources_is_refused(tmp_path):
    root = _copy_fixtures(tmp_path)
    cfg = IngestConfig((SourceConfig(FIXTURES), SourceConfig(root)), workers=1)
    with pytest.raises(DataError, match="same episode id comes from several files"):
        ingest(cfg, data_dir=None)
