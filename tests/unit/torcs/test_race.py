"""Race files and the starting field (no simulator needed)."""

from pathlib import Path

import pytest

from pernn.errors import ConfigError
from pernn.torcs.config import GridConfig, ScenarioConfig
from pernn.torcs.race import (
    OUR_CAR,
    Driver,
    Race,
    Scenario,
    draw_field,
    make_race,
    race_xml,
    robot_xml,
)
from pernn.torcs.tracks import TrackInfo, attnum, attstr, read_params_xml, section

TRACK = TrackInfo("g-track-1", "road", Path("/nowhere/g-track-1.xml"))
TRAFFIC = Scenario("D2", laps=3, opponents=(2, 4), opponent_indices=(4, 5, 6, 7, 8))


def parse(text, tmp_path):
    path = tmp_path / "race.xml"
    path.write_text(text)
    return read_params_xml(path)


def test_race_xml_single_file_grid_and_drivers_in_order(tmp_path):
    race = Race("D2-g-track-1-s3-abc", TRACK, 3, (Driver("berniw", 5), OUR_CAR), GridConfig())
    root = parse(race_xml(race), tmp_path)
    assert root.get("name") == "D2-g-track-1-s3-abc"
    track = section(root, "Tracks/1")
    assert (attstr(track, "name"), attstr(track, "category")) == ("g-track-1", "road")
    quick = section(root, "Quick Race")
    assert attnum(quick, "laps") == 3
    assert attstr(quick, "type") == "race"
    assert attstr(quick, "display mode") == "results only"
    grid = section(root, "Quick Race/Starting Grid")
    assert attnum(grid, "rows") == 1  # single file: nobody shares a row
    assert attnum(grid, "distance to start") == 100
    assert attnum(grid, "distance between columns") == 50  # same-lane gap, >= 6 m avoids NaN
    drivers = section(root, "Drivers")
    assert attnum(drivers, "maximum number") == 2
    assert attstr(drivers, "focused module") == "pernnbot"
    listed = [
        (attstr(section(drivers, str(i)), "module"), attnum(section(drivers, str(i)), "idx"))
        for i in (1, 2)
    ]
    assert listed == [("berniw", 5), ("pernnbot", 0)]
    assert race.grid_slot == 1 and race.opponents == (Driver("berniw", 5),)


def test_grid_guards():
    with pytest.raises(ConfigError, match=">= 5 m"):
        GridConfig(distance_to_start_m=0)
    with pytest.raises(ConfigError, match=">= 10 m"):
        GridConfig(spacing_m=4)


def test_duplicate_driver_rejected():
    race = Race("r", TRACK, 1, (OUR_CAR, OUR_CAR))
    with pytest.raises(ConfigError, match="twice"):
        race_xml(race)


def test_draw_field_is_deterministic_per_seed_and_varies():
    fields = {seed: draw_field(TRAFFIC, seed) for seed in range(30)}
    assert draw_field(TRAFFIC, 7) == fields[7]
    for f in fields.values():
        assert f.count(OUR_CAR) == 1
        opponents = [d for d in f if d != OUR_CAR]
        assert 2 <= len(opponents) <= 4
        assert len(set(opponents)) == len(opponents)
        assert all(d.module == "berniw" and d.index in TRAFFIC.opponent_indices for d in opponents)
    assert len({len(f) for f in fields.values()}) > 1  # the count varies
    assert len({f.index(OUR_CAR) for f in fields.values()}) > 1  # and so does our slot
    assert draw_field(Scenario("D1"), 3) == (OUR_CAR,)


def test_scenario_from_config_and_noise_schedule():
    cfg = ScenarioConfig(episodes=3, laps=2, clean_episodes=1, steer_noise_std=0.05)
    sc = Scenario.from_config("D1", cfg)
    assert [sc.noise_std(k) for k in range(3)] == [0.0, 0.05, 0.05]
    with pytest.raises(ConfigError, match="only 1 opponent_indices"):
        Scenario("x", opponents=(1, 2), opponent_indices=(4,))
    with pytest.raises(ConfigError, match="laps"):
        Scenario("x", laps=0)


def test_make_race_and_robot_xml(tmp_path):
    race = make_race("n", TRACK, TRAFFIC, 11, GridConfig(100, 60))
    assert race.laps == 3 and race.grid.spacing_m == 60
    root = parse(robot_xml("car1-trb1"), tmp_path)
    assert attstr(section(root, "Robots/index/0"), "car name") == "car1-trb1"
