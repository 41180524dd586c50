"""The rules of a scenario's keys (study/scenario_rules.py): the constants and key tables as
documented, and every key checked at its edges, accepted or refused with a message naming the
file, the scenario, the key and the rule."""

import math

import pytest

from gsmpc.study.scenarios import (CASES, DEFAULT_DURATION, INITIAL_KEYS, MAX_DURATION, MIN_DURATION, PLANT_KEYS,
                                   SCENARIO_KEYS, SHIPPED_FILES)

from scenario_util import parse, refused


def test_constants_are_the_documented_ones():
    assert DEFAULT_DURATION == 30.0  # both pulses, 5 s of recovery each, the study's >= 30 s
    assert MAX_DURATION == 3600.0  # one hour
    assert CASES == {"A": (False, False), "B": (True, False), "C": (False, True), "D": (True, True)}
    assert PLANT_KEYS == ("M", "m", "l", "eta")
    assert INITIAL_KEYS == ("x", "x_dot", "theta", "theta_dot")
    assert SHIPPED_FILES == {"paper": "paper.toml", "beyond": "beyond.toml"}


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
    (dict(name="a\n"), "name must be lowercase"),  # a final newline too: the name is a folder's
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


def test_every_documented_key_is_in_the_table():
    assert list(SCENARIO_KEYS) == ["name", "x_d", "duration", "cases", "seed", "settle_by", "allow_fall",
                                 "cart_bound", "figure", "description"]
    assert all(unit in ("", "m", "s") for _, unit, _ in SCENARIO_KEYS.values())


def test_numbers_are_stored_as_floats():
    s = parse(plant={"M": 2}, initial={"x": 3}, f_M={"kind": "step", "value": 2, "t_start": 1})
    assert type(s.plant[0][1]) is float and type(s.initial[0]) is float
    assert all(type(v) is float for _, v in s.f_M.values)
    assert parse(plant={"M": 0.5}).plant_params.M == 0.5  # any positive mass


def test_time_keys_accept_any_time_from_zero():
    assert parse(f_M={"kind": "step", "value": 1, "t_start": 0.5}).f_M.values == (("t_start", 0.5), ("value", 1.0))
    assert parse(f_M={"kind": "step", "value": -1e6}).f_M.values == (("value", -1e6),)  # forces: any finite value
