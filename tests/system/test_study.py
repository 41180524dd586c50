"""The full study: all 24 cases on MuJoCo pass the criteria, with the exact state and with the
default estimator (slow: run with `pytest -m slow`)."""

import pytest

from gsmpc.control import Controller
from gsmpc.control.estimator import make_estimator
from gsmpc.plant.mujoco import MujocoPlant
from gsmpc.study.scenarios import CASES, SCENARIOS
from gsmpc.study.loop import run_case


@pytest.mark.slow
@pytest.mark.parametrize("estimator", ["none", "kalman"])
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_all_cases_pass(name, estimator):
    sc = SCENARIOS[name]
    plant, ctrl = MujocoPlant(), Controller()
    est = make_estimator(estimator, sc.sensor, ctrl.Ts)
    failures = {}
    for case in CASES:
        res = run_case(sc, case, plant, ctrl, sc.duration, estimator=est)
        if res.failures:
            failures[case] = res.failures
    assert not failures, failures
