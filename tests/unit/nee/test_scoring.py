"""Gap scores on equal footing: a filler that skips the hard points is not favoured, variant
choices come from validation gaps only, placements are summarised as stated."""

import numpy as np
import pandas as pd
import pytest

from pernn.errors import DataError
from pernn.nee import scoring
from pernn.nee.scoring import FillerKey


def _points(n_per_gap: int = 10) -> pd.DataFrame:
    """Two splits x two placements x one gap of length 1d; observed values 0..n-1 per gap."""
    rows = []
    for split in ("val", "test"):
        for rep in (0, 1):
            for k in range(n_per_gap):
                rows.append(
                    {
                        "gap_id": f"{split}-r{rep}-1d-00",
                        "split": split,
                        "replicate": rep,
                        "label": "1d",
                        "timestamp": pd.Timestamp("2020-01-01") + pd.Timedelta(hours=k),
                        "observed": float(k),
                        "how": "",
                    }
                )
    return pd.DataFrame(rows)


def _fill(points: pd.DataFrame, predicted: np.ndarray) -> pd.DataFrame:
    out = points.copy()
    out["predicted"] = predicted
    return out


def test_a_filler_with_gaps_in_its_predictions_is_scored_on_every_point():
    pts = _points()
    y = pts["observed"].to_numpy()
    hard = y >= 7  # the points where the fallback and the honest filler err most
    honest = y + 1.0  # error 1 everywhere
    picky = np.where(hard, np.nan, y)  # perfect, but only on the easy points
    mds = y + np.where(hard, 3.0, 0.5)
    fills = {
        FillerKey("honest", 0): _fill(pts, honest),
        FillerKey("picky", 0): _fill(pts, picky),
        FillerKey("mds"): _fill(pts, mds),
    }
    scores = scoring.score(fills)
    fb = scores[(scores["view"] == "fallback") & (scores["split"] == "test")]
    # every filler on the same number of points, and that is every point of the group
    assert set(fb["n"]) == {10} and set(fb["n_points"]) == {10}
    picky_fb = fb[fb["filler"] == "picky"]
    # the picky filler's missing points are MDS's: 7 points at 0 error, 3 points at 3
    assert picky_fb["mae"].iloc[0] == pytest.approx(0.9)
    assert picky_fb["coverage"].iloc[0] == pytest.approx(0.7)
    assert fb[fb["filler"] == "honest"]["coverage"].iloc[0] == 1.0
    # the old way (its own points only) would have scored the picky filler 0 on 7 points
    common = scores[(scores["view"] == "common") & (scores["split"] == "test")]
    assert set(common["n"]) == {7}  # only the points every filler predicts
    assert common[common["filler"] == "picky"]["mae"].iloc[0] == 0.0
    assert common[common["filler"] == "honest"]["mae"].iloc[0] == 1.0


def test_fills_on_different_points_are_refused():
    pts = _points()
    fills = {
        FillerKey("a", 0): _fill(pts, pts["observed"].to_numpy()),
        FillerKey("mds"): _fill(pts.iloc[:-1], pts["observed"].to_numpy()[:-1]),
    }
    with pytest.raises(DataError, match="scored points differ"):
        scoring.score(fills)


def test_the_fallback_must_be_among_the_fillers():
    pts = _points()
    with pytest.raises(ValueError, match="fallback filler 'mds'"):
        scoring.score({FillerKey("a", 0): _fill(pts, pts["observed"].to_numpy())})


def test_summary_is_the_mean_over_placements_of_the_seed_mean():
    pts = _points()
    y = pts["observed"].to_numpy()
    rep = pts["replicate"].to_numpy()
    fills = {FillerKey("mds"): _fill(pts, y)}
    # seed 0 errs 1 in placement 0 and 3 in placement 1; seed 1 errs 2 and 4
    fills[FillerKey("m", 0)] = _fill(pts, y + np.where(rep == 0, 1.0, 3.0))
    fills[FillerKey("m", 1)] = _fill(pts, y + np.where(rep == 0, 2.0, 4.0))
    summary = scoring.summarise(scoring.score(fills))
    row = summary[
        (summary["filler"] == "m") & (summary["split"] == "test") & (summary["view"] == "fallback")
    ].iloc[0]
    assert row["mae"] == pytest.approx(2.5)
    assert row["mae_by_replicate"] == [1.5, 3.5]
    assert row["mae_sd"] == pytest.approx(np.std([1.5, 3.5], ddof=1))
    assert row["mae_sd_seeds"] == pytest.approx(np.std([2.0, 3.0], ddof=1))
    assert (row["replicates"], row["seeds"]) == (2, 2)


def test_variants_are_chosen_on_validation_gaps_and_scored_on_test_gaps():
    pts = _points()
    y = pts["observed"].to_numpy()
    is_val = (pts["split"] == "val").to_numpy()
    fills = {
        FillerKey("mds"): _fill(pts, y),
        # rollout: good on validation, bad on test; reco_cal: the other way round
        FillerKey("pernn", 0): _fill(pts, y + np.where(is_val, 0.5, 5.0)),
        FillerKey("pernn:reco_cal", 0): _fill(pts, y + np.where(is_val, 1.0, 0.1)),
    }
    summary = scoring.summarise(scoring.score(fills))
    choices = scoring.choose_variants(summary, ["pernn"])
    assert choices == {"pernn": {"1d": "pernn"}}  # the test gaps would have picked reco_cal
    chosen = scoring.chosen_rows(summary, choices)
    row = chosen[chosen["view"] == "fallback"].iloc[0]
    assert row["filler"] == "pernn:chosen" and row["variant"] == "pernn"
    assert row["split"] == "test" and row["mae"] == pytest.approx(5.0)


def test_no_validation_gaps_means_no_choice():
    pts = _points()
    pts = pts[pts["split"] == "test"].reset_index(drop=True)
    y = pts["observed"].to_numpy()
    fills = {FillerKey("mds"): _fill(pts, y), FillerKey("pernn", 0): _fill(pts, y)}
    summary = scoring.summarise(scoring.score(fills))
    with pytest.raises(DataError, match="no val gaps"):
        scoring.choose_variants(summary, ["pernn"])
