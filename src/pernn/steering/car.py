"""The car's geometry from its TORCS definition: wheelbase and steer lock for pure pursuit.

TORCS builds a car from its category file (``categories/<category>.xml``) overlaid by the car
file (``cars/<car>/<car>.xml``): a value in the car file wins. The wheelbase is the distance
between the axles, ``Front Axle/xpos - Rear Axle/xpos`` (car1-trb1: 1.22 - (-1.42) = 2.64 m; the
trb1 category's defaults would give 2.573 m); the steer lock is ``Steer/steer lock`` (21 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from pernn.errors import DataError
from pernn.torcs.tracks import attnum, attstr, read_params_xml, section


@dataclass(frozen=True)
class CarGeometry:
    car: str
    wheelbase_m: float
    steer_lock_rad: float
    source: str  # which files (and sections) the numbers came from

    def as_dict(self) -> dict[str, object]:
        return {
            "car": self.car,
            "wheelbase_m": self.wheelbase_m,
            "steer_lock_rad": self.steer_lock_rad,
            "steer_lock_deg": math.degrees(self.steer_lock_rad),
            "source": self.source,
        }


def _value(
    files: list[tuple[Path, object]], sec: str, name: str, default: float | None = None
) -> tuple[float, str]:
    """First file (car before category) that defines ``sec/name``."""
    for path, root in files:
        node = section(root, sec)  # type: ignore[arg-type]
        if node is not None:
            v = attnum(node, name)
            if v is not None:
                return v, f"{path.name}:{sec}/{name}"
    if default is not None:
        return default, "default"
    raise DataError(files[0][0], f"no {sec}/{name} in the car or its category definition")


def car_geometry(car: str, data_dir: Path) -> CarGeometry:
    """Wheelbase and steer lock of ``car`` (e.g. ``car1-trb1``) under TORCS's ``data_dir``."""
    car_xml = Path(data_dir) / "cars" / car / f"{car}.xml"
    if not car_xml.is_file():
        raise DataError(car_xml, f"no TORCS car definition for {car!r}")
    car_root = read_params_xml(car_xml)
    files: list[tuple[Path, object]] = [(car_xml, car_root)]
    car_sec = section(car_root, "Car")
    category = attstr(car_sec, "category") if car_sec is not None else None
    if category:
        cat_xml = Path(data_dir) / "categories" / f"{category}.xml"
        if cat_xml.is_file():
            files.append((cat_xml, read_params_xml(cat_xml)))
    front, src_f = _value(files, "Front Axle", "xpos")
    rear, src_r = _value(files, "Rear Axle", "xpos")
    lock, src_l = _value(files, "Steer", "steer lock")  # attnum converts deg to rad
    if front <= rear:
        raise DataError(car_xml, f"front axle at {front} m is not ahead of the rear at {rear} m")
    return CarGeometry(car, round(front - rear, 9), lock, f"{src_f} - {src_r}; {src_l}")
