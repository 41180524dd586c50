"""The paper's controller (control/gsmpc.py): govern -> schedule -> solve, with its diagnostics; the
reference governor seen through it."""

import math

import numpy as np
import pytest

from gsmpc.control import Controller, ControllerConfig
from gsmpc.control.governor import GOVERNOR_LEAD, governed_target
from gsmpc.control.gsmpc import GSMPC, SCHEDULE_FIELDS, SingleMPC
from gsmpc.control.mpc import MPCSettings
from gsmpc.logs.records import CONTROLLER_FIELD
from gsmpc.model.linearize import OPERATING_ANGLES, ModelKind, linearize
from gsmpc.model.params import Params
from gsmpc.plant.ode import OdePlant
from gsmpc.study.disturbances import Zero
from gsmpc.study.loop import closed_loop


FAST = MPCSettings(horizon=10)


# -- the scheduled MPC as a controller --------------------------------------------------------------

def test_fields_start_with_the_active_index():
    assert SCHEDULE_FIELDS[0] == CONTROLLER_FIELD
    assert [f.name for f in SCHEDULE_FIELDS] == ["controller", "theta_i", "x_target", "qp_status", "solve_time",
                                                 "qp_iter", "fallback"]
    assert [f.name for f in SCHEDULE_FIELDS if f.wall_clock] == ["solve_time"]
    assert GSMPC.FIELDS == SingleMPC.FIELDS == SCHEDULE_FIELDS


def test_a_step_reports_its_diagnostics():
    c = GSMPC(ControllerConfig(mpc=FAST))
    X = np.array([0.0, 0.0, 0.55, 0.0])
    d = c.step(X, 20.0)
    g = d.diagnostics
    assert list(g) == [f.name for f in SCHEDULE_FIELDS]
    assert g["controller"] == 4 and g["theta_i"] == pytest.approx(math.pi / 6)
    assert g["x_target"] == governed_target(0.0, 20.0, GOVERNOR_LEAD) == 3.0
    assert g["qp_status"] == "solved" and g["fallback"] is False and g["qp_iter"] > 0 and g["solve_time"] > 0
    assert d.event is None and abs(d.u) <= 100.0
    assert c.Ts == FAST.Ts and c.info() == {"operating_angles": list(OPERATING_ANGLES)}


def test_a_switch_is_an_event_naming_both_controllers():
    c = GSMPC(ControllerConfig(mpc=FAST))
    c.step(np.array([0.0, 0.0, 0.0, 0.0]), 1.0)
    d = c.step(np.array([0.0, 0.0, 0.55, 0.0]), 1.0)
    assert d.event == "controller 3 -> 4 (theta_i = +30.0 deg, theta = +31.51 deg)"
    assert c.step(np.array([0.0, 0.0, 0.56, 0.0]), 1.0).event is None


def test_the_previous_input_enters_the_next_step_and_reset_forgets_it():
    X = np.array([0.1, 0.0, 0.02, 0.0])
    a = GSMPC(ControllerConfig(mpc=FAST))
    u1 = a.step(X, 1.0).u
    assert a.u_prev == u1
    a.step(X, 1.0)
    fresh = GSMPC(ControllerConfig(mpc=FAST))
    a.reset()
    assert a.u_prev == 0.0
    d = a.step(X, 1.0)
    assert d.u == pytest.approx(fresh.step(X, 1.0).u, abs=1e-6) and d.event is None


def test_the_delta_u_cost_sees_the_applied_input():
    X = np.array([0.0, 0.0, 0.0, 0.0])
    c = GSMPC(ControllerConfig(mpc=MPCSettings(horizon=10, w_du=10.0)))
    c.u_prev = 50.0  # a large previous input: with a heavy Δu cost u stays near it
    assert c.step(X, 0.0).u > 10.0
    c2 = GSMPC(ControllerConfig(mpc=MPCSettings(horizon=10, w_du=10.0)))
    assert abs(c2.step(X, 0.0).u) < 1e-6


def test_governor_off_shows_the_step():
    c = GSMPC(ControllerConfig(mpc=FAST, governor=None))
    assert c.step(np.zeros(4), 20.0).diagnostics["x_target"] == 20.0


def test_configuration_reaches_the_bank():
    p = Params(M=2.0, m=0.5)
    c = GSMPC(ControllerConfig(mpc=FAST, model="paper", hysteresis=0.05), p)
    s = c.schedule
    assert len(s.controllers) == 7 and s.hysteresis == 0.05
    assert all(m.settings == FAST for m in s.controllers)
    mdl = s.controllers[5].model
    assert mdl.kind is ModelKind.PAPER and mdl.theta_o == pytest.approx(OPERATING_ANGLES[5])
    np.testing.assert_array_equal(mdl.A, linearize(OPERATING_ANGLES[5], FAST.Ts, "paper", p).A)


def test_single_is_one_mpc_at_zero_with_the_same_tuning():
    p = Params(m=0.5)
    c = SingleMPC(ControllerConfig(kind="single", mpc=FAST, model="delta"), p)
    assert c.schedule.points.tolist() == [0.0] and c.info() == {"operating_angles": [0.0]}
    m = c.schedule.controllers[0]
    assert m.settings == FAST and m.model.kind is ModelKind.DELTA
    np.testing.assert_array_equal(m.model.A, linearize(0.0, FAST.Ts, "delta", p).A)
    for th in (0.0, 0.5, -1.0):
        assert c.step(np.array([0.0, 0.0, th, 0.0]), 1.0).diagnostics["controller"] == 0


def test_gsmpc_predicts_with_the_estimated_disturbance():
    """The GSMPC uses d (USES_DISTURBANCE): a push estimate changes its input; d = 0 does not."""
    X = np.array([0.2, 0.1, 0.02, 0.0])
    ctrl = Controller()
    assert type(ctrl).USES_DISTURBANCE is True
    ctrl.reset()
    u_none = ctrl.decide(X, 1.0).u
    ctrl.reset()
    u_zero = ctrl.decide(X, 1.0, np.zeros(2)).u
    ctrl.reset()
    u_push = ctrl.decide(X, 1.0, np.array([3.0, 0.0])).u
    assert u_zero == pytest.approx(u_none, abs=1e-9)
    assert u_push - u_none > 0.5  # a cart push along -x is met by more force along +x at once


def run(governor, duration=1.0, x_d=20.0):
    ctrl = Controller(ControllerConfig(governor=governor))
    tr = closed_loop(OdePlant(), ctrl, x_d, Zero("f_m"), Zero("f_M"), duration)
    return tr.arrays()


def test_the_controller_sees_the_governed_target():
    a = run(GOVERNOR_LEAD, duration=0.2)
    np.testing.assert_allclose(a["x_target"], a["x"] + 3.0)  # 20 m away: always x + 3
    assert np.all(a["x_ref"] == 20.0)  # the logged step is x_d itself


def test_switching_the_governor_off_changes_the_closed_loop():
    on, off = run(GOVERNOR_LEAD), run(None)
    assert np.all(off["x_target"] == 20.0)
    assert not np.allclose(on["u"], off["u"])
    # without the governor the first push is the one for a 20 m error: harder than for 3 m
    assert abs(off["u"][0]) > abs(on["u"][0])
