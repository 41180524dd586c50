"""The pole's angle as a position: theta and theta + 2 pi are the same pole (docs/conventions.md §2).

The logs keep the continuous angle the plant integrates (a pole that turned over once reads
2 pi); whatever asks where the pole *is* (upright or not, how far from upright) wraps it into
[-pi, pi] first. An angle already in [-pi, pi] is returned as it is, bit for bit: wrapping never
changes a figure of a run whose pole stayed within half a turn of upright.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap_angle", "wrap_angles"]

_TWO_PI = 2.0 * math.pi


def wrap_angle(theta: float) -> float:
    """theta in [-pi, pi], the same pole position [rad]; unchanged when it is already there."""
    if -math.pi <= theta <= math.pi:
        return theta
    return (theta + math.pi) % _TWO_PI - math.pi


def wrap_angles(theta) -> np.ndarray:
    """``wrap_angle`` of every element (a float array); elements in [-pi, pi] are unchanged."""
    th = np.asarray(theta, dtype=float)
    out = (th + math.pi) % _TWO_PI - math.pi
    return np.where(np.abs(th) <= math.pi, th, out)
