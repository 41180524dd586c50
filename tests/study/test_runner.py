"""The study's runner (study/runner.py): which estimator a run uses and records, a scenario's plant
mismatch reaching the plant only, and a name that would leave the output folder writing nothing."""

import json
import math

import pytest

import gsmpc as gs
from gsmpc.cli import main
from gsmpc.model.params import PARAMS
from gsmpc.study.disturbances import TriangularPulse
from gsmpc.study.scenarios import load_scenarios

from scenario_util import GOOD, write


# -- [scenario.estimator] ---------------------------------------------------------------------------

ONE = '[[scenario]]\nname = "e"\nx_d = 1.0\ncases = ["A"]\nduration = 2.0\n'

ENCODERS_TOML = 'sensor = { measure = ["x", "theta"] }\n'


def test_plant_mismatch_reaches_the_plant_only(tmp_path):
    """[scenario.plant] changes the simulated plant; the controller keeps Table 1."""
    from gsmpc.control import Controller
    from gsmpc.study.runner import WORKSHOP, RunOptions

    (sc,) = load_scenarios(write(tmp_path, GOOD)).values()
    plant = WORKSHOP.plant("mujoco", sc.plant_params)
    assert plant.params.M == 1.2 and plant.params.eta == 9.0
    ctrl = WORKSHOP.controller(RunOptions().config)
    assert isinstance(ctrl, Controller) and ctrl.params == PARAMS
    assert math.isclose(float(plant.model.body("cart").mass[0]), 1.2)
    _ = TriangularPulse


@pytest.mark.parametrize("text, cli, want", [
    ("", [], "none"),  # the exact sensor: the paper's exact state
    ('[scenario.estimator]\nkind = "kalman"\n', [], "kalman"),
    ('[scenario.estimator]\nkind = "own"\n', ["--controller", "lqr"], "kalman"),
    ('[scenario.estimator]\nkind = "kalman"\n', ["--estimator", "ekf"], "ekf"),  # the option overrides the file
    (ENCODERS_TOML, [], "kalman"),
])
def test_the_run_uses_and_records_the_scenarios_estimator(tmp_path, text, cli, want):
    out = tmp_path / "runs"
    code = main(["--scenario-file", str(write(tmp_path, ONE + text)), "--out", str(out), "--quiet", "--no-mcap",
                 "--no-rerun", "--no-figure", *cli])
    assert code == 0
    meta = json.loads((out / "e" / "metrics.json").read_text())
    assert meta["estimator"] == want, meta
    header = (out / "e" / "A.csv").read_text().splitlines()[0].split(",")
    assert ("d_cart_hat" in header) == (want != "none"), header


def test_a_name_that_would_leave_the_output_folder_writes_nothing(tmp_path):
    with pytest.raises(ValueError, match="name must be lowercase"):
        gs.run_study([gs.Scenario(name="../escaped", x_d=1.0)], gs.RunOptions(out=tmp_path / "out"))
    assert not (tmp_path / "escaped").exists()
