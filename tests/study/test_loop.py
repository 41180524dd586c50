"""The closed loop and a case (study/loop.py): a case runs only its scenario's cases and at least two
control periods; a simulation whose physics diverges fails, loudly: the loop stops at the first
state that left physics (not finite, or beyond DIVERGED_STATE), the case is marked with the time
and fails the study's criteria."""

from dataclasses import replace

import numpy as np
import pytest

import gsmpc as gs
from gsmpc.control import Controller, ControllerConfig
from gsmpc.control.mpc import MPCSettings
from gsmpc.model.params import PARAMS
from gsmpc.plant.mujoco import MujocoPlant
from gsmpc.plant.ode import OdePlant
from gsmpc.study.loop import run_case
from gsmpc.study.scenarios import MAX_PLANT_RATE, SCENARIOS, Scenario


STIFF = PARAMS.replace(eta=1e12)  # eta / M = 1e12 1/s: RK4 at 1 ms diverges in its first step
TILTED = Scenario("tilted", 0.0, cases=("A",), duration=2.0, initial=(0.0, 0.0, 0.3, 0.0))


@pytest.fixture(scope="module")
def controller():
    return Controller(ControllerConfig())  # the shipped tuning


@pytest.mark.parametrize("plant_cls", [MujocoPlant, OdePlant])
def test_a_diverged_run_fails_with_the_time_it_diverged(plant_cls, controller):
    res = run_case(TILTED, "A", plant_cls(STIFF), controller)
    assert res.metrics["diverged"] == pytest.approx(0.02)  # the first control step after the blow-up
    assert not res.passed and res.failures[0].startswith("diverged: the simulated state left physics at t = 0.02 s")
    assert len(res.trace["t"]) == 1  # no row of the diverged state
    assert np.isfinite(res.trace["x"]).all()


def test_a_sane_plant_never_diverges_and_says_so(controller):
    res = run_case(Scenario("near", 0.0, cases=("A",), duration=5.0, initial=(0.0, 0.0, 0.1, 0.0)), "A",
                   MujocoPlant(), controller)
    assert res.metrics["diverged"] is None and res.passed, res.failures


def test_a_divergence_in_the_last_period_is_seen():
    from gsmpc.study.disturbances import Zero
    from gsmpc.study.loop import closed_loop

    class LateBlowUp:
        """The ODE plant, whose state is lost after its fifth period's physics."""

        def __init__(self):
            self.inner = OdePlant()
            self.dt, self.params, self.k = self.inner.dt, self.inner.params, 0

        def reset(self, X0):
            self.k = 0
            return self.inner.reset(X0)

        def hold(self, u, runs):
            self.inner.hold(u, runs)
            self.k += 1

        @property
        def state(self):
            return np.full(4, np.nan) if self.k >= 5 else self.inner.state

    c = Controller(ControllerConfig(mpc=MPCSettings(horizon=10)))
    trace = closed_loop(LateBlowUp(), c, 0.0, Zero(), Zero(), 0.1)
    assert trace.n == 5 and trace.diverged == pytest.approx(0.1)


def test_the_edge_of_the_bound_integrates(controller):
    """eta / M at the bound: the plant stays finite (RK4's limit is 2785 1/s at 1 ms)."""
    sc = Scenario("edge", 0.0, cases=("A",), duration=2.0, initial=(0.0, 0.0, 0.3, 0.0),
                  plant=(("eta", MAX_PLANT_RATE),))
    res = run_case(sc, "A", MujocoPlant(sc.plant_params), controller)
    assert res.metrics["diverged"] is None


def test_run_case_runs_only_the_scenarios_cases():
    sc = replace(SCENARIOS["pulse_xd1"], cases=("A",), duration=1.0)
    with pytest.raises(ValueError, match=r"case 'B' is not one of scenario 'pulse_xd1'\'s cases \(A\)"):
        gs.run_case(sc, "B", gs.MujocoPlant(), gs.Controller())


def test_run_case_needs_two_control_periods():
    sc = replace(SCENARIOS["pulse_xd1"], duration=1.0)
    with pytest.raises(ValueError, match="shorter than two control periods"):
        gs.run_case(sc, "A", gs.MujocoPlant(), gs.Controller(), duration=0.02)


def test_a_trace_keeps_its_rows_and_makes_one_typed_column_per_field():
    from gsmpc.model.fields import Field
    from gsmpc.study.loop import Trace

    fields = (Field("t", "s", "number", ""), Field("k", "", "integer", ""), Field("ok", "", "boolean", ""),
              Field("status", "", "string", ""))
    tr = Trace(2, fields)
    assert tr.arrays()["t"].shape == (0,) and tr.n == 0
    tr.append({"t": 0.5, "k": 3, "ok": True, "status": "solved"})
    tr.append({"t": np.float64(1.5), "k": 4.0})  # a row without some fields: 0 there
    tr.append({"t": 2, "k": np.int64(5), "ok": False, "status": "fallback"})  # beyond the capacity: kept
    a = tr.arrays()
    assert tr.n == 3 and list(a) == ["t", "k", "ok", "status"]
    assert a["t"].dtype == np.float64 and a["t"].tolist() == [0.5, 1.5, 2.0]
    assert a["k"].dtype == np.int64 and a["k"].tolist() == [3, 4, 5]
    assert a["ok"].dtype == bool and a["ok"].tolist() == [True, False, False]
    assert a["status"].dtype == object and a["status"].tolist() == ["solved", 0, "fallback"]
    assert len(tr.step_time) == 2  # preallocated for the capacity (the loop's own steps)
