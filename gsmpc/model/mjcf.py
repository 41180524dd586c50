"""What the MJCF model (models/cips.xml) says besides Table 1: the physics step and the drawing's geometry.

Read from the file itself with the standard XML parser (no MuJoCo import), so that the physics
step of the ODE plant and the geometry drawn by the MCAP and Rerun logs have one home: the MJCF.
``tests/model/test_mjcf.py`` checks these against the compiled ``MjModel``.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from .params import model_path

__all__ = ["Geometry", "geometry", "physics_dt"]


@dataclass(frozen=True)
class Geometry:
    """Sizes of the visual geoms of cips.xml [m] (MuJoCo convention: half sizes, radii)."""

    cart_half_size: tuple[float, float, float]
    rail_center: tuple[float, float, float]
    rail_half_size: tuple[float, float, float]
    pole_radius: float
    bob_radius: float


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split())


@functools.lru_cache(maxsize=None)
def _root(path: str) -> ET.Element:
    return ET.parse(path).getroot()


def _geom(root: ET.Element, name: str, path: str) -> ET.Element:
    for g in root.iter("geom"):
        if g.get("name") == name:
            return g
    raise KeyError(f"{path}: no geom named {name!r}")


def physics_dt(path=None) -> float:
    """The MJCF's ``<option timestep>`` [s]: the physics step of both plants."""
    option = _root(str(path or model_path())).find("option")
    return float(option.get("timestep"))


def geometry(path=None) -> Geometry:
    """The drawing's geometry, as cips.xml defines it."""
    path = str(path or model_path())
    root = _root(path)
    cart, rail = _geom(root, "cart", path), _geom(root, "rail", path)
    return Geometry(
        cart_half_size=_floats(cart.get("size")),
        rail_center=_floats(rail.get("pos")),
        rail_half_size=_floats(rail.get("size")),
        pole_radius=_floats(_geom(root, "pole", path).get("size"))[0],
        bob_radius=_floats(_geom(root, "bob", path).get("size"))[0],
    )
