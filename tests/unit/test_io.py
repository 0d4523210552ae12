import json
import math

import numpy as np
import pandas as pd
import pytest

from pernn import io, schema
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


def test_stable_writers_give_identical_bytes_for_last_bit_noise(tmp_path):
    """Two computations that differ only in the last bits (another CPU's libm or SIMD path)
    must write the same file, so DVC hashes hold across machines; a real difference must not
    be rounded away."""
    rng = np.random.default_rng(0)
    base = pd.DataFrame(
        {
            schema.NEE: rng.normal(3.0, 2.0, 500),  # stated precision 1e-4
            schema.E0: rng.uniform(50.0, 300.0, 500),  # 1e-3 K
            "unlisted_ratio": rng.uniform(-1.0, 1.0, 500),  # 24 significant bits
            "count": np.arange(500),
        }
    )
    base.loc[7, schema.NEE] = np.nan
    noisy = base.copy()
    for col in (schema.NEE, schema.E0, "unlisted_ratio"):
        noisy[col] = np.nextafter(base[col].to_numpy(), np.inf)  # one ulp up
    a = io.write_parquet(base, tmp_path / "a.parquet", stable_floats=True)
    b = io.write_parquet(noisy, tmp_path / "b.parquet", stable_floats=True)
    assert a.read_bytes() == b.read_bytes()
    assert (
        io.write_parquet(base, tmp_path / "c.parquet").read_bytes()
        != io.write_parquet(noisy, tmp_path / "d.parquet").read_bytes()
    )  # without rounding the noise shows
    c = io.write_csv(base, tmp_path / "a.csv", stable_floats=True, index=False)
    d = io.write_csv(noisy, tmp_path / "b.csv", stable_floats=True, index=False)
    assert c.read_bytes() == d.read_bytes()
    back = io.read_parquet(a)
    assert np.isnan(back.loc[7, schema.NEE]) and back["count"].tolist() == list(range(500))
    np.testing.assert_allclose(back[schema.NEE], base[schema.NEE], atol=5e-5)
    np.testing.assert_allclose(back[schema.E0], base[schema.E0], atol=5e-4)
    np.testing.assert_allclose(back["unlisted_ratio"], base["unlisted_ratio"], rtol=2.0**-24)
    shifted = base.copy()
    shifted.loc[0, schema.NEE] += 2e-4  # above the stated precision: a real change
    e = io.write_parquet(shifted, tmp_path / "e.parquet", stable_floats=True)
    assert e.read_bytes() != a.read_bytes()


def test_stable_json_floats(tmp_path):
    x = 0.1 + 0.2
    p = io.write_json({"mean": x, "sd": [x]}, tmp_path / "s.json", float_digits=12)
    q = io.write_json({"mean": 0.3, "sd": [0.3]}, tmp_path / "t.json", float_digits=12)
    assert p.read_text() == q.read_text()
