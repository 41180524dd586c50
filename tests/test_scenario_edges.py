"""Scenario files at their edges (study/scenarios.py): every key read, checked at its edges, and refused with a
message naming the file, the scenario, the key and the rule; the Scenario's derived properties."""

import math

import pytest

from gsmpc.model.params import PARAMS
from gsmpc.study.disturbances import DisturbanceSpec, HeldGaussian, Step, TriangularPulse, Zero
from gsmpc.study.scenarios import (CASES, DEFAULT_DURATION, INITIAL_KEYS, MAX_DURATION, MIN_DURATION, PLANT_KEYS, SCENARIO_KEYS,
                                   SCENARIOS, SHIPPED_FILES, Scenario, ScenarioFileError, UnknownScenario,
                                   get_scenario, load_scenarios, parse_scenarios, shipped_scenarios)


def parse(**table):
    (only,) = parse_scenarios({"scenario": [{"name": "s", "x_d": 1.0, **table}]}, "f.toml").values()
    return only


def refused(needle, doc=None, **table):
    with pytest.raises(ScenarioFileError) as e:
        parse_scenarios(doc if doc is not None else {"scenario": [{"name": "s", "x_d": 1.0, **table}]}, "f.toml")
    msg = str(e.value)
    assert msg.startswith("f.toml: ") and needle in msg, msg
    return msg


def test_constants_are_the_documented_ones():
    assert DEFAULT_DURATION == 30.0  # both pulses, 5 s of recovery each, the study's >= 30 s
    assert MAX_DURATION == 3600.0  # one hour
    assert CASES == {"A": (False, False), "B": (True, False), "C": (False, True), "D": (True, True)}
    assert PLANT_KEYS == ("M", "m", "l", "eta")
    assert INITIAL_KEYS == ("x", "x_dot", "theta", "theta_dot")
    assert SHIPPED_FILES == {"paper": "paper.toml", "beyond": "beyond.toml"}


def test_the_minimal_scenario_takes_the_defaults():
    s = parse()
    assert s == Scenario("s", 1.0, source="f.toml")
    assert (s.duration, s.cases, s.seed, s.plant, s.initial, s.settle_by) == \
        (30.0, ("A", "B", "C", "D"), 0, (), (0.0, 0.0, 0.0, 0.0), None)
    assert s.f_m == DisturbanceSpec() and s.f_M == DisturbanceSpec() and s.source == "f.toml"
    assert not s.noisy and s.plant_params is PARAMS


def test_every_key_is_read():
    s = parse(x_d=-5, duration=12.5, cases=["D", "A"], seed=7, settle_by=4, figure="Fig. X", description="text",
              plant={"m": 0.5, "M": 2, "eta": 0}, initial={"theta": 0.1, "x": 2},
              f_m={"kind": "gauss", "sigma": 0.25}, f_M={"kind": "step", "value": -2, "t_start": 3})
    assert s.x_d == -5.0 and isinstance(s.x_d, float) and s.duration == 12.5 and s.cases == ("D", "A")
    assert s.seed == 7 and isinstance(s.seed, int) and s.settle_by == 4.0 and s.figure == "Fig. X"
    assert s.text == "text" and s.description == "text"
    assert s.plant == (("M", 2.0), ("m", 0.5), ("eta", 0.0))  # in PLANT_KEYS order
    assert s.plant_params == PARAMS.replace(M=2.0, m=0.5, eta=0.0)
    assert s.initial == (2.0, 0.0, 0.1, 0.0)
    assert s.noisy
    f_m, f_M = s.disturbances("D")
    assert isinstance(f_m, HeldGaussian) and f_m.sigma == 0.25 and f_m.seed == 7
    assert f_M == Step(-2.0, 3.0, "f_M")


def test_file_order_and_several_scenarios():
    doc = {"scenario": [{"name": "b", "x_d": 1.0}, {"name": "a-1", "x_d": 2.0}]}
    assert list(parse_scenarios(doc, "f.toml")) == ["b", "a-1"]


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


# -- edges accepted ---------------------------------------------------------------------------------

@pytest.mark.parametrize("table", [
    dict(x_d=1e4), dict(x_d=-1e4), dict(x_d=0), dict(duration=MAX_DURATION), dict(duration=MIN_DURATION),
    dict(seed=0), dict(seed=2 ** 63 - 1), dict(settle_by=1e-6), dict(cases=["C"]), dict(name="a_b-9"),
    dict(plant={"eta": 0.0}), dict(plant={"l": 1e-3}), dict(initial={"theta": 1.5707}),
    dict(initial={"theta": -1.5707}), dict(initial={"x": 1e4, "x_dot": -50.0, "theta_dot": 9.0}),
    dict(f_m={"kind": "pulse", "t_start": 0, "t_peak": 1, "t_end": 2, "peak": -3}),
    dict(f_m={"kind": "gauss", "sigma": 0, "hold": 1e-3}), dict(f_M={"kind": "none"}),
    dict(f_M={"kind": "step", "value": 0, "t_start": 0}),
])
def test_edge_values_are_accepted(table):
    parse(**table)


# -- refused, by name ---------------------------------------------------------------------------------

@pytest.mark.parametrize("table, needle", [
    (dict(x_d=1e4 + 1), "x_d must be finite, |x_d| <= 1e4"), (dict(x_d=math.inf), "x_d must be finite"),
    (dict(x_d="1"), "x_d must be a number"), (dict(x_d=True), "x_d must be a number"),
    (dict(duration=0), "duration must be >= 0.1 and <= 3600"),
    (dict(duration=MIN_DURATION * 0.99), "duration must be >= 0.1 and <= 3600"), (dict(duration=MAX_DURATION + 1), "duration must be"),
    (dict(seed=-1), "seed must be an integer in 0 .. 2**63-1"), (dict(seed=2 ** 63), "seed must be"),
    (dict(seed=1.0), "seed must be"), (dict(seed=True), "seed must be"),
    (dict(settle_by=0), "settle_by must be > 0"), (dict(settle_by=-1), "settle_by must be > 0"),
    (dict(cases=[]), "cases must be a non-empty list"), (dict(cases="A"), "cases must be a non-empty list"),
    (dict(cases=["A", 1]), "cases must be a non-empty list"), (dict(cases=["E"]), "unknown case(s) ['E']"),
    (dict(cases=["A", "A"]), "lists a case twice"),
    (dict(name="All"), "name must be lowercase"), (dict(name="a b"), "name must be lowercase"),
    (dict(name=""), "name must be lowercase"), (dict(name="all"), "must not be 'all'"), (dict(name=3), "lowercase"),
    (dict(figure=1), "figure must be a string"), (dict(description=2), "description must be a string"),
    (dict(colour="red"), "colour is not a scenario key; valid keys: name, x_d"),
    (dict(plant={"g": 3.0}), "plant.g is not a key of [plant]; valid keys: M, m, l, eta"),
    (dict(plant={"M": 0}), "plant.M must be > 0"), (dict(plant={"m": -1}), "plant.m must be > 0"),
    (dict(plant={"l": 0}), "plant.l must be > 0"), (dict(plant={"eta": -0.1}), "plant.eta must be >= 0"),
    (dict(plant=3), "plant must be a table"),
    (dict(initial={"theta": math.nan}), "initial.theta must be finite, |theta| <= 1e4 (any angle"),
    (dict(initial={"theta": -1e4 - 1}), "initial.theta must be finite"),
    (dict(initial={"x": 1e4 + 1}), "initial.x must be finite, |x| <= 1e4"),
    (dict(initial={"x_dot": math.nan}), "initial.x_dot must be finite"),
    (dict(initial={"y": 0}), "initial.y is not a key of [initial]"),
    (dict(f_m={"kind": "wave"}), "f_m.kind must be one of 'none', 'pulse', 'gauss', 'step', got 'wave'"),
    (dict(f_m={"sigma": 1}), "f_m.kind must be one of"), (dict(f_m=2), "f_m must be a table"),
    (dict(f_m={"kind": "gauss"}), "f_m.sigma is required for kind = 'gauss' (keys: sigma, hold)"),
    (dict(f_m={"kind": "gauss", "sigma": -1}), "f_m.sigma must be >= 0"),
    (dict(f_m={"kind": "gauss", "sigma": 1, "hold": 0}), "f_m.hold must be >= 0.001 (the physics step)"),
    (dict(f_m={"kind": "gauss", "sigma": 1, "hold": 1e-12}), "f_m.hold must be >= 0.001 (the physics step)"),
    (dict(f_M={"kind": "pulse", "t_start": 2, "t_peak": 1, "t_end": 3, "peak": 1}), "f_M pulse times must satisfy"),
    (dict(f_M={"kind": "pulse", "t_start": -1, "t_peak": 1, "t_end": 3, "peak": 1}), "f_M.t_start must be >= 0"),
    (dict(f_M={"kind": "step", "value": math.inf}), "f_M.value must be finite"),
    (dict(f_M={"kind": "step", "value": 1, "when": 2}), "f_M.when is not a key of [f_M]; valid keys: value, t_start"),
])
def test_bad_values_are_refused_by_name(table, needle):
    msg = refused(needle, **table)
    assert "name" in table or "scenario 's'" in msg


def test_structural_errors():
    refused("no [[scenario]] tables", doc={})
    refused("no [[scenario]] tables", doc={"scenario": []})
    refused("unknown top-level key 'extra'", doc={"scenario": [{"name": "s", "x_d": 1}], "extra": 1})
    refused("scenario #1: [[scenario]] must be a table", doc={"scenario": [3]})
    refused("scenario #2: name is required", doc={"scenario": [{"name": "a", "x_d": 1}, {"x_d": 1}]})
    refused("scenario 'a': x_d is required", doc={"scenario": [{"name": "a"}]})
    refused("'a' is defined twice", doc={"scenario": [{"name": "a", "x_d": 1}, {"name": "a", "x_d": 2}]})


def test_files_are_read_and_bad_files_named(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('[[scenario]]\nname = "one"\nx_d = 2.5\n')
    sc = load_scenarios(good)
    assert list(sc) == ["one"] and sc["one"].x_d == 2.5 and sc["one"].source == str(good)
    with pytest.raises(ScenarioFileError, match="cannot read the scenario file"):
        load_scenarios(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[scenario]\n")
    with pytest.raises(ScenarioFileError, match=r"bad.toml: malformed TOML"):
        load_scenarios(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe")
    with pytest.raises(ScenarioFileError, match="bin.toml: is not UTF-8 text"):
        load_scenarios(binary)


def test_every_documented_key_is_in_the_table():
    assert list(SCENARIO_KEYS) == ["name", "x_d", "duration", "cases", "seed", "settle_by", "allow_fall",
                                 "cart_bound", "figure", "description"]
    assert all(unit in ("", "m", "s") for _, unit, _ in SCENARIO_KEYS.values())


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


def test_numbers_are_stored_as_floats():
    s = parse(plant={"M": 2}, initial={"x": 3}, f_M={"kind": "step", "value": 2, "t_start": 1})
    assert type(s.plant[0][1]) is float and type(s.initial[0]) is float
    assert all(type(v) is float for _, v in s.f_M.values)
    assert parse(plant={"M": 0.5}).plant_params.M == 0.5  # any positive mass


def test_descriptions_use_the_given_hold_and_start():
    assert "held 20 ms" in parse(f_m={"kind": "gauss", "sigma": 1, "hold": 0.02}).description
    assert "f_M constant 2 N from 3 s" in parse(f_M={"kind": "step", "value": 2, "t_start": 3}).description


def test_exact_messages():
    assert refused("", name="all") == ("f.toml: scenario 'all': name must not be 'all' (it means every scenario "
                                       "on the command line)")
    assert refused("", initial=3) == "f.toml: scenario 's': initial must be a table, got 3"
    assert refused("", doc={"scenario": [{"name": "s", "x_d": 1}], "zzz": 1}) == (
        "f.toml: unknown top-level key 'zzz'; a scenario file holds [[scenario]] tables only")
    assert refused("", doc={"scenario": [{"name": "a", "x_d": 1}, {"name": "a", "x_d": 2}]}) == (
        "f.toml: scenario 'a': name 'a' is defined twice in the file")


def test_unreadable_file_says_why(tmp_path):
    with pytest.raises(ScenarioFileError) as e:
        load_scenarios(tmp_path / "missing.toml")
    assert str(e.value) == f"{tmp_path / 'missing.toml'}: cannot read the scenario file (No such file or directory)"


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


def test_more_exact_messages():
    assert refused("", sensor={"measure": ["x"]}) == (
        "f.toml: scenario 's': sensor.measure must be ['x', 'theta'] or the full state "
        "['x', 'x_dot', 'theta', 'theta_dot'], got ['x']")
    assert refused("", sensor=3) == "f.toml: scenario 's': sensor must be a table, got 3"
    assert refused("", plant=[1]) == "f.toml: scenario 's': plant must be a table, got [1]"
    assert refused("", figure=3) == "f.toml: scenario 's': figure must be a string, got 3"
    assert refused("", f_M={"kind": "step", "value": 1, "t_start": -0.5}) == (
        "f.toml: scenario 's': f_M.t_start must be >= 0, got -0.5")
    assert refused("", f_M={"kind": "step", "value": "big"}) == (
        "f.toml: scenario 's': f_M.value must be a number (finite), got 'big'")
    with pytest.raises(ValueError) as e:
        shipped_scenarios("mine")
    assert str(e.value) == "unknown scenario group 'mine'; valid: paper, beyond"


def test_time_keys_accept_any_time_from_zero():
    assert parse(f_M={"kind": "step", "value": 1, "t_start": 0.5}).f_M.values == (("t_start", 0.5), ("value", 1.0))
    assert parse(f_M={"kind": "step", "value": -1e6}).f_M.values == (("value", -1e6),)  # forces: any finite value


def test_a_name_in_two_shipped_files_is_refused(monkeypatch):
    from gsmpc.study import scenarios

    assert set(scenarios.all_shipped()) >= set(SCENARIOS)
    monkeypatch.setitem(scenarios.SHIPPED_FILES, "again", "paper.toml")
    with pytest.raises(ScenarioFileError) as e:
        scenarios.all_shipped()
    assert str(e.value) == "paper.toml: scenario 'pulse_xd1' is also in paper.toml"
