"""TORCS tracks: the installed track folders (name -> category) and an independent Python
reading of a track's XML geometry (centreline, main-track edges, ray casting).

The geometry follows TORCS 1.3.7's own loader (``modules/track/track4.cpp``, the same rules in
``track3.cpp``) so that it matches the simulator without using it:

- values are TORCS "params" XML (``<attnum name val unit>``); units are converted to SI as
  ``GfParmUnit2SI`` does (``ft``/``feet`` 0.304801 m, ``cm``, ``mm``, ``km``, ``in``; ``deg``;
  ``%`` 0.01; unknown units count as 1);
- the main track has one ``width``; segments (``Main Track/Track Segments`` in version 4,
  ``Main Track/segments`` in version 3) are ``str`` (``lg``) or ``lft``/``rgt`` (``radius``,
  optional ``end radius``, ``arc``; length ``(radius + end radius) / 2 * arc``);
- each segment is split into ``steps`` sub-segments: ``profil steps``, else
  ``int(length / profil steps length) + 1`` (per segment, else the main track's value), else 1;
  a ``linear`` profile has one step. In a spiral the radius changes by
  ``(end - start) / (steps - 1)`` per step and each step's length is rescaled so that the arcs
  add up to ``arc`` (skipping this gives alpine-1 6805 m instead of 6356 m);
- the right edge starts at (0, 0) and the left edge at (0, width), heading +x, left = +y
  (TORCS later shifts everything by a margin; only relative positions are used here).

Elevation, banking and side strips are not modelled: the range finders and ``trackPos`` are
defined on the horizontal main track.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from pernn.errors import DataError, SimulatorError

Category = Literal["road", "dirt", "oval"]
CATEGORIES: tuple[Category, ...] = ("road", "dirt", "oval")

UNITS: dict[str, float] = {
    "m": 1.0,
    "rad": 1.0,
    "ft": 0.304801,
    "feet": 0.304801,
    "km": 1000.0,
    "cm": 0.01,
    "mm": 0.001,
    "in": 0.0254,
    "inch": 0.0254,
    "inches": 0.0254,
    "deg": math.pi / 180.0,
    "%": 0.01,
    "percent": 0.01,
}

STR, LFT, RGT = 0, 1, 2
_SEG_TYPES = {"str": STR, "lft": LFT, "rgt": RGT}


# ------------------------------------------------------------------------ installed tracks


@dataclass(frozen=True)
class TrackInfo:
    name: str
    category: Category
    xml: Path


def installed_tracks(data_dir: Path) -> dict[str, TrackInfo]:
    """Every track under ``<data_dir>/tracks/<category>/<name>/<name>.xml``, sorted by name."""
    root = Path(data_dir) / "tracks"
    if not root.is_dir():
        raise SimulatorError(f"no TORCS tracks under {root}: is the torcs package installed?")
    found: dict[str, TrackInfo] = {}
    for category in CATEGORIES:
        for folder in sorted((root / category).glob("*")):
            xml = folder / f"{folder.name}.xml"
            if xml.is_file():
                found[folder.name] = TrackInfo(folder.name, category, xml)
    return dict(sorted(found.items()))


def get_track(name: str, data_dir: Path) -> TrackInfo:
    """The installed track ``name``; a SimulatorError listing the valid names otherwise."""
    tracks = installed_tracks(data_dir)
    if name not in tracks:
        raise SimulatorError(
            f"unknown TORCS track {name!r}; installed tracks: {', '.join(tracks) or 'none'}"
        )
    return tracks[name]


# ------------------------------------------------------------------------------ XML reading


def read_params_xml(path: Path) -> ET.Element:
    """Parse a TORCS params XML file, dropping the DOCTYPE and its external entities
    (``&default-surfaces;``), which ElementTree cannot resolve."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DataError(path, f"cannot read: {exc}") from None
    text = re.sub(r"<!DOCTYPE.*?\]>", "", text, flags=re.S)
    text = re.sub(r"<!DOCTYPE[^>]*>", "", text)
    text = re.sub(r"&[A-Za-z][\w.-]*;", "", text)
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise DataError(path, f"not valid XML: {exc}") from None


def section(node: ET.Element, path: str) -> ET.Element | None:
    """The sub-section at ``a/b/c`` (section names may contain spaces), or None."""
    for name in path.split("/"):
        nxt = None
        for child in node.findall("section"):
            if child.get("name") == name:
                nxt = child
                break
        if nxt is None:
            return None
        node = nxt
    return node


def attnum(node: ET.Element, name: str, default: float | None = None) -> float | None:
    """A numeric attribute converted to SI, or ``default`` when absent."""
    for att in node.findall("attnum"):
        if att.get("name") == name:
            raw = att.get("val", "")
            try:
                value = float(raw)
            except ValueError:
                raise DataError(None, f"attnum {name!r} has a non-numeric value {raw!r}") from None
            return value * UNITS.get(att.get("unit") or "m", 1.0)
    return default


def attstr(node: ET.Element, name: str, default: str | None = None) -> str | None:
    for att in node.findall("attstr"):
        if att.get("name") == name:
            return att.get("val")
    return default


# -------------------------------------------------------------------------------- geometry


@dataclass(frozen=True, eq=False)
class TrackGeometry:
    """The main track as TORCS builds it: one row per sub-segment."""

    name: str
    width: float
    kind: NDArray[np.int8]  # STR, LFT, RGT
    start: NDArray[np.float64]  # distance from the start line at the sub-segment start, m
    length: NDArray[np.float64]  # along the centreline, m
    radius: NDArray[np.float64]  # centreline radius, m (0 on straights)
    arc: NDArray[np.float64]  # rad (0 on straights)
    x: NDArray[np.float64]  # centreline start point, m
    y: NDArray[np.float64]
    heading: NDArray[np.float64]  # rad, counter-clockwise from +x
    own_grid: bool  # the track XML defines its own starting grid (overrides the race file)

    @property
    def total_length(self) -> float:
        return float(self.start[-1] + self.length[-1])

    @property
    def n_segments(self) -> int:
        return len(self.kind)

    def index_at(self, s: float) -> int:
        """Sub-segment containing distance ``s`` from the start line (wrapped)."""
        s = s % self.total_length
        return int(
            np.clip(np.searchsorted(self.start, s, side="right") - 1, 0, len(self.start) - 1)
        )

    def pose(self, s: float, to_middle: float = 0.0) -> tuple[float, float, float]:
        """World point at distance ``s`` along the centreline, ``to_middle`` m to the left,
        and the track heading there."""
        i = self.index_at(s)
        ds = (s % self.total_length) - self.start[i]
        h0, x0, y0 = self.heading[i], self.x[i], self.y[i]
        if self.kind[i] == STR:
            h = h0
            cx, cy = x0 + ds * math.cos(h0), y0 + ds * math.sin(h0)
        else:
            r = self.radius[i]
            sign = 1.0 if self.kind[i] == LFT else -1.0
            ox, oy = x0 - sign * r * math.sin(h0), y0 + sign * r * math.cos(h0)  # circle centre
            h = h0 + sign * ds / r
            cx, cy = ox + sign * r * math.sin(h), oy - sign * r * math.cos(h)
        return cx - to_middle * math.sin(h), cy + to_middle * math.cos(h), h

    def next_bend(self, s: float) -> float:
        """Distance along the centreline from ``s`` to the start of the next curved part."""
        i = self.index_at(s)
        if self.kind[i] != STR:
            return 0.0
        n = self.n_segments
        dist = self.start[i] + self.length[i] - (s % self.total_length)
        for k in range(1, n):
            j = (i + k) % n
            if self.kind[j] != STR:
                return float(dist)
            dist += self.length[j]
        return math.inf

    def edges(self, step: float = 0.5) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Left and right main-track edges as closed polylines, (n, 2) arrays."""
        pts_l: list[tuple[float, float]] = []
        pts_r: list[tuple[float, float]] = []
        half = 0.5 * self.width
        for i in range(self.n_segments):
            n = max(1, math.ceil(self.length[i] / step))
            for k in range(n):
                s = self.start[i] + self.length[i] * k / n
                pts_l.append(self.pose(s, half)[:2])
                pts_r.append(self.pose(s, -half)[:2])
        pts_l.append(pts_l[0])
        pts_r.append(pts_r[0])
        return np.asarray(pts_l), np.asarray(pts_r)

    def raycast(
        self, x: float, y: float, heading: float, max_range: float = 200.0, step: float = 0.5
    ) -> float:
        """Distance from (x, y) along ``heading`` to the first main-track edge, ``max_range``
        when none is closer."""
        left, right = _edge_cache(self, step)
        d = np.array([math.cos(heading), math.sin(heading)])
        best = max_range
        for poly in (left, right):
            a, b = poly[:-1], poly[1:]
            e = b - a
            denom = d[0] * e[:, 1] - d[1] * e[:, 0]
            ok = np.abs(denom) > 1e-12
            wx, wy = a[:, 0] - x, a[:, 1] - y
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (wx * e[:, 1] - wy * e[:, 0]) / denom  # along the ray
                u = (wx * d[1] - wy * d[0]) / denom  # along the edge
            hit = ok & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
            if hit.any():
                best = min(best, float(t[hit].min()))
        return best


@lru_cache(maxsize=8)
def _edge_cache(geom: TrackGeometry, step: float) -> tuple[NDArray[np.float64], ...]:
    return geom.edges(step)


def _f32(v: float) -> float:
    return float(np.float32(v))


def track_geometry(xml: Path) -> TrackGeometry:
    """Rebuild the main track of a TORCS track XML (see the module docstring)."""
    root = read_params_xml(xml)
    main = section(root, "Main Track")
    if main is None:
        raise DataError(xml, "no 'Main Track' section")
    width = attnum(main, "width", 15.0) or 15.0
    segs = section(main, "Track Segments")
    if segs is None:
        segs = section(main, "segments")
    if segs is None:
        raise DataError(xml, "no 'Main Track/Track Segments' (v4) or 'Main Track/segments' (v3)")
    global_step = attnum(main, "profil steps length", 0.0) or 0.0

    rows: list[tuple[int, float, float, float, float, float, float, float]] = []
    x, y, heading, total = 0.0, 0.5 * width, 0.0, 0.0
    for seg in segs.findall("section"):
        type_name = attstr(seg, "type")
        if type_name is None:
            continue
        if type_name not in _SEG_TYPES:
            raise DataError(xml, f"segment {seg.get('name')!r}: unknown type {type_name!r}")
        kind = _SEG_TYPES[type_name]
        if kind == STR:
            length = _f32(attnum(seg, "lg", 0.0) or 0.0)
            radius = radius_end = arc = 0.0
        else:
            radius = attnum(seg, "radius", 0.0) or 0.0
            radius_end = attnum(seg, "end radius", radius) or radius
            arc = attnum(seg, "arc", 0.0) or 0.0
            length = _f32((radius + radius_end) / 2.0 * arc)
        if (attstr(seg, "profil", "spline") or "spline") == "spline":
            steps = int(attnum(seg, "profil steps", 1.0) or 1.0)
            if steps == 1:
                step_len = _f32(attnum(seg, "profil steps length", global_step) or 0.0)
                steps = int(np.float32(length) / np.float32(step_len)) + 1 if step_len else 1
        else:
            steps = 1
        cur_arc = arc / steps
        cur_len = length / steps
        dradius = (radius_end - radius) / steps
        if radius_end != radius and steps != 1:
            dradius = (radius_end - radius) / (steps - 1)
            angle, r = 0.0, radius
            for _ in range(steps):
                angle += cur_len / r
                r += dradius
            cur_len *= arc / angle
        r = radius
        for _ in range(steps):
            if dradius != 0:
                cur_arc = cur_len / r
            rows.append((kind, total, cur_len, r, cur_arc, x, y, heading))
            if kind == STR:
                x += cur_len * math.cos(heading)
                y += cur_len * math.sin(heading)
            else:
                sign = 1.0 if kind == LFT else -1.0
                ox, oy = x - sign * r * math.sin(heading), y + sign * r * math.cos(heading)
                heading += sign * cur_arc
                x, y = ox + sign * r * math.sin(heading), oy - sign * r * math.cos(heading)
            total += cur_len
            if kind != STR:
                r += dradius
    if not rows:
        raise DataError(xml, "the main track has no segments")
    arr = np.array(rows, dtype=np.float64)
    return TrackGeometry(
        name=Path(xml).stem,
        width=float(width),
        kind=arr[:, 0].astype(np.int8),
        start=arr[:, 1],
        length=arr[:, 2],
        radius=arr[:, 3],
        arc=arr[:, 4],
        x=arr[:, 5],
        y=arr[:, 6],
        heading=arr[:, 7],
        own_grid=section(root, "Starting Grid") is not None,
    )
