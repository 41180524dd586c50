"""The saturated LQR baseline: a governed step on the ODE plant, and its gain."""

import math

import numpy as np
import pytest

from gsmpc.control import Controller, ControllerConfig
from gsmpc.control.lqr import LQR
from gsmpc.model.linearize import linearize
from gsmpc.plant import OdePlant
from gsmpc.study.disturbances import Zero
from gsmpc.study.loop import closed_loop


def test_lqr_is_registered_and_stabilizes_the_upright_model():
    ctrl = Controller(ControllerConfig(kind="lqr"))
    assert isinstance(ctrl, LQR) and ctrl.Ts == ControllerConfig().mpc.Ts
    m = linearize(0.0, ctrl.Ts)
    rho = max(abs(np.linalg.eigvals(m.Ad - np.outer(m.Bu, ctrl.K))))
    assert rho < 1.0


def test_lqr_makes_a_governed_5m_step():
    ctrl = Controller(ControllerConfig(kind="lqr"))
    tr = closed_loop(OdePlant(), ctrl, 5.0, Zero(), Zero(), 8.0).arrays()
    assert set(ctrl.FIELDS[i].name for i in range(len(ctrl.FIELDS))) <= set(tr)
    assert np.all(np.abs(tr["u"]) <= 100.0)
    assert np.all(tr["x_target"] - tr["x"] <= 3.0 + 1e-9)  # the governor's lead
    late = tr["t"] >= 7.0
    assert np.abs(tr["x"][late] - 5.0).max() < 0.02
    assert np.abs(tr["theta"][late]).max() < math.radians(0.5)


def test_lqr_decision_keys_are_its_fields():
    ctrl = Controller(ControllerConfig(kind="lqr"))
    d = ctrl.step(np.zeros(4), 10.0)
    assert list(d.diagnostics) == [f.name for f in ctrl.FIELDS]
    assert d.diagnostics["x_target"] == 3.0  # the governor's lead
    assert d.u == max(-100.0, min(100.0, d.diagnostics["u_lqr"]))
    assert d.diagnostics["u_lqr"] == -ctrl.K[0] * (0.0 - 3.0)


# -- the law itself, against an independent Riccati solve ------------------------------------------

def riccati_gain(Ad, Bu, Q, R):
    """K of u = -K x for sum x'Qx + R u^2, by scipy's DARE (independent of gsmpc's dlqr)."""
    import scipy.linalg as sla

    B = Bu.reshape(4, 1)
    P = sla.solve_discrete_are(Ad, B, Q, np.array([[R]]))
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ Ad)[0]


def test_gain_is_the_riccati_gain_of_its_documented_weights():
    from gsmpc.control.lqr import LQR_R
    from gsmpc.control.mpc import MPCSettings
    from gsmpc.model.params import PARAMS

    assert LQR_R == 1e-3  # the decade sweep of its docstring
    p = PARAMS.replace(M=1.7, m=0.6, l=0.4)
    cfg = ControllerConfig(kind="lqr", model="paper", mpc=MPCSettings(Ts=0.05, w_x=2.0, w_theta=3.0, u_max=40.0))
    ctrl = LQR(cfg, p)
    assert ctrl.Ts == 0.05 and ctrl.u_max == 40.0 and ctrl.params is p
    m = linearize(0.0, 0.05, "paper", p)
    want = riccati_gain(m.Ad, m.Bu, np.diag([2.0, 0.0, 3.0, 0.0]), 1e-3)
    np.testing.assert_allclose(ctrl.K, want, rtol=1e-9)
    assert ctrl.info() == {"K": ctrl.K.tolist(), "R": 1e-3}
    # the parameters and weights matter: Table 1 at the default weights is another gain
    assert not np.allclose(LQR(ControllerConfig(kind="lqr")).K, ctrl.K, rtol=1e-3)


def test_step_is_minus_k_times_the_error_from_the_governed_target():
    ctrl = LQR(ControllerConfig(kind="lqr", governor=0.5))
    X = np.array([1.0, 0.3, -0.02, 0.1])
    d = ctrl.step(X, 4.0)  # 3 m away: the governor puts the target 0.5 m ahead
    assert d.diagnostics["x_target"] == 1.5
    e = X - [1.5, 0.0, 0.0, 0.0]
    assert d.diagnostics["u_lqr"] == pytest.approx(-ctrl.K @ e, rel=1e-12)
    assert abs(d.diagnostics["u_lqr"]) < 100.0 and d.u == d.diagnostics["u_lqr"]
    assert d.diagnostics["controller"] == 0
    assert d.event is None


def test_solve_time_is_the_wall_time_of_the_step():
    import time

    from gsmpc.control.lqr import LQR_FIELDS

    ctrl = LQR(ControllerConfig(kind="lqr"))
    t0 = time.perf_counter()
    d = ctrl.step(np.array([0.1, 0.0, 0.0, 0.0]), 0.0)
    t1 = time.perf_counter()
    assert 0.0 <= d.diagnostics["solve_time"] <= t1 - t0
    # the one field that is wall clock (not reproducible run to run), the others are
    assert [f.name for f in LQR_FIELDS if f.wall_clock] == ["solve_time"]


@pytest.mark.parametrize("sign", [+1, -1])
def test_step_saturates_on_each_side(sign):
    from gsmpc.control.mpc import MPCSettings

    ctrl = LQR(ControllerConfig(kind="lqr", mpc=MPCSettings(u_max=20.0)))
    X = np.array([0.0, 0.0, sign * 0.4, 0.0])
    d = ctrl.step(X, 0.0)
    u_lin = d.diagnostics["u_lqr"]
    assert abs(u_lin) > 20.0 and u_lin == pytest.approx(-ctrl.K[2] * sign * 0.4)
    assert d.u == math.copysign(20.0, u_lin)


def test_no_memory():
    ctrl = LQR(ControllerConfig(kind="lqr"))
    X = np.array([0.2, 0.0, 0.01, 0.0])
    first = ctrl.step(X, 1.0).u
    ctrl.step(np.array([5.0, 1.0, 0.2, 0.0]), -3.0)
    ctrl.reset()
    assert ctrl.step(X, 1.0).u == first
