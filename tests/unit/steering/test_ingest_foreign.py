"""Logs of other groups through a source's column map (params ingest_torcs.sources[].columns):
other names, another order, a subset of the columns, with or without a header, and layouts
without the scenario or track folders. What a log lacks is absent (NaN, recorded per source),
and validation, cleaning and the features say what they cannot compute without it. Also the
incomplete (``.part``) and cut-short logs of a killed simulator.

The foreign logs are made from the real slices in tests/fixtures/torcs: the values must come
through unchanged."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pernn import io
from pernn.config import load_params
from pernn.errors import ConfigError, DataError
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering.clean import clean
from pernn.steering.config import CleanConfig, IngestConfig, SourceConfig, ValidateConfig
from pernn.steering.features import split_tables
from pernn.steering.ingest import ingest
from pernn.steering.validate import validate_table
from pernn.torcs import scr
from pernn.torcs.config import SCR_TRACK_ANGLES_DEG

from .conftest import FIXTURES, ingest_fixtures

EPISODE = FIXTURES / "D1" / "g-track-1" / "episode-000.csv"
# a course's logs: the controls, speed, track position, angle and the 19 finders, their names
COURSE_NAMES = {
    "Steering": "steering",
    " Acceleration": "throttle",
    "Braking": "brake_pedal",
    " SpeedX": "speed_kmh",
    "TrackPosition": "track_pos",
    "Angle": "Angle",  # the authors' name: found without a map entry
    **{c: f"rangefinder{k}" for k, c in enumerate(scr.TRACK)},  # 0-based, as their client
}
COURSE_MAP = {
    "steer": "steering",
    "accel": "throttle",
    "brake": "brake_pedal",
    "speedX": "speed_kmh",
    "trackPos": "track_pos",
    **{f"track_{k + 1}": f"rangefinder{k}" for k in range(19)},
}
RECORDED = ["angle", "speedX", *sc.TRACK_FINDERS, "trackPos", "accel", "brake", "steer"]


def course_log(path: Path, header: bool = True, reverse: bool = True) -> pd.DataFrame:
    """The real episode as a course's log: their names, (reversed) other order, a column of
    theirs we do not use first; returns the authors' frame it came from."""
    raw = scr.read_csv(EPISODE)
    out = raw[list(COURSE_NAMES)].rename(columns=COURSE_NAMES)
    if reverse:
        out = out[list(reversed(out.columns))]
    out.insert(0, "wall_clock", np.arange(len(out)) * 0.02)
    path.parent.mkdir(parents=True, exist_ok=True)
    out.to_csv(path, index=False, header=header, float_format="%.7g")
    return raw


def course_source(root: Path, **kw) -> SourceConfig:
    args = {"columns": COURSE_MAP, "scenario": "D1", "category": "road", **kw}
    return SourceConfig(root, **args)


def test_a_course_log_with_other_names_order_and_a_subset(tmp_path):
    root = tmp_path / "course"
    raw = course_log(root / "g-track-1" / "lap-one.csv")  # <track>/<any name>.csv
    table, report = ingest(IngestConfig((course_source(root),), workers=1))
    assert report["headers"] == {"mapped": 1} and report["rows"] == 120
    assert set(table[sc.EPISODE_ID]) == {"D1/g-track-1/000"}
    assert table[sc.SOURCE].iloc[0] == "g-track-1/lap-one.csv"
    assert table[sc.CATEGORY].iloc[0] == "road"
    for csv_name, canonical in sc.CSV_TO_CANONICAL.items():
        if canonical in RECORDED:  # every value through unchanged, in our columns
            np.testing.assert_array_equal(table[canonical], raw[csv_name], err_msg=canonical)
        else:  # absent: missing, never invented
            assert table[canonical].isna().all(), canonical
    # no lap clock: no race time either
    assert table[sc.TIME].isna().all() and table[sc.LAP].isna().all()
    absent = [c for c in sc.SCR_NAMES if c not in RECORDED] + [sc.TIME, sc.LAP]
    assert report["absent_columns"] == {str(root): absent}
    assert report["ignored_columns"] == {str(root): ["wall_clock"]}
    assert table.attrs[sc.ABSENT_ATTR] == {str(root): absent}
    out = io.write_parquet(table, tmp_path / "ingested.parquet")
    assert io.read_parquet(out).attrs == table.attrs  # the record travels with the table


def test_a_headerless_log_by_position_with_groups_and_skipped_fields(tmp_path):
    root = tmp_path / "nohead"
    raw = course_log(root / "episode-004.csv", header=False, reverse=False)  # no folders
    # their fields: wall_clock, steering, throttle, brake, speed, pos, Angle, 19 finders
    spec = (None, "steer", "accel", "brake", "speedX", "trackPos", "angle", "track")
    src = SourceConfig(root, columns=spec, scenario="D1", track="g-track-1")
    table, report = ingest(IngestConfig((src,), workers=1), categories={"g-track-1": "road"})
    assert report["headers"] == {"positional": 1}
    assert set(table[sc.EPISODE_ID]) == {"D1/g-track-1/004"}
    for csv_name, canonical in sc.CSV_TO_CANONICAL.items():
        if canonical in RECORDED:
            np.testing.assert_array_equal(table[canonical], raw[csv_name], err_msg=canonical)
        else:
            assert table[canonical].isna().all(), canonical
    assert "ignored_columns" not in report  # a skipped field is not a column of theirs


def test_an_empty_map_reads_the_authors_logs_exactly_as_without_one(ingested, tmp_path):
    table, report = ingest(IngestConfig((SourceConfig(FIXTURES, columns={}),), workers=1))
    want, _ = ingested
    assert report["headers"] == {"mapped": 3} and "absent_columns" not in report
    pd.testing.assert_frame_equal(table, want)
    assert table.attrs == {}


def test_the_projects_own_logs_keep_their_report(ingested):
    _, report = ingested  # no map: nothing absent, ignored or skipped is reported
    assert set(report) == {"files", "rows", "tracks", "headers", "by_scenario", "by_category"}


def test_a_lap_clock_without_last_lap_time_gives_the_first_lap_only(tmp_path):
    raw = scr.read_csv(FIXTURES / "D1" / "dirt-1" / "episode-001.csv")
    lap = raw[" CurrentLapTime"].to_numpy().copy()
    lap[60:] -= lap[60] + 0.01  # a lap completes at row 60: the lap clock restarts
    log = pd.DataFrame({"t": lap, "steering": raw["Steering"]})
    root = tmp_path / "clock"
    (root / "D1" / "dirt-1").mkdir(parents=True)
    log.to_csv(root / "D1" / "dirt-1" / "run.csv", index=False)
    src = SourceConfig(root, columns={"curLapTime": "t", "steer": "steering"}, category="dirt")
    table, report = ingest(IngestConfig((src,), workers=1))
    np.testing.assert_array_equal(table[sc.TIME][:60], lap[:60])  # exactly the lap clock
    assert table[sc.TIME][60:].isna().all()  # the finished lap's time is unknown
    assert table[sc.LAP].tolist() == [0] * 60 + [1] * 60
    assert sc.TIME not in report["absent_columns"][str(root)]
    assert "lastLapTime" in report["absent_columns"][str(root)]


def test_map_errors_name_the_key_or_the_file(tmp_path):
    root = tmp_path / "course"
    course_log(root / "g-track-1" / "a.csv")
    bad = {**COURSE_MAP, "speed": "speed_kmh"}
    with pytest.raises(ConfigError, match=r"ingest_torcs.sources\[0\].columns: unknown names"):
        ingest(IngestConfig((course_source(root, columns=bad),), workers=1))
    with pytest.raises(ConfigError, match="file columns mapped twice"):
        ingest(IngestConfig((course_source(root, columns={"steer": "x", "brake": "x"}),)))
    with pytest.raises(ConfigError, match="unknown name 'finders'"):
        ingest(IngestConfig((course_source(root, columns=("finders",)),), workers=1))
    with pytest.raises(
        DataError,
        match=r"a.csv: column 'steer_cmd' \(ingest_torcs.sources\[0\].columns.steer\) is not in "
        "the header",
    ):
        ingest(IngestConfig((course_source(root, columns={"steer": "steer_cmd"}),), workers=1))
    course_log(root / "g-track-1" / "a.csv", header=False)
    with pytest.raises(DataError, match="a.csv: no header line"):
        ingest(IngestConfig((course_source(root),), workers=1))
    with pytest.raises(DataError, match=r"a.csv: rows have 26 fields, .*columns lists 3"):
        ingest(IngestConfig((course_source(root, columns=("steer", None, "angle")),)))


def test_without_a_map_a_foreign_header_is_refused_with_the_hint(tmp_path):
    root = tmp_path / "course"
    course_log(root / "D1" / "g-track-1" / "episode-000.csv")
    with pytest.raises(
        DataError, match=r"header does not name .*ingest_torcs.sources\[\].columns"
    ):
        ingest(IngestConfig((SourceConfig(root),), workers=1), categories={"g-track-1": "road"})


def test_a_manifest_that_disagrees_with_the_source_category(tmp_path):
    root = tmp_path / "raw"
    shutil.copytree(FIXTURES, root, ignore=shutil.ignore_patterns("*.py"))
    src = SourceConfig(root, category="road")  # the manifest says dirt-1 is dirt
    with pytest.raises(DataError, match="the manifest says category 'dirt'"):
        ingest(IngestConfig((src,), workers=1))


@pytest.fixture
def course_table(tmp_path):
    root = tmp_path / "course"
    course_log(root / "g-track-1" / "lap-one.csv")
    return ingest(IngestConfig((course_source(root),), workers=1))[0], root


def test_validation_names_the_absent_columns_and_their_source(course_table):
    table, root = course_table
    rep = validate_table(table, ValidateConfig(), "ingested.parquet")
    first = rep.critical_failures[0]
    assert first.id == "columns.recorded" and first.unexpected_count == 120
    assert first.column == (
        "time_s, lap, curLapTime, damage, distFromStart, distRaced, fuel, gear, lastLapTime, "
        "opponents_1..36, racePos, rpm, speedY, speedZ, wheelSpinVel_1..4, z, clutch, gear_cmd"
    )
    assert first.examples == [str(root)]
    with pytest.raises(DataError, match=r"columns.recorded failed \(120 rows, e.g. .*course\)"):
        from pernn.checks import raise_on_critical

        raise_on_critical(rep)


def test_the_projects_logs_pass_the_recorded_check(table):
    rep = validate_table(table, ValidateConfig(), "fixtures")
    check = next(c for c in rep.checks if c.id == "columns.recorded")
    assert check.success and check.column is None
    assert rep.to_dict()["table_digest"] == rep.table_digest and len(rep.table_digest) == 64


def test_cleaning_names_the_rules_it_cannot_apply(course_table):
    table, root = course_table
    with pytest.raises(DataError) as exc:
        clean(table, CleanConfig())
    assert str(exc.value) == (
        "clean_torcs cannot apply the rules start_transient, stuck_reversing, after_damage "
        f"without time_s, gear, damage, which these logs did not record (e.g. {root}); "
        "expected logs that record them (map their columns in ingest_torcs.sources[].columns), "
        "or leave such logs out"
    )


def test_a_column_missing_in_one_file_is_named_by_file_without_the_ingest_record(table):
    table.loc[table[sc.EPISODE_ID] == "D2/dirt-1/000", "damage"] = np.nan
    with pytest.raises(DataError, match=r"after_damage without damage.*e.g. D2/dirt-1/episode"):
        clean(table, CleanConfig())


SPLIT: scfg.SplitConfig = scfg.load("split_steering", scfg.SplitConfig, load_params())


def test_features_name_what_they_cannot_compute(course_table):
    table, root = course_table
    with pytest.raises(DataError) as exc:
        split_tables(table, SPLIT, SCR_TRACK_ANGLES_DEG)
    msg = str(exc.value)
    assert msg.startswith(
        "split_steering cannot compute the model inputs (split_steering.features), the "
        "empty_road mask, the scenario categories (split_steering.categories) without "
        "opponents_1..36, rpm, speedY, speedZ, wheelSpinVel_1..4, which these logs did not "
        f"record (e.g. {root})"
    )


def test_features_refuse_missing_values_in_model_inputs(table):
    table.loc[[5, 7], "rpm"] = np.nan
    with pytest.raises(DataError, match=r"column rpm: missing values in model inputs \(2 rows"):
        split_tables(table, SPLIT, SCR_TRACK_ANGLES_DEG)


def test_incomplete_part_logs_are_skipped_and_counted(tmp_path, caplog):
    root = tmp_path / "raw"
    shutil.copytree(FIXTURES, root, ignore=shutil.ignore_patterns("*.py"))
    part = root / "D2" / "dirt-1" / "episode-001.csv.part"
    lines = EPISODE.read_text().splitlines()
    part.write_text("\n".join(lines[:50]) + "\n" + lines[50][:40])  # killed mid-line
    with caplog.at_level(logging.WARNING, logger="pernn.steering.ingest"):
        table, report = ingest_fixtures(root)
    assert report["files"] == 3 and len(table) == 360
    assert report["incomplete"] == {"files": 1, "skipped": [str(part)]}
    assert f"{part}: an incomplete episode" in caplog.text


def test_a_cut_log_without_part_name_is_refused_with_file_and_line(tmp_path):
    root = tmp_path / "raw"
    shutil.copytree(FIXTURES, root, ignore=shutil.ignore_patterns("*.py"))
    f = root / "D2" / "dirt-1" / "episode-000.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[:80]) + "\n" + lines[80][:25])
    with pytest.raises(DataError, match=rf"{f}: line 81 is cut short: \d+ of 79 fields"):
        ingest_fixtures(root)


def test_header_only_and_empty_logs_in_a_source(tmp_path):
    root = tmp_path / "raw"
    shutil.copytree(FIXTURES, root, ignore=shutil.ignore_patterns("*.py"))
    f = root / "D1" / "dirt-1" / "episode-001.csv"
    f.write_text(scr.HEADER + "\n")
    with pytest.raises(DataError, match=r"episode-001.csv: no data rows \(only a header\)"):
        ingest_fixtures(root)
    f.write_text("")
    with pytest.raises(DataError, match=r"episode-001.csv: empty file \(0 bytes\)"):
        ingest_fixtures(root)


def test_only_part_files_is_no_episode(tmp_path):
    d = tmp_path / "raw" / "D1" / "g-track-1"
    d.mkdir(parents=True)
    (d / "episode-000.csv.part").write_text(scr.HEADER + "\n")
    with pytest.raises(DataError, match=r"no episode files \(1 incomplete .part files skipped"):
        ingest_fixtures(tmp_path / "raw")


def test_the_stage_reads_a_foreign_source_from_params_and_writes_the_record(tmp_path):
    from pernn.steering.stages import run_ingest

    root = tmp_path / "course"
    course_log(root / "g-track-1" / "lap-one.csv")
    params = load_params()
    params["ingest_torcs"] = {
        "sources": [
            {"path": str(FIXTURES), "format": "scr_csv"},
            {
                "path": str(root),
                "format": "scr_csv",
                "columns": COURSE_MAP,
                "scenario": "D2",  # D2/g-track-1/000 does not clash with the fixtures
                "category": "road",
            },
        ],
        "workers": 2,
    }
    out, report = tmp_path / "ingested.parquet", tmp_path / "ingest.json"
    result = run_ingest(params, out, report)
    written = io.read_json(report)
    assert written["files"] == 4 and written["headers"] == {"exact": 3, "mapped": 1}
    absent = written["absent_columns"]
    assert list(absent) == [str(root)] and "opponents_36" in absent[str(root)]
    assert written["ignored_columns"] == {str(root): ["wall_clock"]}
    assert result["rows"] == 480
    table = io.read_parquet(out)
    assert table.attrs[sc.ABSENT_ATTR] == absent
    own = table[table[sc.SOURCE].astype(str).str.startswith("D1/")]
    assert not own[sc.SCR_NAMES].isna().any().any()  # our logs: every column recorded
