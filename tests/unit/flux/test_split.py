import numpy as np
import pandas as pd
import pytest
from flux_helpers import table, with_partition_stub

from pernn import schema
from pernn.config import from_dict
from pernn.errors import DataError
from pernn.flux.config import SplitConfig, SplitDatesConfig
from pernn.flux.split import assign_split, fit_scalers, split_tables
from pernn.flux.targets import add_targets

US_DATES = SplitDatesConfig(val_start="2016-01-01", test_start="2017-01-01")


def years_table(start="2015-12-30 00:00", days=6):
    """Rows around both US-Tw3 boundaries: 2015-12-30 .. 2016-01-05 and a year later."""
    a = table(n=48 * days, start=start, seed=1)
    b = table(n=48 * days, start="2016-12-29 00:00", seed=2)
    return pd.concat([a, b], ignore_index=True)


def model_ready(df):
    return add_targets(with_partition_stub(df))


def test_date_split_boundaries_in_local_time():
    df = years_table()
    split = assign_split(df, US_DATES)
    ts = df[schema.TIMESTAMP_START]
    tz = ts.dt.tz
    assert (ts[split == "train"] < pd.Timestamp("2016-01-01", tz=tz)).all()
    val = ts[split == "val"]
    assert val.min() == pd.Timestamp("2016-01-01 00:00", tz=tz)
    assert val.max() < pd.Timestamp("2017-01-01", tz=tz)
    assert ts[split == "test"].min() == pd.Timestamp("2017-01-01 00:00", tz=tz)
    assert set(split) == {"train", "val", "test"}
    # 2015-12-31 23:30 local is 2016-01-01 07:30 UTC, and still train
    last_train = ts[split == "train"].max()
    assert last_train == pd.Timestamp("2015-12-31 23:30", tz=tz)


def test_train_start_and_test_end_bound_the_record():
    df = years_table()
    cfg = SplitDatesConfig(
        train_start="2015-12-31",
        val_start="2016-01-01",
        test_start="2017-01-01",
        test_end="2017-01-02",
    )
    split = assign_split(df, cfg)
    ts = df[schema.TIMESTAMP_START]
    assert (split[(ts < pd.Timestamp("2015-12-31", tz=ts.dt.tz)).to_numpy()] == "none").all()
    assert (split[(ts >= pd.Timestamp("2017-01-02", tz=ts.dt.tz)).to_numpy()] == "none").all()
    assert (split == "test").sum() == 48


def test_month_split_for_a_one_year_site():
    df = table(n=48 * 366, start="2016-01-01 00:00", utc_offset_hours=1)
    cfg = SplitDatesConfig(by="months", val_months=(3, 9), test_months=(6, 12))
    split = assign_split(df, cfg)
    month = df[schema.TIMESTAMP_START].dt.month.to_numpy()
    assert set(month[split == "val"]) == {3, 9}
    assert set(month[split == "test"]) == {6, 12}
    assert set(month[split == "train"]) == {1, 2, 4, 5, 7, 8, 10, 11}


def test_site_not_used_for_modelling():
    assert set(assign_split(table(), SplitDatesConfig(by="none"))) == {"none"}


def test_model_subset_is_night_steps_with_valid_targets():
    df = model_ready(table(n=96))
    df.loc[10, schema.VPD] = np.nan  # a missing driver does not remove the row
    table_, parts, _, report = split_tables(df, US_DATES, SplitConfig())
    night = df[schema.IS_NIGHT].to_numpy()
    night_next = np.append(night[1:], False)
    expected = night & night_next & df[schema.TARGET_VALID].to_numpy()
    np.testing.assert_array_equal(table_[schema.IN_MODEL_SUBSET], expected)
    assert len(table_) == 96  # every row of the grid stays in the model table
    assert table_[schema.SPLIT].unique().tolist() == ["val"]  # June 2016
    assert len(parts["val"]) == expected.sum() == report["subset_rows"]
    assert parts["val"][schema.IN_MODEL_SUBSET].all()
    assert 10 in set(np.flatnonzero(expected))  # row 10 (night, VPD missing) is kept
    day_too = split_tables(df, US_DATES, SplitConfig(night_only=False))[0]
    np.testing.assert_array_equal(day_too[schema.IN_MODEL_SUBSET], df[schema.TARGET_VALID])


def test_dusk_steps_are_out_unless_asked():
    df = model_ready(table(n=96))
    loose = split_tables(df, US_DATES, SplitConfig(require_next_night=False))[0]
    strict = split_tables(df, US_DATES, SplitConfig())[0]
    dusk = loose[schema.IN_MODEL_SUBSET] & ~strict[schema.IN_MODEL_SUBSET]
    assert dusk.sum() == 2  # the last night row before each of the two dawns
    assert not df.loc[dusk.to_numpy(), schema.IS_NIGHT_NEXT].any()


def test_scalers_come_from_train_rows_only():
    df = model_ready(years_table())
    split = assign_split(df, US_DATES)
    df.loc[split != "train", schema.TA] += 100.0  # val/test far from train
    _, parts, scalers, _ = split_tables(df, US_DATES, SplitConfig())
    train = parts["train"]
    assert scalers[schema.TA]["mean"] == pytest.approx(train[schema.TA].mean())
    assert scalers[schema.TA]["std"] == pytest.approx(train[schema.TA].std(ddof=0))
    assert scalers[schema.TA]["mean"] < 30  # not pulled towards the +100 rows
    assert schema.NEE_QC not in scalers and schema.SPLIT not in scalers
    assert schema.TARGET_VALID not in scalers and schema.IS_NIGHT not in scalers
    assert schema.DNEE_DT in scalers and schema.MONTH not in scalers  # month: after features


def test_scalers_of_constant_and_empty_columns():
    df = pd.DataFrame({"c": [2.0, 2.0, 2.0], "e": [np.nan] * 3, "b": [True, False, True]})
    assert fit_scalers(df) == {"c": {"mean": 2.0, "std": 1.0}, "e": {"mean": None, "std": None}}


def test_night_only_needs_the_partition_columns():
    df = add_targets(table(n=10))
    with pytest.raises(DataError, match=r"column is_night: no night flag"):
        split_tables(df, US_DATES, SplitConfig())


def test_split_config_checks():
    from pernn.errors import ConfigError

    with pytest.raises(ConfigError, match="needs val_start and test_start"):
        from_dict(SplitDatesConfig, {"by": "dates", "val_start": "2016-01-01"})
    with pytest.raises(ConfigError, match="in both val and test"):
        from_dict(SplitDatesConfig, {"by": "months", "val_months": [3], "test_months": [3]})
    bad = SplitDatesConfig(val_start="2017-01-01", test_start="2016-01-01")
    with pytest.raises(DataError, match="is not before"):
        assign_split(table(), bad)
