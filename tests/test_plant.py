"""The plant interface: hold() is step() repeated, state and reset round-trip, names not indices."""

import numpy as np
import pytest

from gsmpc.plant import PLANTS, MujocoPlant, OdePlant, make_plant


@pytest.mark.parametrize("cls", [MujocoPlant, OdePlant])
def test_hold_equals_repeated_steps(cls, rng):
    f_m = np.repeat(rng.normal(size=5), 4)  # runs of equal values, then changes
    f_M = np.concatenate([np.zeros(10), np.linspace(0, 3, 10)])
    a, b = cls(), cls()
    X0 = [0.1, -0.2, 0.05, 0.3]
    a.reset(X0)
    b.reset(X0)
    a.hold(7.0, f_m, f_M)
    for fm, fM in zip(f_m, f_M):
        b.step(7.0, fm, fM)
    assert np.array_equal(a.state, b.state)


@pytest.mark.parametrize("name", list(PLANTS))
def test_reset_and_state_round_trip(name):
    p = make_plant(name)
    X0 = np.array([1.5, -0.5, 0.2, 0.7])
    np.testing.assert_array_equal(p.reset(X0), X0)
    np.testing.assert_array_equal(p.state, X0)
    assert p.dt == pytest.approx(0.001)


def test_disturbances_reach_the_named_bodies():
    p = MujocoPlant()
    p.apply(5.0, 2.0, 3.0)
    assert p.data.ctrl[p.model.actuator("force").id] == 5.0
    np.testing.assert_array_equal(p.data.xfrc_applied[p.model.body("pole").id], [-2.0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(p.data.xfrc_applied[p.model.body("cart").id], [-3.0, 0, 0, 0, 0, 0])


def test_unknown_plant_lists_the_valid_ones():
    with pytest.raises(ValueError, match="valid plants: mujoco, ode"):
        make_plant("bullet")
