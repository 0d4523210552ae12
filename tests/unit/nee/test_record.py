"""Whole-record gap-fillers (pernn.nee.record): the folds, what each fold's model may see, and
the stages end to end on generated data."""

import copy

import numpy as np
import pandas as pd
import pytest

from pernn import io, schema
from pernn.config import from_dict
from pernn.errors import ConfigError, DataError
from pernn.nee import record, scoring_stages, stages
from pernn.nee.config import NeeDataConfig


def _gaps(*spans):
    rows = []
    for k, (start, end) in enumerate(spans):
        rows.append(
            {
                "gap_id": f"g{k}",
                "start": pd.Timestamp(start, tz="Etc/GMT+8"),
                "end": pd.Timestamp(end, tz="Etc/GMT+8"),
            }
        )
    return pd.DataFrame(rows)


def test_folds_are_equal_time_blocks_by_gap_midpoint():
    gaps = _gaps(
        ("2016-01-01", "2016-01-02"),  # first block
        ("2016-01-01", "2016-04-01"),  # long, its midpoint mid-February: first block
        ("2016-06-01", "2016-06-08"),  # second
        ("2016-12-30", "2016-12-31"),  # last
    )
    assert record.assign_folds(gaps, 3).tolist() == [0, 0, 1, 2]
    assert record.assign_folds(gaps, 2).tolist() == [0, 0, 0, 1]  # June: before July


def test_config_is_checked():
    with pytest.raises(ConfigError, match="folds must be at least 2"):
        record.RecordConfig(folds=1)
    with pytest.raises(ConfigError, match="holdout_fraction"):
        record.RecordConfig(holdout_fraction=1.0)


@pytest.fixture
def whole(small_params):
    data_cfg = from_dict(NeeDataConfig, small_params["nee_data"])
    features = data_cfg.resolve("met")
    return record.whole_record(data_cfg, features), features


def test_a_folds_model_never_sees_its_gaps_and_their_labels(whole, small_params, tmp_path):
    rec, features = whole
    gaps = stages.run_gaps(small_params, tmp_path / "gaps.parquet")
    cfg = record.RecordConfig(folds=2, label_margin_days=3.0)
    fold_of = record.assign_folds(gaps, cfg.folds)
    ts_all = rec[schema.TIMESTAMP_START]
    assert ts_all.is_monotonic_increasing and set(rec[schema.SPLIT]) == {"train", "val", "test"}
    for j in range(cfg.folds):
        mine = gaps[fold_of == j]
        fd = record.fold_data(rec, mine, j, features, cfg)
        seen = pd.concat([fd.train.frame, fd.val.frame])
        ts = seen[schema.TIMESTAMP_START]
        step = pd.Timedelta(minutes=30)
        for g in mine.itertuples():
            # neither NEE_t nor the target NEE_t+1 of a training row is inside the gap
            assert not ((ts >= g.start - step) & (ts < g.end)).any(), g.gap_id
            near = (ts >= g.start - pd.Timedelta(days=3)) & (ts < g.end + pd.Timedelta(days=3))
            assert seen.loc[near, [schema.E0, schema.RB]].isna().all().all(), g.gap_id
        # everything else of the record is used: rows far from every fold gap keep their labels
        assert len(seen) + fd.excluded_rows >= len(
            rec.loc[rec[[*features, schema.NEE, schema.TA, schema.NEE_NEXT]].notna().all(axis=1)]
        )
        assert fd.train.frame[schema.RB].notna().any()
        # the other fold's gaps are trained on (the whole record, not the temporal split)
        other = gaps[fold_of != j]
        inside_other = np.zeros(len(ts), dtype=bool)
        for g in other.itertuples():
            inside_other |= ((ts >= g.start) & (ts < g.end)).to_numpy()
        assert inside_other.any()
        # the held-out nights are whole nights, disjoint from the training rows, seeded
        night = lambda f: set((f[schema.TIMESTAMP_START] - pd.Timedelta(hours=12)).dt.floor("D"))  # noqa: E731
        assert not night(fd.train.frame) & night(fd.val.frame)
        again = record.fold_data(rec, mine, j, features, cfg)
        pd.testing.assert_frame_equal(again.val.frame, fd.val.frame)
        share = len(fd.val) / (len(fd.val) + len(fd.train))
        assert 0.1 < share < 0.3


def test_poisoned_gap_nee_does_not_reach_the_folds_training_rows(whole, small_params, tmp_path):
    rec, features = whole
    gaps = stages.run_gaps(small_params, tmp_path / "gaps.parquet")
    cfg = record.RecordConfig(folds=2)
    mine = gaps[record.assign_folds(gaps, 2) == 1]
    clean = record.fold_data(rec, mine, 1, features, cfg)
    poisoned = rec.copy()
    ts = poisoned[schema.TIMESTAMP_START]
    for g in mine.itertuples():
        inside = (ts >= g.start) & (ts < g.end)
        poisoned.loc[inside, [schema.NEE, schema.NEE_NEXT]] = 1.0e6
        before = ts == g.start - pd.Timedelta(minutes=30)
        poisoned.loc[before, schema.NEE_NEXT] = 1.0e6  # its target is the gap's first NEE
    dirty = record.fold_data(poisoned, mine, 1, features, cfg)
    for a, b in ((clean.train, dirty.train), (clean.val, dirty.val)):
        pd.testing.assert_frame_equal(a.frame, b.frame)


def test_too_many_folds_for_the_record_is_a_clear_error(whole, small_params, tmp_path):
    rec, features = whole
    gaps = stages.run_gaps(small_params, tmp_path / "gaps.parquet")
    everything = gaps.copy()
    everything["start"] = rec[schema.TIMESTAMP_START].min()
    everything["end"] = rec[schema.TIMESTAMP_START].max() + pd.Timedelta(hours=1)
    with pytest.raises(DataError, match="no usable training rows left outside"):
        record.fold_data(rec, everything, 0, features, record.RecordConfig(folds=2), "SYN")


@pytest.fixture(scope="module")
def record_run(tmp_path_factory, processed_root):
    from tests.unit.nee.conftest import make_small_params

    params = make_small_params(processed_root)
    params["train_nee"]["models"] = ["pernn_met", "rf_drivers_met"]
    params["nee_record"] = {"models": ["pernn_met", "rf_drivers_met"], "folds": 2, "seeds": [0, 1]}
    root = tmp_path_factory.mktemp("record")
    stages.run_gaps(params, root / "gaps.parquet")
    results, metrics_root = root / "results", root / "metrics"
    for m in params["train_nee"]["models"]:
        stages.run_train(
            params, m, None, root / "models" / m, metrics_root / "train" / f"{m}.json"
        )
        stages.run_evaluate(
            params,
            m,
            root / "models" / m,
            metrics_root / "train" / f"{m}.json",
            root / "gaps.parquet",
            results / m,
            metrics_root / "eval" / f"{m}.json",
        )
        record.run_train_record(
            params,
            m,
            root / "gaps.parquet",
            root / "record_models" / m,
            metrics_root / "record" / "train" / f"{m}.json",
        )
        record.run_evaluate_record(
            params,
            m,
            root / "record_models" / m,
            metrics_root / "record" / "train" / f"{m}.json",
            root / "gaps.parquet",
            root / "record_results" / m,
            metrics_root / "record" / "eval" / f"{m}.json",
        )
    stages.run_reference(
        params, root / "gaps.parquet", results / "reference", metrics_root / "reference.json"
    )
    return copy.deepcopy(params), root


def test_record_stages_train_every_fold_and_seed_and_fill_the_same_points(record_run):
    _params, root = record_run
    trained = io.read_json(root / "metrics" / "record" / "train" / "pernn_met.json")
    assert sorted(trained["folds"]) == ["0", "1"]
    gaps = io.read_parquet(root / "gaps.parquet")
    assert sum(f["gaps"] for f in trained["folds"].values()) == len(gaps)
    for j in ("0", "1"):
        assert sorted(trained["folds"][j]["seeds"]) == ["0", "1"]
        assert (
            root / "record_models" / "pernn_met" / f"fold_{j}" / "seed_1" / "model.pt"
        ).exists()
        assert trained["folds"][j]["train_rows"] > 0 and trained["folds"][j]["holdout_rows"] > 0
    assert "models" not in trained["record"]
    temporal = io.read_parquet(root / "results" / "pernn_met" / "gapfill_reco_cal_seed_0.parquet")
    for seed in (0, 1):
        for mode in ("rollout", "reco", "reco_cal"):
            fill = io.read_parquet(
                root / "record_results" / "pernn_met" / f"gapfill_{mode}_seed_{seed}.parquet"
            )
            for c in ("gap_id", "timestamp", "observed", "split", "label"):
                assert np.array_equal(fill[c].to_numpy(), temporal[c].to_numpy()), (mode, c)
            assert fill["predicted"].notna().mean() > 0.9
    # another model, other predictions: the fold models are real, not the temporal one
    rec0 = io.read_parquet(
        root / "record_results" / "pernn_met" / "gapfill_reco_cal_seed_0.parquet"
    )
    assert not np.allclose(rec0["predicted"], temporal["predicted"], equal_nan=True)


def test_scoring_and_the_report_include_the_whole_record_fillers(record_run):
    params, root = record_run
    metrics_root = root / "metrics"
    scored = scoring_stages.run_score(
        params,
        root / "results",
        metrics_root / "train",
        root / "scores.csv",
        metrics_root / "gaps.json",
        root / "record_results",
    )
    assert set(scored["choices"]["pernn_met_record"]) == {"1d", "1w"}
    assert {"rf_drivers_met_record"} <= set(scored["choices"])
    fillers = {r["filler"] for r in scored["chosen"]}
    assert {"pernn_met_record:chosen", "pernn_met:chosen"} <= fillers
    text = scoring_stages.run_report(
        params,
        metrics_root,
        root / "results",
        root / "models",
        root / "gaps.parquet",
        root / "reports" / "nee.md",
        root / "reports" / "nee",
        root / "reports" / "summary.json",
    )
    assert "PERNN-met (whole record)" in text
    assert "RF-met (whole record)" in text
    assert "whole record" in text.split("## Findings")[1]


def test_a_model_outside_nee_record_models_is_refused(record_run, tmp_path):
    params, root = record_run
    with pytest.raises(ConfigError, match="'pinn_met' is not in nee_record.models"):
        record.run_train_record(
            params, "pinn_met", root / "gaps.parquet", tmp_path / "m", tmp_path / "m.json"
        )
    assert not (tmp_path / "m").exists()


def test_evaluate_record_refuses_models_trained_on_other_folds(record_run, tmp_path):
    params, root = record_run
    params = {**params, "nee_record": {**params["nee_record"], "folds": 3}}
    with pytest.raises(DataError, match="trained with folds"):
        record.run_evaluate_record(
            params,
            "pernn_met",
            root / "record_models" / "pernn_met",
            root / "metrics" / "record" / "train" / "pernn_met.json",
            root / "gaps.parquet",
            tmp_path / "out",
            tmp_path / "m.json",
        )
    assert not (tmp_path / "out").exists() and not (tmp_path / "m.json").exists()
