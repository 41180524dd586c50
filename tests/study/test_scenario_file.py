"""Scenario files (study/scenario_file.py): a user's file parsed into its values, every key read, the
sub-tables ([scenario.sensor], [scenario.estimator]), and every error path of the reader and the
parser (each names the file, the scenario, the key and what is allowed): structure, malformed or
unreadable files, paths that are not regular files, a byte-order mark."""

import os
import tomllib

import pytest

from gsmpc.cli import main
from gsmpc.model.params import PARAMS
from gsmpc.plant.sensors import ENCODERS, FULL_STATE, SensorSettings
from gsmpc.study.disturbances import HeldGaussian, Step
from gsmpc.study.metrics import settle_deadline
from gsmpc.study.scenarios import ScenarioFileError, load_scenarios, parse_scenarios, shipped_scenarios

from scenario_util import GOOD, parse, refused, write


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


# -- [scenario.estimator] ---------------------------------------------------------------------------

ONE = '[[scenario]]\nname = "e"\nx_d = 1.0\ncases = ["A"]\nduration = 2.0\n'
ENCODERS_TOML = 'sensor = { measure = ["x", "theta"] }\n'


@pytest.mark.parametrize("kind", ["none", "kalman", "ekf", "own"])
def test_a_scenario_names_its_estimator(tmp_path, kind):
    (sc,) = load_scenarios(write(tmp_path, ONE + f'[scenario.estimator]\nkind = "{kind}"\n')).values()
    assert sc.estimator == kind and f"estimator {kind}" in sc.description


@pytest.mark.parametrize("text, needle", [
    ('[scenario.estimator]\nkind = "ukf"\n',
     "scenario 'e': estimator.kind must be one of 'none', 'kalman', 'ekf', 'own', got 'ukf'"),
    ('[scenario.estimator]\nkind = 3\n', "estimator.kind must be one of 'none', 'kalman', 'ekf', 'own', got 3"),
    ('[scenario.estimator]\nq = 1.0\nkind = "ekf"\n', "estimator.q is not a setting; valid keys: kind, q_position, q_velocity, w_cart"),
    ('estimator = "ekf"\n', "estimator must be a table, got 'ekf'"),
    (ENCODERS_TOML + '[scenario.estimator]\nkind = "none"\n',
     "estimator.kind 'none' needs the full state, but the sensor measures only ['x', 'theta']"),
])
def test_a_bad_estimator_exits_2_naming_the_file_the_key_and_the_kinds(tmp_path, capsys, text, needle):
    path = write(tmp_path, ONE + text)
    with pytest.raises(SystemExit) as e:
        main(["--scenario-file", str(path), "--out", str(tmp_path / "runs")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert str(path) in err and needle in err, err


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


# -- the scenario files --------------------------------------------------------------------------

def _parse(sensor_toml: str):
    doc = tomllib.loads(f'[[scenario]]\nname = "s"\nx_d = 1.0\n[scenario.sensor]\n{sensor_toml}\n')
    return parse_scenarios(doc, "my.toml")["s"]


def test_sensor_table_sets_the_scenario_sensor():
    sc = _parse('measure = ["x", "theta"]\nx_resolution = 1e-4\ntheta_resolution = 0.0015\n'
                'x_sigma = 0.001\ntheta_sigma = 0.0017\ndelay = 0.02')
    assert sc.sensor == SensorSettings(ENCODERS, 1e-4, 0.0015, 0.001, 0.0017, 0.02)
    assert _parse("").sensor == SensorSettings()  # every key optional: today's exact state
    full = _parse('measure = ["x", "x_dot", "theta", "theta_dot"]').sensor
    assert full.measure == FULL_STATE and full.exact
    assert "sensor encoders" in sc.description and "delay 20 ms" in sc.description


@pytest.mark.parametrize("body, key, needle", [
    ("colour = 1", "sensor.colour", "is not a key of [sensor]; valid keys: measure"),
    ('measure = ["x"]', "sensor.measure", "must be ['x', 'theta'] or the full state"),
    ('measure = "x"', "sensor.measure", "must be ['x', 'theta']"),
    ("x_resolution = -1e-4", "sensor.x_resolution", "must be >= 0"),
    ('theta_resolution = "fine"', "sensor.theta_resolution", "must be a number"),
    ("x_sigma = nan", "sensor.x_sigma", "must be >= 0"),
    ("theta_sigma = 1.0", "sensor.theta_sigma", "<= 0.1"),
    ("delay = 2.0", "sensor.delay", "<= 0.5"),
    ("delay = true", "sensor.delay", "must be a number"),
])
def test_bad_sensor_keys_name_file_scenario_and_key(body, key, needle):
    with pytest.raises(ScenarioFileError) as e:
        _parse(body)
    msg = str(e.value)
    assert msg.startswith("my.toml: scenario 's': " + key) and needle in msg


def test_sensor_must_be_a_table():
    doc = tomllib.loads('[[scenario]]\nname = "s"\nx_d = 1.0\nsensor = 3\n')
    with pytest.raises(ScenarioFileError, match=r"my.toml: scenario 's': sensor must be a table"):
        parse_scenarios(doc, "my.toml")


def test_a_byte_order_mark_is_read_as_utf8(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + b'[[scenario]]\nname = "s"\nx_d = 1.0\n')
    assert list(load_scenarios(path)) == ["s"]


@pytest.mark.parametrize("make", ["fifo", "folder", "device"])
def test_a_path_that_is_not_a_file_is_refused_at_once(tmp_path, make):
    if make == "fifo":
        path = tmp_path / "f.toml"
        os.mkfifo(path)
    elif make == "folder":
        path = tmp_path / "d.toml"
        path.mkdir()
    else:
        path = "/dev/zero"
        if not os.path.exists(path):
            pytest.skip("no /dev/zero here")
    with pytest.raises(ScenarioFileError, match="is not a regular file"):
        load_scenarios(path)
