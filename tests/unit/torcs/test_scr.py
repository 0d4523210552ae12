"""The SCR-style CSV layout: exact header names, writer/reader round trip."""

import numpy as np
import pandas as pd
import pytest

from pernn.errors import DataError
from pernn.torcs import scr


def test_columns_are_the_authors_79_with_their_spaces():
    c = scr.COLUMNS
    assert len(c) == 79 and len(set(c)) == 79
    assert c[:9] == [
        "Angle",
        " CurrentLapTime",
        " Damage",
        " DistanceFromStart",
        " DistanceCovered",
        " FuelLevel",
        " Gear",
        " LastLapTime",
        " Opponent_1",
    ]
    assert c[9] == "Opponent_2" and c[43] == "Opponent_36"
    assert c[44:50] == ["RacePosition", " RPM", " SpeedX", " SpeedY", " SpeedZ", " Track_1"]
    assert c[50] == "Track_2" and c[67] == "Track_19" and c[68] == "TrackPosition"
    assert c[69:74] == [
        " WheelSpinVelocity_1",
        "WheelSpinVelocity_2",
        "WheelSpinVelocity_3",
        "WheelSpinVelocity_4",
        "Z",
    ]
    assert c[74:] == [" Acceleration", "Braking", "Clutch", "Gear", "Steering"]
    assert scr.HEADER.startswith("Angle, CurrentLapTime, Damage,")


def test_sensor_slices_cover_the_74_sensor_columns():
    covered = []
    for i, n in scr.SENSORS.values():
        covered.extend(range(i, i + n))
    assert covered == list(range(scr.N_SENSORS))
    assert list(scr.ACTIONS.values()) == list(range(74, 79))
    assert len(scr.PAPER_FEATURES) == 65
    assert scr.PAPER_FEATURES[:2] == [" Opponent_1", "Opponent_2"]
    assert scr.PAPER_FEATURES[55:58] == ["TrackPosition", "Angle", " RPM"]


def rows(n=5, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 79)) * 100
    v[:, 6] = rng.integers(-1, 7, n)  # gear sensor
    v[:, 44] = 1
    v[:, 77] = rng.integers(-1, 7, n)  # gear command
    return v


def test_write_read_round_trip(tmp_path):
    v = rows()
    path = scr.write_csv(v, tmp_path / "ep.csv")
    text = path.read_text().splitlines()
    assert text[0] == scr.HEADER
    assert text[1].split(",")[6] == str(int(v[0, 6]))  # integers written as such
    df = scr.read_csv(path)
    assert list(df.columns) == scr.COLUMNS
    np.testing.assert_allclose(df.to_numpy(), v, rtol=1e-6)
    # rewriting what was read gives the same bytes (%.7g is stable)
    again = scr.write_csv(df, tmp_path / "again.csv")
    assert again.read_text() == path.read_text()


def test_read_without_header_and_with_a_short_header(tmp_path):
    v = rows(3)
    body = scr.format_rows(v)
    (tmp_path / "nohead.csv").write_text(body)
    df = scr.read_csv(tmp_path / "nohead.csv")
    np.testing.assert_allclose(df.to_numpy(), v, rtol=1e-6)
    # some SCR logs name fewer columns than each row has: mapped by position
    (tmp_path / "short.csv").write_text("angle,trackPos,track\n" + body)
    np.testing.assert_allclose(scr.read_csv(tmp_path / "short.csv").to_numpy(), v, rtol=1e-6)
    (tmp_path / "other.csv").write_text(",".join(f"c{i}" for i in range(79)) + "\n" + body)
    df = scr.read_csv(tmp_path / "other.csv")  # 79 other names: mapped by position
    assert list(df.columns) == scr.COLUMNS and len(df) == 3


def test_bad_files(tmp_path):
    with pytest.raises(DataError, match="not found"):
        scr.read_csv(tmp_path / "missing.csv")
    (tmp_path / "narrow.csv").write_text(scr.HEADER + "\n1,2,3\n")
    with pytest.raises(DataError, match="rows have 3 fields"):
        scr.read_csv(tmp_path / "narrow.csv")
    with pytest.raises(DataError, match="79 columns"):
        scr.format_rows(np.zeros((2, 10)))


def test_rename_clean_and_sensors_of():
    df = pd.DataFrame(rows(2), columns=scr.COLUMNS)
    clean = scr.rename_clean(df)
    assert "GearSensor" in clean.columns and "Gear" in clean.columns
    assert clean.columns.is_unique
    s = scr.sensors_of(rows(1)[0])
    assert s["track"].shape == (19,) and isinstance(s["angle"], float)
