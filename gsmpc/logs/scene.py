"""The drawing of the plant in the logs, one home for MCAP and Rerun: sizes from the MJCF, colours,
and the force arrow's scale."""

from __future__ import annotations

from ..model.mjcf import geometry

__all__ = ["GEOMETRY", "FORCE_SCALE", "ARROW_OFFSET", "COLORS", "CASE_COLORS"]

#: Sizes of the cart, rail, pole and bob [m], read from models/cips.xml.
GEOMETRY = geometry()

#: Length of the force arrow per newton of u [m/N]: 1 m per 100 N.
FORCE_SCALE = 0.01

#: Force arrow origin in the cart frame: in front of the cart [m].
ARROW_OFFSET = (0.0, -0.2, 0.0)

#: RGB in 0..1, as the MJCF's materials (rail, cart, pole, bob), plus the target and the arrow.
COLORS = {
    "rail": (0.45, 0.45, 0.5),
    "cart": (0.2, 0.45, 0.8),
    "pole": (0.85, 0.35, 0.2),
    "bob": (0.9, 0.75, 0.2),
    "target": (0.1, 0.75, 0.3),
    "force": (0.95, 0.2, 0.6),
}

#: One colour per case in plots and 3D views (matplotlib's tab10), 0..255.
CASE_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
               (148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127))
