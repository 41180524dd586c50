"""Closed-loop behaviour: regulation from a tilt, and the ODE plant against MuJoCo in the loop."""

import math

import numpy as np
import pytest

from gsmpc.control import Controller, ControllerConfig
from gsmpc.study.disturbances import Zero
from gsmpc.plant import MujocoPlant, OdePlant
from gsmpc.study.scenarios import get_scenario
from gsmpc.study.loop import closed_loop, run_case


def test_single_mpc_returns_upright_from_5_degrees():
    ctrl = Controller(ControllerConfig(kind="single"))
    duration = 6.0
    tr = closed_loop(OdePlant(), ctrl, 0.0, Zero(), Zero(), duration,
                     X0=(0.0, 0.0, math.radians(5.0), 0.0)).arrays()
    assert np.all(np.abs(tr["u"]) <= 100.0)
    assert abs(tr["u"]).max() > 1.0  # it did act
    assert np.all(tr["controller"] == 0)
    late = tr["t"] >= duration - 1.0
    assert np.abs(tr["theta"][late]).max() < math.radians(0.05)
    assert np.abs(tr["x"][late]).max() < 0.01 and np.abs(tr["x_dot"][late]).max() < 0.01
    assert not tr["fallback"].any()


@pytest.mark.parametrize("case", ["D"])
def test_mujoco_and_ode_agree_in_the_loop(case):
    """pulse_xd20 case D (the long step and both pulses) on both plants, the same controller."""
    sc = get_scenario("pulse_xd20")
    runs = [run_case(sc, case, plant, Controller(), duration=20.0) for plant in (MujocoPlant(), OdePlant())]
    a, b = runs[0].trace, runs[1].trace
    assert np.abs(a["x"] - b["x"]).max() <= 1e-3
    assert np.abs(a["theta"] - b["theta"]).max() <= 1e-3
    assert np.array_equal(a["controller"], b["controller"])
    assert runs[0].metrics["peak_theta"] > math.radians(30)  # a large motion was compared


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pulse_xd1", "pulse_xd20", "pulse_xd40"])
def test_mujoco_and_ode_agree_over_the_pulse_scenarios(name):
    sc = get_scenario(name)
    for case in "ABCD":
        a, b = (run_case(sc, case, plant, Controller(), duration=sc.duration).trace
                for plant in (MujocoPlant(), OdePlant()))
        assert np.abs(a["x"] - b["x"]).max() <= 1e-3, case
        assert np.abs(a["theta"] - b["theta"]).max() <= 1e-3, case
