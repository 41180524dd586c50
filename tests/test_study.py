"""The full study: all 24 cases on MuJoCo pass the criteria (slow: run with `pytest -m slow`)."""

import pytest

from gsmpc.control import Controller
from gsmpc.plant.mujoco import MujocoPlant
from gsmpc.study.scenarios import CASES, SCENARIOS
from gsmpc.study.loop import run_case


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_all_cases_pass(name):
    sc = SCENARIOS[name]
    plant, ctrl = MujocoPlant(), Controller()
    failures = {}
    for case in CASES:
        res = run_case(sc, case, plant, ctrl, sc.duration)
        if res.failures:
            failures[case] = res.failures
    assert not failures, failures
