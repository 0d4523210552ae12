import json
import math

import numpy as np
import pandas as pd
import pytest

from pernn import io
from pernn.errors import DataError


def test_atomic_path_leaves_old_output_when_block_fails(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), io.atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]  # no temp file left behind


def test_atomic_dir_swaps_in_complete_directory(tmp_path):
    target = tmp_path / "d"
    with io.atomic_dir(target) as tmp:
        (tmp / "a").write_text("1")
    with pytest.raises(RuntimeError), io.atomic_dir(target) as tmp:
        (tmp / "b").write_text("2")
        raise RuntimeError("killed")
    assert sorted(p.name for p in target.iterdir()) == ["a"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_write_json_maps_nan_and_numpy(tmp_path):
    p = io.write_json(
        {"a": np.float32(1.5), "b": math.nan, "c": [np.int64(2)]}, tmp_path / "m.json"
    )
    assert json.loads(p.read_text()) == {"a": 1.5, "b": None, "c": [2]}


def test_parquet_round_trip_and_clear_error(tmp_path):
    df = pd.DataFrame({"x": [1.0, 2.0]})
    io.write_parquet(df, tmp_path / "t.parquet")
    pd.testing.assert_frame_equal(io.read_parquet(tmp_path / "t.parquet"), df)
    (tmp_path / "bad.parquet").write_text("not parquet")
    with pytest.raises(DataError, match="bad.parquet: not a readable parquet file"):
        io.read_parquet(tmp_path / "bad.parquet")
    with pytest.raises(DataError, match="missing.parquet: file not found"):
        io.read_parquet(tmp_path / "missing.parquet")


def test_outputs_get_normal_permissions_not_mkstemp_0600(tmp_path):
    import os
    import stat

    mask = os.umask(0o022)
    try:
        p = io.write_text("x", tmp_path / "f.txt")
        with io.atomic_dir(tmp_path / "d") as d:
            (d / "a").write_text("1")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "d").stat().st_mode) == 0o755
