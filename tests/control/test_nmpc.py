"""The nonlinear MPC baseline: a short step on the ODE plant."""

import math

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the nmpc controller needs CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import Controller, ControllerConfig  # noqa: E402
from gsmpc.control.nmpc import NMPC, NMPCSettings  # noqa: E402
from gsmpc.plant import OdePlant  # noqa: E402
from gsmpc.study.disturbances import Zero  # noqa: E402
from gsmpc.study.loop import closed_loop  # noqa: E402


def test_nmpc_makes_a_1m_step():
    ctrl = Controller(ControllerConfig(kind="nmpc"))
    assert isinstance(ctrl, NMPC) and ctrl.Ts == NMPCSettings().Ts
    tr = closed_loop(OdePlant(), ctrl, 1.0, Zero(), Zero(), 3.0).arrays()
    assert {f.name for f in ctrl.FIELDS} <= set(tr)
    ctrl.reset()
    assert list(ctrl.step(np.zeros(4), 1.0).diagnostics) == [f.name for f in ctrl.FIELDS]
    assert np.all(np.abs(tr["u"]) <= 100.0)
    assert not tr["fallback"].any()
    assert tr["x"].min() < -0.01  # the non-minimum-phase start: it backs up to tip the pole forward
    late = tr["t"] >= 2.5
    assert np.abs(tr["x"][late] - 1.0).max() < 0.02
    assert np.abs(tr["theta"][late]).max() < math.radians(2.0)
