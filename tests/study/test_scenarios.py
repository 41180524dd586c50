"""Scenarios as data (study/scenarios.py): the registry and the shipped files, the Scenario's defaults,
derived properties, descriptions and validation (what the file parser refuses, the Python API
refuses too), and each case letter against the disturbances it switches on."""

import dataclasses
import math

import numpy as np
import pytest

import gsmpc as gs
from gsmpc.cli import main
from gsmpc.model.params import PARAMS
from gsmpc.plant.sensors import ENCODERS, SensorSettings
from gsmpc.study.disturbances import PULSE_F_CART, PULSE_F_M, DisturbanceSpec, HeldGaussian, TriangularPulse, Zero
from gsmpc.study.metrics import settle_deadline
from gsmpc.study.scenarios import (CASES, MAX_NAME, MAX_PLANT_RATE, MIN_DURATION, SCENARIOS, SHIPPED_FILES, Scenario,
                                   ScenarioFileError, UnknownScenario, all_shipped, get_scenario, load_scenarios,
                                   shipped_scenarios)

from scenario_util import parse


DT = 0.001  # [s] the physics step

T30 = np.arange(30000) * DT  # every physics step of a 30 s case, computed as the loop does


NAMES = ["pulse_xd1", "pulse_xd20", "pulse_xd40", "gauss_xd1", "gauss_xd20", "gauss_xd40"]


def test_registry_holds_the_six_scenarios():
    assert list(SCENARIOS) == NAMES
    assert list(CASES) == ["A", "B", "C", "D"]
    for name in NAMES:
        s = get_scenario(name)
        assert s.name == name and s.x_d == float(name.rsplit("xd", 1)[1]) and s.duration >= 30.0
        assert s.noisy == name.startswith("gauss")


def test_scenarios_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SCENARIOS["pulse_xd1"].x_d = 5.0


def test_unknown_scenario_lists_the_valid_ones():
    with pytest.raises(UnknownScenario) as e:
        get_scenario("pulse_xd2")
    assert all(n in str(e.value) for n in NAMES)


def test_the_minimal_scenario_takes_the_defaults():
    s = parse()
    assert s == Scenario("s", 1.0, source="f.toml")
    assert (s.duration, s.cases, s.seed, s.plant, s.initial, s.settle_by) == \
        (30.0, ("A", "B", "C", "D"), 0, (), (0.0, 0.0, 0.0, 0.0), None)
    assert s.f_m == DisturbanceSpec() and s.f_M == DisturbanceSpec() and s.source == "f.toml"
    assert not s.noisy and s.plant_params is PARAMS


def test_paper_file_is_the_six_scenarios():
    assert list(SCENARIOS) == ["pulse_xd1", "pulse_xd20", "pulse_xd40", "gauss_xd1", "gauss_xd20", "gauss_xd40"]
    assert shipped_scenarios("paper") == SCENARIOS
    assert [s.x_d for s in SCENARIOS.values()] == [1.0, 20.0, 40.0] * 2
    assert [s.noisy for s in SCENARIOS.values()] == [False] * 3 + [True] * 3
    assert all(s.duration == 30.0 and s.cases == tuple("ABCD") and s.settle_by is None for s in SCENARIOS.values())
    f_m, f_M = SCENARIOS["pulse_xd20"].disturbances("D")
    assert isinstance(f_m, TriangularPulse) and isinstance(f_M, TriangularPulse)
    with pytest.raises(ValueError, match="unknown scenario group 'x'; valid: paper"):
        shipped_scenarios("x")


def test_get_scenario_names_the_valid_ones():
    assert get_scenario("gauss_xd1") is SCENARIOS["gauss_xd1"]
    pool = {"mine": parse()}
    assert get_scenario("mine", pool) is pool["mine"]
    with pytest.raises(UnknownScenario) as e:
        get_scenario("nope")
    shipped = [n for g in SHIPPED_FILES for n in shipped_scenarios(g)]
    assert str(e.value) == f"unknown scenario 'nope'; valid scenarios: {', '.join(shipped)} (or 'all')"
    assert str(e.value).startswith("unknown scenario 'nope'; valid scenarios: pulse_xd1, pulse_xd20, pulse_xd40, "
                                   "gauss_xd1, gauss_xd20, gauss_xd40, ")
    with pytest.raises(UnknownScenario, match="valid scenarios: mine "):
        get_scenario("nope", pool)


# -- descriptions ---------------------------------------------------------------------------------------

def test_generated_descriptions():
    assert SCENARIOS["pulse_xd1"].description == ("x_d = 1 m, f_m pulse 2 N at 8-9 s, f_M pulse 3 N at 15-16 s; "
                                                  "cases A-D (Fig. 9)")
    assert SCENARIOS["gauss_xd40"].description == ("x_d = 40 m, f_m Gaussian noise sigma 0.5 N held 10 ms, "
                                                   "f_M Gaussian noise sigma 1 N held 10 ms; cases A-D (Fig. 16)")
    s = parse(cases=["B", "A"], plant={"M": 2}, initial={"x": 1, "theta": 0.5},
              f_M={"kind": "step", "value": 2})
    assert s.description == "x_d = 1 m, f_M constant 2 N from 0 s; plant M = 2; X0 = [1, 0, 0.5, 0]; cases B, A"
    assert parse().description == "x_d = 1 m, no disturbances; cases A-D"
    assert parse(f_m={"kind": "gauss", "sigma": 1}).description.startswith("x_d = 1 m, f_m Gaussian noise "
                                                                          "sigma 1 N held 10 ms")


def test_disturbances_of_a_case():
    s = SCENARIOS["pulse_xd1"]
    f_m, f_M = s.disturbances("A")
    assert f_m == Zero("f_m") and f_M == Zero("f_M")
    g = SCENARIOS["gauss_xd1"]
    a, b = g.disturbances("D", seed=3)[0], g.disturbances("D")[0]
    assert a.seed == 3 and b.seed == 0
    assert len(g.disturbances("D", duration=100.0)[0].samples) > len(b.samples)  # span follows the duration
    with pytest.raises(ValueError, match="unknown case 'Z'; valid cases: A, B, C, D"):
        s.disturbances("Z")


def test_scenarios_are_frozen_and_compared_without_their_source():
    assert Scenario("a", 1.0, source="x") == Scenario("a", 1.0, source="y")
    with pytest.raises(AttributeError):
        SCENARIOS["pulse_xd1"].x_d = 2.0


def test_noise_streams_and_span_of_a_case():
    import numpy as np

    g = SCENARIOS["gauss_xd1"]
    f_m, f_M = g.disturbances("D", seed=5)
    n = len(f_m.samples)
    assert n == math.ceil((30.0 + 1.0) / 0.01) + 2  # the run and one second more
    np.testing.assert_array_equal(f_m.samples, 0.5 * np.random.default_rng([5, 0]).standard_normal(n))
    np.testing.assert_array_equal(f_M.samples, 1.0 * np.random.default_rng([5, 1]).standard_normal(n))


def test_descriptions_use_the_given_hold_and_start():
    assert "held 20 ms" in parse(f_m={"kind": "gauss", "sigma": 1, "hold": 0.02}).description
    assert "f_M constant 2 N from 3 s" in parse(f_M={"kind": "step", "value": 2, "t_start": 3}).description


def test_shipped_scenarios_name_their_file():
    assert {s.source for s in SCENARIOS.values()} == {"paper.toml"}


def test_sensor_descriptions():
    enc = parse(sensor={"measure": ["x", "theta"], "x_resolution": 1e-4, "theta_resolution": 2 * math.pi / 4096,
                        "x_sigma": 1e-3, "theta_sigma": math.radians(0.1), "delay": 0.02})
    assert enc.sensor.measure == ("x", "theta")
    assert enc.description == ("x_d = 1 m, no disturbances; sensor encoders x, theta, counts 0.1 mm, 0.0879 deg, "
                               "noise 1 mm, 0.1 deg, delay 20 ms; cases A-D")
    # each part on its own, either quantity alone, and the full state
    assert parse(sensor={"theta_resolution": 0.01}).description.endswith(
        "; sensor full state, counts 0 mm, 0.573 deg; cases A-D")
    assert parse(sensor={"x_resolution": 0.002}).description.endswith("; sensor full state, counts 2 mm, 0 deg; cases A-D")
    assert parse(sensor={"theta_sigma": 0.02}).description.endswith("; sensor full state, noise 0 mm, 1.15 deg; cases A-D")
    assert parse(sensor={"x_sigma": 0.005}).description.endswith("; sensor full state, noise 5 mm, 0 deg; cases A-D")
    assert parse(sensor={"delay": 0.1}).description.endswith("; sensor full state, delay 100 ms; cases A-D")
    assert "sensor" not in parse(sensor={"measure": ["x", "x_dot", "theta", "theta_dot"]}).description


def test_a_name_in_two_shipped_files_is_refused(monkeypatch):
    from gsmpc.study import scenarios

    assert set(scenarios.all_shipped()) >= set(SCENARIOS)
    monkeypatch.setitem(scenarios.SHIPPED_FILES, "again", "paper.toml")
    with pytest.raises(ScenarioFileError) as e:
        scenarios.all_shipped()
    assert str(e.value) == "paper.toml: scenario 'pulse_xd1' is also in paper.toml"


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


def test_without_an_estimator_table_the_sensor_decides():
    from gsmpc.study.scenarios import all_shipped

    shipped = all_shipped()
    for name, sc in shipped.items():  # the paper's own: none named, exact sensor, so no estimator
        assert (sc.estimator is None) == (sc.source == "paper.toml"), name
    assert SCENARIOS["pulse_xd1"].estimator_for("kalman") == "none"
    assert shipped["push_xd1"].estimator_for("ekf") == "ekf"  # beyond.toml: the controller's own
    assert shipped["pulse_xd1_encoders"].estimator_for("kalman") == "kalman"


def test_the_api_refuses_what_the_file_refuses():
    from dataclasses import replace

    from gsmpc.plant.sensors import ENCODERS as MEASURE_ENCODERS
    from gsmpc.plant.sensors import SensorSettings

    with pytest.raises(ValueError, match="estimator.kind must be one of 'none', 'kalman', 'ekf', 'own', got 'ukf'"):
        replace(SCENARIOS["pulse_xd1"], estimator="ukf")
    with pytest.raises(ValueError, match="needs the full state"):
        replace(SCENARIOS["pulse_xd1"], estimator="none", sensor=SensorSettings(measure=MEASURE_ENCODERS))


@pytest.mark.parametrize("kw, needle", [
    (dict(name="../escaped"), "name must be lowercase letters"),
    (dict(name="a/b"), "name must be lowercase letters"),
    (dict(name="x" * (MAX_NAME + 1)), f"name must be at most {MAX_NAME} characters"),
    (dict(name="all"), "name must not be 'all'"),
    (dict(x_d=1e9), "x_d must be finite, |x_d| <= 1e4"),
    (dict(x_d=math.nan), "x_d must be finite"),
    (dict(initial=(0.0, 0.0, math.nan, 0.0)), "initial.theta must be finite"),
    (dict(initial=(0.0, 0.0)), "initial must be the four numbers"),
    (dict(settle_by=-1.0), "settle_by must be > 0"),
    (dict(cases=("E",)), "cases has unknown case(s) ['E']"),
    (dict(cases=()), "cases must be a non-empty list"),
    (dict(duration=0.02), f"duration must be >= {MIN_DURATION:g}"),
    (dict(seed=-1), "seed must be an integer"),
    (dict(plant=(("g", 1.0),)), "plant.g is not a plant key"),
    (dict(plant=(("M", -1.0),)), "plant.M must be > 0"),
    (dict(plant=(("eta", 1e12),)), "plant: eta / M = 1e+12 1/s is faster than the 1 ms physics step"),
    (dict(f_m=DisturbanceSpec("bogus")), "f_m.kind must be one of 'none', 'pulse', 'gauss', 'step'"),
    (dict(f_m=DisturbanceSpec("pulse")), "f_m: "),
    (dict(f_M=DisturbanceSpec("gauss", (("sigma", 1.0), ("hold", 1e-12)))), "f_M: noise hold time must be >= 0.001 s"),
    (dict(sensor=SensorSettings(delay=0.03)), "sensor.delay: sensor delay 0.03 s is not a whole number of control periods"),
    (dict(estimator="ukf"), "estimator.kind must be one of"),
])
def test_the_api_refuses_what_the_parser_refuses(kw, needle):
    with pytest.raises(ValueError) as e:
        gs.Scenario(**{"name": "s", "x_d": 1.0, **kw})
    assert needle in str(e.value), str(e.value)


def test_cases_given_as_a_list_become_a_tuple():
    assert gs.Scenario(name="s", x_d=1.0, cases=["A", "C"]).cases == ("A", "C")


@pytest.mark.parametrize("plant, what", [
    ("eta = 1e12", "eta / M = 1e+12 1/s"), ("eta = 2500.0", "eta / M = 2500 1/s"),
    ("M = 0.001", "eta / M = 1e+04 1/s"), ("l = 1e-6", "sqrt(g (M + m) / (M l)) = 4429 1/s"),
])
def test_a_plant_too_stiff_for_the_physics_step_is_refused_by_the_parser(tmp_path, plant, what):
    path = tmp_path / "s.toml"
    path.write_text(f'[[scenario]]\nname = "s"\nx_d = 0.0\n[scenario.plant]\n{plant}\n')
    with pytest.raises(ScenarioFileError) as e:
        load_scenarios(path)
    assert str(path) in str(e.value) and f"plant: {what} is faster than the 1 ms physics step" in str(e.value)
    assert f"at most {MAX_PLANT_RATE:g} 1/s" in str(e.value)


def test_delay_of_no_whole_periods_exits_2(tmp_path, capsys):
    f = tmp_path / "d.toml"
    f.write_text('[[scenario]]\nname = "late"\nx_d = 1.0\nsensor = { measure = ["x", "theta"], delay = 0.03 }\n')
    with pytest.raises(SystemExit) as e:
        main(["--scenario-file", str(f), "--out", str(tmp_path / "runs")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "'late'" in err and "0.03 s is not a whole number of control periods" in err


def test_shipped_sensor_scenarios_are_found_by_name():
    pool = all_shipped()
    enc = pool["pulse_xd1_encoders"]
    assert enc.sensor.measure == ENCODERS and enc.sensor.x_resolution == 1e-4
    assert enc.sensor.theta_resolution == pytest.approx(2 * math.pi / 4096)
    assert enc.sensor.x_sigma == 1e-3 and enc.sensor.theta_sigma == pytest.approx(math.radians(0.1))
    assert pool["pulse_xd1_delay"].sensor.delay == 0.02
    assert pool["push_xd1"].sensor.exact and pool["push_xd1"].cases == ("B", "C", "D")


def test_scenario_noise_streams():
    sc = get_scenario("gauss_xd20")
    t = np.arange(0, 30, 0.001)
    fm_b, fM_b = sc.disturbances("B")
    fm_d, fM_d = sc.disturbances("D")
    fm_c, fM_c = sc.disturbances("C")
    assert isinstance(fM_b, Zero) and isinstance(fm_c, Zero)
    assert np.array_equal(fm_b(t), fm_d(t))  # case B's f_m is case D's f_m
    assert np.array_equal(fM_c(t), fM_d(t))
    assert abs(np.corrcoef(fm_d(t[::10]), fM_d(t[::10]))[0, 1]) < 0.05  # independent streams
    assert np.std(fm_d(t)) == pytest.approx(0.5, rel=0.05) and np.std(fM_d(t)) == pytest.approx(1.0, rel=0.05)
    # --seed changes both
    assert not np.array_equal(sc.disturbances("D", seed=1)[0](t), fm_d(t))


def test_a_scenario_gives_noise_for_its_whole_run():
    sc = SCENARIOS["gauss_xd20"]
    for dur in (30.0, 45.0):
        f_m, f_M = sc.disturbances("D", duration=dur)
        t = np.arange(round(dur / DT)) * DT
        assert np.all(np.isfinite(f_m(t))) and np.all(np.isfinite(f_M(t)))


# -- case letters over a full 30 s -----------------------------------------------------------------

def test_case_letters_are_the_papers():
    assert CASES == {"A": (False, False), "B": (True, False), "C": (False, True), "D": (True, True)}


@pytest.mark.parametrize("name", list(SCENARIOS))
@pytest.mark.parametrize("case", "ABCD")
def test_each_case_switches_on_its_disturbances_over_30_s(name, case):
    f_m, f_M = SCENARIOS[name].disturbances(case)
    on_m, on_M = {"A": (False, False), "B": (True, False), "C": (False, True), "D": (True, True)}[case]
    vm, vM = f_m(T30), f_M(T30)
    assert bool(np.any(vm != 0)) is on_m and f_m.active is on_m
    assert bool(np.any(vM != 0)) is on_M and f_M.active is on_M
    if name.startswith("pulse"):  # the pulses act where the paper puts them, late in the run
        assert vm[8500] == (2.0 if on_m else 0.0) and vM[15500] == (3.0 if on_M else 0.0)


STEP_FILE = """
[[scenario]]
name = "steps"
x_d = 1.0
f_m = { kind = "step", value = 0.5, t_start = 20.0 }
f_M = { kind = "step", value = -1.5 }
"""


@pytest.mark.parametrize("case", "ABCD")
def test_step_disturbances_follow_the_case_letters(case, tmp_path):
    path = tmp_path / "steps.toml"
    path.write_text(STEP_FILE)
    f_m, f_M = load_scenarios(path)["steps"].disturbances(case)
    on_m, on_M = CASES[case]
    vm, vM = f_m(T30), f_M(T30)
    assert np.all(vm[T30 < 20.0 - 1e-9] == 0.0)
    assert np.all(vm[T30 >= 20.0 - 1e-9] == (0.5 if on_m else 0.0))  # on only after 20 s
    assert np.all(vM == (-1.5 if on_M else 0.0))


def test_unknown_case_is_named():
    with pytest.raises(ValueError, match="valid cases: A, B, C, D"):
        Scenario("s", 1.0).disturbances("E")
