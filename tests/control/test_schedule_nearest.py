"""NearestPoint (gsmpc/control/schedule.py) gives eq. 26's nearest_index exactly."""

import math

import numpy as np
import pytest

from gsmpc.control.schedule import NearestPoint, nearest_index
from gsmpc.model.linearize import OPERATING_ANGLES


def test_nearest_point_equals_nearest_index_everywhere_ties_included():
    near = NearestPoint(OPERATING_ANGLES)
    pts = OPERATING_ANGLES
    rng = np.random.default_rng(3)
    thetas = list(rng.uniform(-3, 3, 5000)) + list(pts) + [-10.0, 10.0]
    mids = (pts[1:] + pts[:-1]) / 2
    for m in mids:  # the midpoints and their float neighbours: where ties and rounding live
        thetas += [m, np.nextafter(m, -np.inf), np.nextafter(m, np.inf)]
    for t in thetas:
        assert near(float(t)) == nearest_index(float(t), pts), t


def test_a_tie_goes_to_the_lower_point():
    near = NearestPoint([0.0, 1.0, 2.0])
    assert near(0.5) == 0 and near(1.5) == 1 and near(0.5000001) == 1 and near(-5) == 0 and near(5) == 2


def test_nearest_point_refuses_a_non_finite_angle_and_unsorted_points():
    near = NearestPoint(OPERATING_ANGLES)
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="must be finite"):
            near(bad)
    for pts in ([], [0.0, 0.0], [1.0, 0.0]):
        with pytest.raises(ValueError, match="strictly increasing"):
            NearestPoint(pts)
    assert NearestPoint([0.3])(-7.0) == 0
