"""Splits by track (never by row, no track in two splits), heuristic labels from the configured
finder angles, masks, and the paper's scenario categories with the explicit 1-based mapping."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from pernn.config import load_params
from pernn.errors import ConfigError
from pernn.steering import columns as sc
from pernn.steering import config as scfg
from pernn.steering.features import (
    assign_splits,
    categorise,
    heuristic_labels,
    split_tables,
)
from pernn.torcs import scr
from pernn.torcs.config import SCR_TRACK_ANGLES_DEG
from pernn.torcs.tracks import CATEGORIES

PARAMS = load_params()
CFG: scfg.SplitConfig = scfg.load("split_steering", scfg.SplitConfig, PARAMS)
NARROW = (-45, -19, -12, -7, -4, -2.5, -1.7, -1, -0.5, 0, 0.5, 1, 1.7, 2.5, 4, 7, 12, 19, 45)


def installed_like() -> dict[str, str]:
    """The 38 tracks of TORCS 1.3.7 by category (names as installed)."""
    road = [
        "aalborg", "alpine-1", "alpine-2", "brondehach", "corkscrew", "e-track-1", "e-track-2",
        "e-track-3", "e-track-4", "e-track-6", "eroad", "forza", "g-track-1", "g-track-2",
        "g-track-3", "ole-road-1", "ruudskogen", "spring", "street-1", "wheel-1", "wheel-2",
    ]  # fmt: skip
    dirt = [*(f"dirt-{i}" for i in range(1, 7)), "mixed-1", "mixed-2"]
    oval = [*(f"{c}-speedway" for c in "abcdefg"), "e-track-5", "michigan"]
    assert set(CATEGORIES) == {"road", "dirt", "oval"}
    return {
        **dict.fromkeys(road, "road"),
        **dict.fromkeys(dirt, "dirt"),
        **dict.fromkeys(oval, "oval"),
    }


def test_configured_splits_are_disjoint_by_track_with_the_paper_set_sizes():
    split, sets = assign_splits(installed_like(), CFG)
    by = {s: {t for t, v in split.items() if v == s} for s in ("train", "val", "test")}
    assert by["train"] & by["val"] == set() and by["train"] & by["test"] == set()
    assert by["val"] & by["test"] == set()
    assert len(split) == 38 and sum(len(v) for v in by.values()) == 38
    assert {t for t, c in installed_like().items() if c == "dirt"} <= by["test"]
    assert {"alpine-2", "wheel-2", "ruudskogen"} <= by["test"] and len(by["test"]) == 11
    assert [len(sets[k]) for k in ("small", "medium", "large")] == [6, 14, 25]
    assert set(sets["small"]) <= set(sets["medium"]) <= set(sets["large"]) == by["train"]
    for tracks in sets.values():
        assert not set(tracks) & (by["val"] | by["test"])


def test_a_training_set_with_a_test_track_is_refused():
    bad = dataclasses.replace(CFG, train_sets={"small": ("g-track-1", "wheel-2")})
    with pytest.raises(ConfigError, match=r"train_sets.small: \['wheel-2'\] are test"):
        assign_splits(installed_like(), bad)
    both = dataclasses.replace(CFG, val_tracks=("dirt-1",))
    with pytest.raises(ConfigError, match="tracks in test and val"):
        assign_splits(installed_like(), both)
    unknown = dataclasses.replace(CFG, test_tracks=("nowhere",))
    with pytest.raises(ConfigError, match="without data"):
        assign_splits(installed_like(), unknown)


def test_labels_use_the_configured_angles_in_radians_and_metres():
    r = np.full((3, 19), 5.0)
    r[0, 12] = 80.0  # uniform fan: finder 13 (index 12) points +30 deg (right)
    r[1, 3] = 150.0  # finder 4: -60 deg
    r[2, :] = 200.0  # a straight: every finder ties; the one straight ahead wins
    theta, la = heuristic_labels(r, SCR_TRACK_ANGLES_DEG)
    np.testing.assert_allclose(np.degrees(theta), [30.0, -60.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(la, [80.0, 150.0, 200.0])
    theta_n, _ = heuristic_labels(r, NARROW)  # the authors' live fan: index 12 is +1.7 deg
    np.testing.assert_allclose(np.degrees(theta_n[:2]), [1.7, -7.0])
    two = np.full((1, 19), 5.0)
    two[0, [7, 11]] = 120.0  # -20 and +20 deg tie: symmetric -> 0
    assert heuristic_labels(two, SCR_TRACK_ANGLES_DEG)[0][0] == pytest.approx(0.0)
    near = np.full((1, 19), 5.0)
    near[0, [4, 13]] = 120.0  # -50 and +40: the one closer to straight ahead
    assert math.degrees(heuristic_labels(near, SCR_TRACK_ANGLES_DEG)[0][0]) == pytest.approx(40)


def test_paper_sensor_numbers_are_one_based():
    assert sc.paper_r(10) == "track_10" and sc.paper_o(9) == "opponents_9"
    assert SCR_TRACK_ANGLES_DEG[sc.INDEX[sc.paper_r(10)] - sc.INDEX["track_1"]] == 0.0
    assert SCR_TRACK_ANGLES_DEG[sc.INDEX[sc.paper_r(8)] - sc.INDEX["track_1"]] == -20.0
    assert sc.opponent_sector_deg(8) == (-110.0, -100.0)
    with pytest.raises(ValueError):
        sc.paper_r(0)


def test_categories_follow_the_configured_expressions():
    rows = pd.DataFrame(200.0, index=range(4), columns=sc.TRACK_FINDERS + sc.OPPONENTS)
    rows.loc[0, ["track_8", "track_10", "opponents_8", "opponents_10"]] = [50, 100, 30, 80]
    rows.loc[1, ["track_8", "track_10", "opponents_8", "opponents_10"]] = [100, 50, 80, 30]
    rows.loc[2, ["track_8", "track_10", "opponents_8", "opponents_10", "opponents_9"]] = [
        30, 35, 20, 25, 60,
    ]  # fmt: skip
    rows.loc[3, ["track_8", "track_10"]] = [50, 100]  # A's road, but no opponent: none
    cats = categorise(rows, CFG.categories)
    assert cats.tolist() == ["A", "B", "C", ""]
    with pytest.raises(ConfigError, match="categories.X"):
        categorise(rows, {"X": "R10 >> 3"})


def test_split_tables_never_share_a_track_and_add_labels_and_masks(table):
    cfg = dataclasses.replace(
        CFG,
        test_categories=(),
        test_tracks=("dirt-1",),
        val_tracks=(),
        train_sets={"small": "all"},
    )
    tables, rep = split_tables(table, cfg, SCR_TRACK_ANGLES_DEG)
    assert rep["tracks"]["test"] == ["dirt-1"] and rep["tracks"]["train"] == ["g-track-1"]
    assert rep["n_features"] == 65
    tracks = {s: set(t[sc.TRACK].astype(str)) for s, t in tables.items()}
    assert tracks["train"] == {"g-track-1"} and tracks["test"] == {"dirt-1"}
    assert len(tables["train"]) + len(tables["test"]) == len(table)
    test = tables["test"]
    assert set(test[sc.SCENARIO].astype(str)) == {"D1", "D2"}
    d2 = test[test[sc.SCENARIO] == "D2"]
    empty = (d2[sc.OPPONENTS] >= 200).all(axis=1)
    np.testing.assert_array_equal(d2[sc.EMPTY_ROAD].to_numpy(), empty.to_numpy(np.float32))
    assert test.loc[test[sc.SCENARIO] == "D1", "is_d1"].eq(1).all()
    theta, la = heuristic_labels(test[sc.TRACK_FINDERS].to_numpy(np.float64), SCR_TRACK_ANGLES_DEG)
    np.testing.assert_allclose(test[sc.THETA_LABEL], theta, atol=1e-6)
    np.testing.assert_allclose(test[sc.LOOKAHEAD_LABEL], la, rtol=1e-6)


def test_feature_set_is_the_authors_65_in_their_order():
    feats = sc.expand_features(CFG.features)
    assert feats == [sc.CSV_TO_CANONICAL[c] for c in scr.PAPER_FEATURES]
    with pytest.raises(ConfigError, match="unknown steering feature"):
        sc.expand_features(["trackPos", "speed"])
    with pytest.raises(ConfigError, match="twice"):
        sc.expand_features(["track", "track_3"])
