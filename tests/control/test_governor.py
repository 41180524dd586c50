"""The reference governor: the MPC sees a target at most GOVERNOR_LEAD from the cart."""

import numpy as np
import pytest

from gsmpc.control import ControllerConfig
from gsmpc.control.governor import GOVERNOR_LEAD, governed_target


def test_the_default_lead_is_three_metres():
    assert GOVERNOR_LEAD == 3.0  # docs/tuning.md: the lead at which the cart runs as fast as the pole allows
    assert ControllerConfig().governor == GOVERNOR_LEAD


@pytest.mark.parametrize("x, x_d, lead, seen", [
    (0.0, 1.0, 3.0, 1.0),  # within the lead: the step itself
    (0.0, 3.0, 3.0, 3.0),  # exactly at the lead
    (0.0, 3.5, 3.0, 3.0),  # beyond: clipped to x + lead
    (0.0, 40.0, 3.0, 3.0),
    (10.0, 40.0, 3.0, 13.0),  # the lead is from the cart, not from the origin
    (0.0, -1.0, 3.0, -1.0),  # negative moves, both sides
    (0.0, -3.0, 3.0, -3.0),
    (0.0, -40.0, 3.0, -3.0),
    (-10.0, -40.0, 3.0, -13.0),
    (50.0, 40.0, 3.0, 47.0),  # the cart beyond the target: back toward it
    (41.0, 40.0, 3.0, 40.0),
    (0.0, 40.0, 0.5, 0.5),  # the lead given, not a constant
    (0.0, -40.0, 0.5, -0.5),
    (0.0, 40.0, None, 40.0),  # None: the plain step
    (7.0, -40.0, None, -40.0),
])
def test_governed_target(x, x_d, lead, seen):
    got = governed_target(x, x_d, lead)
    assert got == pytest.approx(seen, abs=1e-12)
    assert type(got) is float


def test_target_never_more_than_the_lead_away(rng):
    for x, x_d in rng.uniform(-50, 50, (200, 2)):
        g = governed_target(x, x_d, 3.0)
        assert abs(g - x) <= 3.0 + 1e-12
        assert abs(g - x_d) == pytest.approx(max(0.0, abs(x_d - x) - 3.0), abs=1e-9)
        assert np.sign(g - x) == np.sign(x_d - x)
