"""SCR sensors from the real simulator against independent geometry parsed from the track XML.

The car pose is taken relative to the track (distFromStart, trackPos, angle), the Python
model (pernn.torcs.tracks) rebuilds the main track from the XML and casts the rays itself."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pernn.torcs import scr
from pernn.torcs.episode import run_episode
from pernn.torcs.policies import CentreLine, Hold
from pernn.torcs.race import OUR_CAR, Scenario, draw_field
from pernn.torcs.tracks import STR, get_track, installed_tracks, track_geometry

pytestmark = pytest.mark.torcs

TRACK_IDX = scr.SENSORS["track"][0]
OPP_IDX = scr.SENSORS["opponents"][0]


def geometry(cfg, name):
    return track_geometry(get_track(name, cfg.system.data_dir).xml)


def expected_finders(g, row, angles_deg):
    """Python ray cast of every finder from the car's track-relative pose."""
    s, tp, angle = row[3], row[68], row[0]
    x, y, h = g.pose(s, tp * g.width / 2)
    heading = h - angle  # angle = track axis - car heading
    return np.array([g.raycast(x, y, heading - math.radians(a)) for a in angles_deg])


def first_tick(cfg, track, **kw):
    ep = run_episode(track, Hold(), "empty", 0, max_time=0.2, cfg=cfg, **kw)
    assert ep.status.label == "max time", ep.reason
    return ep, ep.values[0]


def test_at_the_start_line_finders_match_half_width_and_track_pos(torcs_cfg):
    g = geometry(torcs_cfg, "aalborg")
    grid_s = g.total_length - torcs_cfg.grid.distance_to_start_m
    assert g.kind[g.index_at(grid_s)] == STR and g.kind[g.index_at(grid_s - 10)] == STR
    _, row = first_tick(torcs_cfg, "aalborg")
    tp, angle = row[68], row[0]
    assert abs(tp) < 0.01  # single-file grid: on the centre line
    assert abs(angle) < 2e-3  # aligned with the track axis on a straight
    assert row[3] == pytest.approx(grid_s, abs=0.5)
    left, right = row[TRACK_IDX], row[TRACK_IDX + 18]  # -90 deg is index 0 (left)
    assert left == pytest.approx(g.width / 2 * (1 - tp), abs=0.02)
    assert right == pytest.approx(g.width / 2 * (1 + tp), abs=0.02)
    assert left + right == pytest.approx(g.width, abs=0.02)
    assert row[TRACK_IDX + 9] == 200.0  # 280 m of straight ahead: clipped at the range


def test_straight_ahead_finder_matches_the_distance_to_the_next_bend(torcs_cfg):
    g = geometry(torcs_cfg, "forza")
    _, row = first_tick(torcs_cfg, "forza")
    bend = g.next_bend(row[3])
    assert 10 < bend < 100  # the grid spot is a short straight before a bend
    j = g.index_at(row[3] + bend + 0.1)
    r = g.radius[j]
    ahead = row[TRACK_IDX + 9]
    # the ray leaves the straight into the bend and hits its outer edge:
    # bend < range <= bend + sqrt((r + w/2)^2 - r^2) for a constant-radius bend
    assert bend < ahead <= bend + math.sqrt((r + g.width / 2) ** 2 - r**2) + 0.5
    expected = expected_finders(g, row, torcs_cfg.sensors.track_angles_deg)
    # grazing rays amplify cm-level edge differences: 5 cm plus 0.1 % of the range
    np.testing.assert_allclose(row[TRACK_IDX : TRACK_IDX + 19], expected, atol=0.05, rtol=1e-3)


@pytest.mark.parametrize("track", ["alpine-1", "michigan", "dirt-3"])
def test_finders_while_driving_match_the_xml_geometry(torcs_cfg, track):
    g = geometry(torcs_cfg, track)
    ep = run_episode(track, CentreLine(70), "empty", 0, max_distance=1200, cfg=torcs_cfg)
    assert ep.status.label == "max distance", ep.reason
    rows = ep.values[::10]
    rows = rows[np.abs(rows[:, 68]) < 0.95]
    assert len(rows) > 100
    got = rows[:, TRACK_IDX : TRACK_IDX + 19]
    want = np.array([expected_finders(g, r, torcs_cfg.sensors.track_angles_deg) for r in rows])
    err = np.abs(got - want)
    assert np.median(err) < 0.01
    assert np.percentile(err, 99) < 0.1
    assert err.max() < 0.5
    # on straights, away from their ends, the +-90 deg finders span the width (over cos angle)
    on_straight = [
        i
        for i, r in enumerate(rows)
        if g.kind[g.index_at(r[3])] == STR
        and g.next_bend(r[3]) > 15
        and g.kind[g.index_at(r[3] - 15)] == STR
    ]
    assert on_straight
    for i in on_straight:
        r = rows[i]
        c = math.cos(r[0])
        assert r[TRACK_IDX] * c == pytest.approx(g.width / 2 * (1 - r[68]), abs=0.05)
        assert r[TRACK_IDX + 18] * c == pytest.approx(g.width / 2 * (1 + r[68]), abs=0.05)
    # units and signs: speed in km/h matches the distance covered
    dt = np.diff(ep.values[:, 79])
    ds = np.diff(ep.values[:, 4])
    moving = (dt > 0) & (ep.values[1:, 46] > 20)
    speed_kmh = ds[moving] / dt[moving] * 3.6
    assert np.median(speed_kmh / ep.values[1:, 46][moving]) == pytest.approx(1.0, abs=0.03)


def test_track_lengths_agree_with_torcs_on_every_track(torcs_cfg):
    tracks = installed_tracks(torcs_cfg.system.data_dir)
    assert len(tracks) == 38
    for name, info in tracks.items():
        ep = run_episode(name, Hold(), "empty", 0, max_time=0.0, cfg=torcs_cfg)
        assert ep.status.label == "max time", (name, ep.reason)
        g = track_geometry(info.xml)
        assert ep.track_length_m == pytest.approx(g.total_length, abs=0.05), name
        if not g.own_grid:  # the grid spot is distance_to_start before the line
            grid_s = g.total_length - torcs_cfg.grid.distance_to_start_m
            assert ep.values[0, 3] == pytest.approx(grid_s, abs=0.5), name


def test_opponent_sensors_see_the_cars_ahead_and_behind(torcs_cfg):
    g = geometry(torcs_cfg, "e-track-3")
    for back in range(100, 201, 10):  # the whole grid is on one straight
        assert g.kind[g.index_at(g.total_length - back)] == STR
    scenario = Scenario("grid", laps=1, opponents=(2, 2), opponent_indices=(4, 5))
    seed = next(s for s in range(100) if draw_field(scenario, s).index(OUR_CAR) == 1)
    ep = run_episode("e-track-3", Hold(), scenario, seed, max_time=0.2, cfg=torcs_cfg)
    assert ep.grid_slot == 1 and ep.status.label == "max time", ep.reason
    opp = ep.values[0, OPP_IDX : OPP_IDX + 36]
    spacing = torcs_cfg.grid.spacing_m
    # sector i covers [-180 + 10 i, -170 + 10 i) deg clockwise: 17/18 ahead, 0/35 behind
    assert min(opp[17], opp[18]) == pytest.approx(spacing, abs=0.5)
    assert min(opp[0], opp[35]) == pytest.approx(spacing, abs=0.5)
    others = np.delete(opp, [0, 17, 18, 35])
    assert np.all(others == 200.0)
    assert ep.values[0, 44] == 2  # racePos: second on the grid


def test_configurable_finder_angles(torcs_cfg):
    angles = tuple(
        float(a)
        for a in (
            -45,
            -19,
            -12,
            -7,
            -4,
            -2.5,
            -1.7,
            -1,
            -0.5,
            0,
            0.5,
            1,
            1.7,
            2.5,
            4,
            7,
            12,
            19,
            45,
        )
    )
    cfg = dataclasses.replace(
        torcs_cfg, sensors=dataclasses.replace(torcs_cfg.sensors, track_angles_deg=angles)
    )
    g = geometry(cfg, "forza")
    _, row = first_tick(cfg, "forza")
    np.testing.assert_allclose(
        row[TRACK_IDX : TRACK_IDX + 19], expected_finders(g, row, angles), atol=0.05, rtol=1e-3
    )
