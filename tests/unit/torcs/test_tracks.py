"""Track XML parsing and geometry, on small synthetic tracks (no simulator needed)."""

import math

import numpy as np
import pytest

from pernn.errors import DataError, SimulatorError
from pernn.torcs.tracks import LFT, RGT, STR, get_track, installed_tracks, track_geometry

HEADER = """<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE params SYSTEM "../../../../src/libs/tgf/params.dtd" [
<!ENTITY default-surfaces SYSTEM "../../../data/tracks/surfaces.xml">
]>
<params name="test" type="param" mode="mw">
  <section name="Header"><attnum name="version" val="{version}"/></section>
  &default-surfaces;
  <section name="Main Track">
    <attnum name="width" unit="{wunit}" val="{width}"/>
    {extra}
    <section name="{list}">
{segments}
    </section>
  </section>
</params>
"""


def write_track(tmp_path, segments, *, width=12, wunit="m", version=4, extra=""):
    listname = "Track Segments" if version == 4 else "segments"
    xml = HEADER.format(
        version=version, wunit=wunit, width=width, extra=extra, list=listname, segments=segments
    )
    path = tmp_path / "test.xml"
    path.write_text(xml)
    return path


def seg(name, kind, **atts):
    parts = [f'<section name="{name}"><attstr name="type" val="{kind}"/>']
    for key, (val, unit) in atts.items():
        parts.append(f'<attnum name="{key.replace("_", " ")}" unit="{unit}" val="{val}"/>')
    parts.append("</section>")
    return "".join(parts)


def square(**kw):
    """4 x (100 m straight + 90 deg left turn of radius 50 m): a closed loop."""
    segs = []
    for i in range(4):
        segs.append(seg(f"s{i}", "str", lg=(100, "m")))
        segs.append(seg(f"t{i}", "lft", radius=(50, "m"), arc=(90, "deg")))
    return "\n".join(segs)


def test_square_closes_with_the_expected_length(tmp_path):
    g = track_geometry(write_track(tmp_path, square()))
    assert g.width == 12
    assert g.total_length == pytest.approx(400 + 4 * math.pi / 2 * 50, abs=1e-3)
    x0, y0, h0 = g.pose(0.0)
    x1, y1, h1 = g.pose(g.total_length - 1e-9)
    assert (x0, y0) == pytest.approx((0.0, 6.0))  # centre line starts at (0, width/2)
    assert math.hypot(x1 - x0, y1 - y0) < 1e-4  # lengths are float32, as in TORCS
    assert h1 - h0 == pytest.approx(2 * math.pi)
    # half way along the first straight, heading +x; left = +y
    assert g.pose(50.0, 6.0) == pytest.approx((50.0, 12.0, 0.0))
    assert g.pose(50.0, -6.0) == pytest.approx((50.0, 0.0, 0.0))
    assert set(np.unique(g.kind)) == {STR, LFT}


def test_units_feet_and_version_3_segment_list(tmp_path):
    segs = seg("a", "str", lg=(1000, "ft")) + seg("b", "rgt", radius=(100, "ft"), arc=(180, "deg"))
    g = track_geometry(write_track(tmp_path, segs, width=40, wunit="ft", version=3))
    assert g.width == pytest.approx(40 * 0.304801)
    assert g.total_length == pytest.approx((1000 + math.pi * 100) * 0.304801, rel=1e-6)
    assert RGT in g.kind


def test_spiral_is_subdivided_like_torcs(tmp_path):
    # a spiral from radius 50 to 100 over 90 deg in 10 steps: the radius grows by 50/9 per
    # step and each step is shortened so that the step arcs add up to exactly 90 deg
    segs = seg(
        "sp",
        "lft",
        radius=(50, "m"),
        end_radius=(100, "m"),
        arc=(90, "deg"),
        profil_steps=(10, "m"),
    )
    g = track_geometry(write_track(tmp_path, segs))
    assert g.n_segments == 10
    assert g.radius == pytest.approx(50 + np.arange(10) * 50 / 9)
    assert g.arc.sum() == pytest.approx(math.pi / 2)
    step = g.length[0]
    assert np.allclose(g.length, step)
    assert step * np.sum(1 / g.radius) == pytest.approx(math.pi / 2)
    # without the rescaling the length would be (50 + 100) / 2 * pi / 2
    assert g.total_length != pytest.approx(75 * math.pi / 2, rel=1e-3)


def test_profil_steps_length_splits_segments(tmp_path):
    g = track_geometry(
        write_track(
            tmp_path,
            seg("a", "str", lg=(95, "m")),
            extra='<attnum name="profil steps length" unit="m" val="10"/>',
        )
    )
    assert g.n_segments == 10  # int(95 / 10) + 1
    assert g.total_length == pytest.approx(95)


def test_raycast_and_next_bend_on_the_square(tmp_path):
    g = track_geometry(write_track(tmp_path, square()))
    x, y, h = g.pose(20.0)
    assert g.raycast(x, y, h + math.pi / 2) == pytest.approx(6.0, abs=1e-6)  # left edge
    assert g.raycast(x, y, h - math.pi / 2) == pytest.approx(6.0, abs=1e-6)
    assert g.next_bend(20.0) == pytest.approx(80.0)
    # straight ahead from the centre line: 80 m to the bend, then the outer (right) edge of a
    # 50 m left turn is hit sqrt(56^2 - 50^2) further on
    expected = 80.0 + math.sqrt(56.0**2 - 50.0**2)
    assert g.raycast(x, y, h, max_range=200.0) == pytest.approx(expected, abs=0.05)
    assert g.raycast(x, y, h, max_range=50.0) == 50.0


def test_bad_xml_is_a_data_error(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text("<params><section name='Main Track'></section></params>")
    with pytest.raises(DataError, match="Track Segments"):
        track_geometry(path)
    path.write_text("<params")
    with pytest.raises(DataError, match="not valid XML"):
        track_geometry(path)


def test_installed_tracks_and_unknown_names(tmp_path):
    for cat, name in [("road", "a"), ("dirt", "b"), ("oval", "c")]:
        folder = tmp_path / "tracks" / cat / name
        folder.mkdir(parents=True)
        (folder / f"{name}.xml").write_text("<params/>")
    (tmp_path / "tracks" / "road" / "no-xml").mkdir()
    found = installed_tracks(tmp_path)
    assert {n: t.category for n, t in found.items()} == {"a": "road", "b": "dirt", "c": "oval"}
    with pytest.raises(
        SimulatorError, match="unknown TORCS track 'zz'; installed tracks: a, b, c"
    ):
        get_track("zz", tmp_path)
    with pytest.raises(SimulatorError, match="no TORCS tracks"):
        installed_tracks(tmp_path / "nowhere")
