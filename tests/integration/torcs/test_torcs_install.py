"""The set-up is idempotent: a second run finds everything in place and returns quickly."""

from __future__ import annotations

import time

import pytest

from pernn.torcs.install import ROBOT_NAME, install

pytestmark = pytest.mark.torcs


def test_install_is_a_quick_no_op_when_up_to_date(torcs_cfg):
    t0 = time.monotonic()
    lay = install(torcs_cfg)
    assert time.monotonic() - t0 < 10  # no download, no extraction, no compile
    assert (lay.include / "car.h").exists() and (lay.include / "tmath" / "linalg_t.h").exists()
    so = lay.lib / "drivers" / ROBOT_NAME / f"{ROBOT_NAME}.so"
    assert so.resolve() == lay.robot_so.resolve()
    for stock in ("berniw", "bt", "inferno"):
        assert (
            lay.lib / "drivers" / stock
        ).resolve() == torcs_cfg.system.lib_dir / "drivers" / stock
    assert (lay.lib / "modules").resolve() == torcs_cfg.system.lib_dir / "modules"
    assert (lay.home / "config" / "raceengine.xml").exists()
    assert lay.header_stamp.read_text().startswith("1.3.7")
