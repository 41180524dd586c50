"""Scenario files: the paper's six as data, a user's own file through the CLI, and every error path
of the parser (each names the file, the scenario, the key and what is allowed)."""

import csv
import json
import math

import pytest

from gsmpc.cli import main
from gsmpc.model.params import PARAMS
from gsmpc.study.disturbances import PULSE_F_CART, PULSE_F_M, HeldGaussian, Step, TriangularPulse, Zero
from gsmpc.study.metrics import settle_deadline
from gsmpc.study.scenarios import SCENARIOS, ScenarioFileError, load_scenarios, parse_scenarios

GOOD = """
[[scenario]]
name = "my-push_1"
x_d = 2.0
duration = 4.0
cases = ["A", "C"]
seed = 11
settle_by = 3.5
f_M = { kind = "step", value = 3.0, t_start = 1.0 }
[scenario.plant]
M = 1.2
eta = 9.0
[scenario.initial]
theta = 0.1
x_dot = -0.5
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_the_paper_file_gives_todays_six_scenarios():
    # the disturbances of every case are today's, sample for sample
    for name, sc in SCENARIOS.items():
        assert sc.duration == 30.0 and sc.initial == (0.0,) * 4 and sc.plant_params == PARAMS
        for case, (on_m, on_M) in {"A": (0, 0), "B": (1, 0), "C": (0, 1), "D": (1, 1)}.items():
            f_m, f_M = sc.disturbances(case)
            if name.startswith("pulse"):
                assert f_m == (PULSE_F_M if on_m else Zero("f_m"))
                assert f_M == (PULSE_F_CART if on_M else Zero("f_M"))
            else:
                for f, on, sigma, stream in ((f_m, on_m, 0.5, 0), (f_M, on_M, 1.0, 1)):
                    if on:
                        ref = HeldGaussian(sigma, 0.01, 0, 31.0, stream=stream)
                        assert isinstance(f, HeldGaussian) and (f.samples == ref.samples).all()
                    else:
                        assert not f.active
    # today's settle deadlines, now derived from the length of the move
    assert [settle_deadline(SCENARIOS[n]) for n in ("pulse_xd1", "pulse_xd20", "pulse_xd40")] == [8.0, 8.0, 15.0]


def test_a_good_file_parses_into_its_values(tmp_path):
    (sc,) = load_scenarios(write(tmp_path, GOOD)).values()
    assert sc.name == "my-push_1" and sc.x_d == 2.0 and sc.duration == 4.0 and sc.cases == ("A", "C")
    assert sc.seed == 11 and sc.settle_by == 3.5 and settle_deadline(sc) == 3.5
    assert sc.plant_params == PARAMS.replace(M=1.2, eta=9.0)
    assert sc.initial == (0.0, -0.5, 0.1, 0.0)
    f_m, f_M = sc.disturbances("C")
    assert not f_m.active and f_M == Step(3.0, 1.0, "f_M")
    assert f_M(0.99) == 0.0 and f_M(1.0) == 3.0
    assert not sc.noisy


def test_derived_settle_deadline_uses_the_move_not_the_exact_target(tmp_path):
    text = '[[scenario]]\nname = "a"\nx_d = 33.0\n[scenario.initial]\nx = 1.0\n'
    (sc,) = load_scenarios(write(tmp_path, text)).values()
    assert settle_deadline(sc) == pytest.approx(0.375 * 32.0)


@pytest.mark.parametrize("text, needle", [
    ("[[scenario]]\nx_d = 1.0\n", "name is required"),
    ('[[scenario]]\nname = "a"\n', "scenario 'a': x_d is required"),
    ('[[scenario]]\nname = "A b"\nx_d = 1.0\n', "name must be lowercase letters, digits"),
    ('[[scenario]]\nname = "all"\nx_d = 1.0\n', "name must not be 'all'"),
    ('[[scenario]]\nname = "a"\nx_d = "far"\n', "x_d must be a number"),
    ('[[scenario]]\nname = "a"\nx_d = true\n', "x_d must be a number"),
    ('[[scenario]]\nname = "a"\nx_d = nan\n', "x_d must be finite"),
    ('[[scenario]]\nname = "a"\nx_d = inf\n', "x_d must be finite"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nduration = 0\n', "duration must be >= 0.1 and <= 3600"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nduration = 1e9\n', "duration must be >= 0.1 and <= 3600"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\ncases = ["E"]\n', "unknown case(s) ['E']"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\ncases = ["A", "A"]\n', "lists a case twice"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\ncases = []\n', "non-empty list"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nseed = -1\n', "seed must be an integer in 0 .. 2**63-1"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nseed = 1.5\n', "seed must be an integer"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nspeed = 3\n', "speed is not a scenario key; valid keys: name, x_d"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nsettle_by = -2\n', "settle_by must be > 0"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_m = 3\n', "f_m must be a table"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_m = { kind = "sine" }\n',
     "f_m.kind must be one of 'none', 'pulse', 'gauss', 'step'"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_m = { sigma = 1.0 }\n', "f_m.kind must be one of"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_M = { kind = "gauss" }\n', "f_M.sigma is required for kind = 'gauss'"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_M = { kind = "gauss", sigma = -1 }\n', "f_M.sigma must be >= 0"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_M = { kind = "gauss", sigma = 1, hold = 0 }\n', "f_M.hold must be >= 0.001 (the physics step)"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_M = { kind = "step", value = 1, width = 2 }\n',
     "f_M.width is not a key of [f_M]; valid keys: value, t_start"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_M = { kind = "pulse", t_start = 3, t_peak = 2, t_end = 4, peak = 1 }\n',
     "pulse times must satisfy 0 <= t_start < t_peak < t_end"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nf_M = { kind = "step", value = inf }\n', "f_M.value must be finite"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\n[scenario.plant]\ng = 3.0\n', "plant.g is not a key of [plant]; valid keys: M, m, l, eta"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\n[scenario.plant]\nM = 0\n', "plant.M must be > 0"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\n[scenario.plant]\nm = true\n', "plant.m must be a number"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\n[scenario.plant]\neta = -1\n', "plant.eta must be >= 0"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\n[scenario.initial]\ntheta = inf\n', "initial.theta must be finite"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\n[scenario.initial]\nphi = 0\n', "initial.phi is not a key of [initial]"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\n[[scenario]]\nname = "a"\nx_d = 2.0\n', "'a' is defined twice"),
    ('[scenarios]\nname = "a"\n', "unknown top-level key 'scenarios'"),
    ('title = "x"\n', "unknown top-level key 'title'"),
    ("", "no [[scenario]] tables"),
    ('[[scenario]]\nname = "a"\nx_d = 1.0\nx_d = 2.0\n', "malformed TOML"),
    ('[[scenario]\nname = "a"\n', "malformed TOML"),
])
def test_every_bad_file_is_named_with_the_key_and_the_rule(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(ScenarioFileError) as e:
        load_scenarios(path)
    assert str(path) in str(e.value) and needle in str(e.value), str(e.value)


def test_the_scenario_is_named_in_the_message():
    doc = {"scenario": [{"name": "ok", "x_d": 1.0}, {"name": "bad_one", "x_d": 1.0, "duration": -1}]}
    with pytest.raises(ScenarioFileError, match=r"f\.toml: scenario 'bad_one': duration"):
        parse_scenarios(doc, "f.toml")


def test_a_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioFileError, match="cannot read the scenario file"):
        load_scenarios(tmp_path / "nope.toml")


def test_cli_runs_a_users_file_with_todays_layout(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    out = tmp_path / "runs"
    assert main(["--scenario-file", str(path), "--out", str(out), "--quiet", "--no-mcap", "--no-rerun",
                 "--plant", "ode"]) == 0
    d = out / "my-push_1"
    assert sorted(p.name for p in d.iterdir()) == ["A.csv", "C.csv", "metrics.json", "my-push_1.png"]
    with open(d / "C.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 200  # 4 s at Ts = 0.02
    assert float(rows[0]["theta"]) == 0.1 and float(rows[0]["x_dot"]) == -0.5  # X0 from the file
    f_M = [float(r["f_M"]) for r in rows]
    assert f_M[49] == 0.0 and f_M[50] == 3.0 and f_M[-1] == 3.0  # the step from t = 1 s
    m = json.loads((d / "metrics.json").read_text())
    assert set(m["cases"]) == {"A", "C"} and m["scenario_file"] == str(path)
    assert "plant M = 1.2, eta = 9" in m["description"]


def test_cli_list_shows_a_files_scenarios(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    assert main(["--scenario-file", str(path), "--list"]) == 0
    out = capsys.readouterr().out
    assert "my-push_1" in out and str(path) in out


@pytest.mark.parametrize("args, needle", [
    (["--scenario-file", "{bad}"], "x_d must be finite"),
    (["--scenario-file", "{good}", "--scenario", "other"], "unknown scenario 'other'; valid scenarios: my-push_1"),
    (["--scenario-file", "{good}", "--case", "B"], "--case B: scenario 'my-push_1' has cases A, C"),
])
def test_cli_bad_files_exit_2(tmp_path, capsys, args, needle):
    files = {"{good}": str(write(tmp_path, GOOD, "good.toml")),
             "{bad}": str(write(tmp_path, '[[scenario]]\nname = "a"\nx_d = nan\n', "bad.toml"))}
    args = [files.get(a, a) for a in args]
    with pytest.raises(SystemExit) as e:
        main(args + ["--out", str(tmp_path / "runs")])
    assert e.value.code == 2
    assert needle in capsys.readouterr().err


def test_plant_mismatch_reaches_the_plant_only(tmp_path):
    """[scenario.plant] changes the simulated plant; the controller keeps Table 1."""
    from gsmpc.control import Controller
    from gsmpc.study.runner import RunOptions, WORKSHOP

    (sc,) = load_scenarios(write(tmp_path, GOOD)).values()
    plant = WORKSHOP.plant("mujoco", sc.plant_params)
    assert plant.params.M == 1.2 and plant.params.eta == 9.0
    ctrl = WORKSHOP.controller(RunOptions().config)
    assert isinstance(ctrl, Controller) and ctrl.params == PARAMS
    assert math.isclose(float(plant.model.body("cart").mass[0]), 1.2)
    _ = TriangularPulse


# -- [scenario.estimator] ---------------------------------------------------------------------------

ONE = '[[scenario]]\nname = "e"\nx_d = 1.0\ncases = ["A"]\nduration = 2.0\n'
ENCODERS = 'sensor = { measure = ["x", "theta"] }\n'


@pytest.mark.parametrize("kind", ["none", "kalman", "ekf", "own"])
def test_a_scenario_names_its_estimator(tmp_path, kind):
    (sc,) = load_scenarios(write(tmp_path, ONE + f'[scenario.estimator]\nkind = "{kind}"\n')).values()
    assert sc.estimator == kind and f"estimator {kind}" in sc.description


def test_without_an_estimator_table_the_sensor_decides():
    from gsmpc.study.scenarios import all_shipped

    shipped = all_shipped()
    for name, sc in shipped.items():  # the paper's own: none named, exact sensor, so no estimator
        assert (sc.estimator is None) == (sc.source == "paper.toml"), name
    assert SCENARIOS["pulse_xd1"].estimator_for("kalman") == "none"
    assert shipped["push_xd1"].estimator_for("ekf") == "ekf"  # beyond.toml: the controller's own
    assert shipped["pulse_xd1_encoders"].estimator_for("kalman") == "kalman"


@pytest.mark.parametrize("text, needle", [
    ('[scenario.estimator]\nkind = "ukf"\n',
     "scenario 'e': estimator.kind must be one of 'none', 'kalman', 'ekf', 'own', got 'ukf'"),
    ('[scenario.estimator]\nkind = 3\n', "estimator.kind must be one of 'none', 'kalman', 'ekf', 'own', got 3"),
    ('[scenario.estimator]\nq = 1.0\nkind = "ekf"\n', "estimator.q is not a setting; valid keys: kind, q_position, q_velocity, w_cart"),
    ('estimator = "ekf"\n', "estimator must be a table, got 'ekf'"),
    (ENCODERS + '[scenario.estimator]\nkind = "none"\n',
     "estimator.kind 'none' needs the full state, but the sensor measures only ['x', 'theta']"),
])
def test_a_bad_estimator_exits_2_naming_the_file_the_key_and_the_kinds(tmp_path, capsys, text, needle):
    path = write(tmp_path, ONE + text)
    with pytest.raises(SystemExit) as e:
        main(["--scenario-file", str(path), "--out", str(tmp_path / "runs")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert str(path) in err and needle in err, err


def test_the_api_refuses_what_the_file_refuses():
    from dataclasses import replace

    from gsmpc.plant.sensors import ENCODERS as MEASURE_ENCODERS, SensorSettings

    with pytest.raises(ValueError, match="estimator.kind must be one of 'none', 'kalman', 'ekf', 'own', got 'ukf'"):
        replace(SCENARIOS["pulse_xd1"], estimator="ukf")
    with pytest.raises(ValueError, match="needs the full state"):
        replace(SCENARIOS["pulse_xd1"], estimator="none", sensor=SensorSettings(measure=MEASURE_ENCODERS))


@pytest.mark.parametrize("text, cli, want", [
    ("", [], "none"),  # the exact sensor: the paper's exact state
    ('[scenario.estimator]\nkind = "kalman"\n', [], "kalman"),
    ('[scenario.estimator]\nkind = "own"\n', ["--controller", "lqr"], "kalman"),
    ('[scenario.estimator]\nkind = "kalman"\n', ["--estimator", "ekf"], "ekf"),  # the option overrides the file
    (ENCODERS, [], "kalman"),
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
