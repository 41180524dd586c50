"""The saturated LQR baseline: a governed step on the ODE plant, and its gain."""

import math

import numpy as np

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
