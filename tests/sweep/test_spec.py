"""Sweep files (sweep/spec.py): axes, grids, random points, zip and set; the shipped sweeps; bad
files exit 2 with the key named; list-valued axes and bad points refused; a large grid says that
it is being built."""

import pytest

pytest.importorskip("distributed", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")

from gsmpc.control.base import CONTROLLERS  # noqa: E402
from gsmpc.sweep.cli import main  # noqa: E402
from gsmpc.sweep.spec import SweepFileError, load_sweep, shipped_sweeps  # noqa: E402
from sweep_util import SMALL  # noqa: E402


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# -- bad sweep files: exit 2, the key named ---------------------------------------------------------

@pytest.mark.parametrize("change, named", [
    (("plant.eta", "plant.etaa"), "plant.etaa"),
    (("values = [5.0, 10.0]", "values = [5.0, -1.0]"), "plant.eta"),
    (("initial.theta\"\ngrid = { start = -0.3, stop = 0.3", "initial.theta\"\ngrid = { start = -0.3, stop = 2e4"),
     "initial.theta"),
    (('controllers = ["gsmpc", "single"]', 'controllers = ["gsmpc", "nope"]'), "sweep.controllers"),
    (('case = "A"', 'case = "E"'), "sweep.case"),
    (('scenario = "pulse_xd1"', 'scenario = "pulse_xd2"'), "sweep.scenario"),
    (('num = 3 }', 'num = 3, stepp = 1 }'), "stepp"),
    (('set = { duration = 2.0 }', 'set = { duration = -2.0 }'), "duration"),
    (('name = "small"', 'name = "small"\ncolour = 1'), "sweep.colour"),
    (("values = [5.0, 10.0]", 'random = { distribution = "gamma", n = 3, seed = 1 }'), "distribution"),
])
def test_a_bad_sweep_file_exits_2_naming_the_key(tmp_path, capsys, change, named):
    old, new = change
    assert old in SMALL
    spec = write(tmp_path, SMALL.replace(old, new))
    assert main([str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists(), "nothing may be written for a bad file"


def test_malformed_and_missing_files_exit_2(tmp_path, capsys):
    assert main([str(write(tmp_path, "[sweep\n"))]) == 2
    assert "malformed TOML" in capsys.readouterr().err
    assert main([str(tmp_path / "nope.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_axes_grids_random_zip_and_set(tmp_path):
    text = """
[sweep]
name = "mc"
scenario = "gauss_xd20"
case = "D"
controllers = ["gsmpc"]
combine = "zip"
set = { duration = 2.0, plant = { M = 1.5 } }

[[sweep.axis]]
key = "seed"
grid = { start = 0, stop = 9, num = 10 }

[[sweep.axis]]
key = "plant.eta"
random = { distribution = "uniform", low = 5.0, high = 20.0, n = 10, seed = 3 }
"""
    spec = load_sweep(write(tmp_path, text))
    assert len(spec.points) == 10 and [p[0] for p in spec.points] == list(range(10))
    assert all(isinstance(p[0], int) for p in spec.points)
    assert all(5.0 <= p[1] <= 20.0 for p in spec.points)
    assert spec.points == load_sweep(write(tmp_path, text, "again.toml")).points  # seeded: repeatable
    sc = spec.scenarios[4]
    assert sc.seed == 4 and sc.duration == 2.0 and sc.plant_params.M == 1.5
    assert sc.plant_params.eta == spec.points[4][1]
    with pytest.raises(SweepFileError, match="one length"):
        load_sweep(write(tmp_path, text.replace("n = 10", "n = 9")))


def test_shipped_sweeps_parse():
    for name in shipped_sweeps():
        spec = load_sweep(name)
        # the two one-controller regions: the swing-up's other catcher, and the robust controller
        assert spec.runs > 0 and ("gsmpc" in spec.controllers or name in ("roa_circle_lqr", "roa_circle_robust"))
        assert name in ("horizon", "roa_circle_lqr", "roa_circle_robust") or "single" in spec.controllers  # the maps compare the paper's baseline


def test_a_sweep_refuses_list_valued_axes_and_bad_points(tmp_path):
    pytest.importorskip("pyarrow")
    from gsmpc.sweep.spec import SweepFileError, load_sweep

    base = '[sweep]\nname = "s"\nscenario = "pulse_xd1"\ncase = "A"\ncontrollers = ["gsmpc"]\n'
    for axis, needle in [('key = "cases"\nvalues = [["A"], ["B"]]', "axis 'cases' cannot be swept"),
                         ('key = "sensor.delay"\nvalues = [0.0, 0.03]', "sensor.delay: sensor delay 0.03 s"),
                         ('key = "duration"\nvalues = [0.02, 1.0]', "duration must be >= 0.1"),
                         ('key = "plant.eta"\nvalues = [10.0, 1e4]', "plant: eta / M = 1e+04 1/s")]:
        path = tmp_path / "s.toml"
        path.write_text(base + "[[sweep.axis]]\n" + axis + "\n")
        with pytest.raises(SweepFileError) as e:
            load_sweep(path)
        assert needle in str(e.value), str(e.value)


def test_a_large_grid_says_that_it_is_being_built(tmp_path, monkeypatch):
    pytest.importorskip("pyarrow")
    from gsmpc.sweep import spec as spec_module
    from gsmpc.sweep.spec import load_sweep

    monkeypatch.setattr(spec_module, "PROGRESS_POINTS", 100)  # the real one is 20 000 points: seconds
    PROGRESS_POINTS = 100
    n = 12
    path = tmp_path / "big.toml"
    path.write_text('[sweep]\nname = "big"\nscenario = "pulse_xd1"\ncase = "A"\ncontrollers = ["gsmpc"]\n'
                    f'[[sweep.axis]]\nkey = "plant.eta"\ngrid = {{ start = 5.0, stop = 20.0, num = {n} }}\n'
                    f'[[sweep.axis]]\nkey = "initial.theta"\ngrid = {{ start = -0.3, stop = 0.3, num = {n} }}\n')
    calls = []
    spec = load_sweep(path, lambda done, total: calls.append((done, total)))
    assert len(spec.points) == n * n >= PROGRESS_POINTS
    assert 10 <= len(calls) <= 11 and calls[0] == (0, n * n) and all(t == n * n for _, t in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_a_bad_point_names_the_shipped_file_its_base_scenario_is_in(tmp_path):
    """A base scenario from beyond.toml is named as beyond.toml's, not paper.toml's, in the
    scenario parser's message, and its points' scenarios say where they were read."""
    from gsmpc.study.scenarios import all_shipped

    base = '[sweep]\nname = "s"\ncase = "A"\ncontrollers = ["gsmpc"]\n[[sweep.axis]]\nkey = "duration"\n'
    for scenario in ("pulse_xd1", "push_xd1_encoders"):
        source = all_shipped()[scenario].source
        path = write(tmp_path, base.replace('case', f'scenario = "{scenario}"\ncase') + "values = [0.01]\n")
        with pytest.raises(SweepFileError) as e:
            load_sweep(path)
        assert str(e.value) == (f"{path}: axis 'duration' value 0.01 gives a bad scenario: {source}: scenario "
                                f"{scenario!r}: duration must be >= 0.1 and <= 3600, got 0.01")
        spec = load_sweep(write(tmp_path, base.replace('case', f'scenario = "{scenario}"\ncase') + "values = [1.0]\n"))
        assert spec.scenarios[0].source == source
    assert all_shipped()["push_xd1_encoders"].source == "beyond.toml"


def test_a_name_or_an_axis_key_with_a_final_newline_is_refused(tmp_path):
    """The whole name and the whole key must match (a regex's "$" also matches before a final
    newline: "s\\n" was a sweep name, and OUT/s\\n.parquet its dataset)."""
    from gsmpc.sweep.spec import parse_sweep

    doc = {"sweep": {"name": "s\n", "scenario": "pulse_xd1", "case": "A", "controllers": ["gsmpc"],
                     "axis": [{"key": "seed", "values": [0]}]}}
    with pytest.raises(SweepFileError) as e:
        parse_sweep(doc, "s.toml")
    assert str(e.value) == "s.toml: sweep.name must be letters, digits, '_' and '-', got 's\\n'"
    doc["sweep"].update(name="s", axis=[{"key": "x_d\n", "values": [1.0]}])
    with pytest.raises(SweepFileError) as e:
        parse_sweep(doc, "s.toml")
    assert str(e.value) == ("s.toml: sweep.axis[0].key must be a dotted scenario key such as 'plant.eta', got "
                            "'x_d\\n'")


# -- every rule of a sweep file, by its exact message ------------------------------------------------
# parse_sweep on the parsed document (what tomllib gives): no files, some 20 ms per sweep.

import copy  # noqa: E402
import dataclasses  # noqa: E402
import math  # noqa: E402

import numpy as np  # noqa: E402

from gsmpc.study.scenarios import ScenarioFileError, all_shipped  # noqa: E402
from gsmpc.sweep import spec as spec_module  # noqa: E402
from gsmpc.sweep.spec import AXIS_KEYS, SWEEP_KEYS, Axis, apply_values, parse_sweep  # noqa: E402

DOC = {"sweep": {"name": "s", "scenario": "pulse_xd1", "case": "A", "controllers": ["gsmpc"],
                 "set": {"duration": 1.0}, "axis": [{"key": "seed", "values": [0, 1]}]}}
CONTROLLER_NAMES = str(list(CONTROLLERS))  # the registry's names, in its order


def doc(*axes, drop=(), **sweep):
    """DOC with these [sweep] keys set (``drop``: removed) and, when given, these axes."""
    d = copy.deepcopy(DOC)
    d["sweep"].update(sweep)
    if axes:
        d["sweep"]["axis"] = list(axes)
    for k in drop:
        d["sweep"].pop(k)
    return d


def refused(d, source="s.toml", **kw) -> str:
    with pytest.raises(SweepFileError) as e:
        parse_sweep(d, source, **kw)
    return str(e.value)


def values(*axes, **sweep):
    """The points of a sweep of these axes."""
    return parse_sweep(doc(*axes, **sweep), "s.toml").points


@pytest.mark.parametrize("d, message", [
    ({**DOC, "other": 1}, "unknown top-level key 'other'; a sweep file holds one [sweep] table"),
    ({"other": 1}, "unknown top-level key 'other'; a sweep file holds one [sweep] table"),
    ({}, "no [sweep] table"),
    ({"sweep": 3}, "sweep must be a table"),
    (doc(colour=1, b_key=2), "sweep.b_key is not a sweep key; valid keys: name, scenario, scenario_file, case, "
                             "controllers, controllers_if_registered, set, combine, plant, stop_on_fall, description, "
                             "axis"),
    (doc(drop=("name",)), "sweep.name is required (required; names the output OUT/NAME.parquet (letters, digits, "
                          "'_', '-'))"),
    (doc(drop=("scenario",)), "sweep.scenario is required (required; a shipped scenario, or one defined in "
                              "scenario_file)"),
    (doc(drop=("case",)), "sweep.case is required (required; the case letter, one of A, B, C, D)"),
    (doc(drop=("controllers",)), "sweep.controllers is required (required; controller names from the registry)"),
    (doc(drop=("name", "case")), "sweep.name is required (required; names the output OUT/NAME.parquet (letters, "
                                 "digits, '_', '-'))"),
    (doc(name="a b"), "sweep.name must be letters, digits, '_' and '-', got 'a b'"),
    (doc(name="a/b"), "sweep.name must be letters, digits, '_' and '-', got 'a/b'"),
    (doc(name=""), "sweep.name must be letters, digits, '_' and '-', got ''"),
    (doc(name=3), "sweep.name must be letters, digits, '_' and '-', got 3"),
    (doc(case="E"), "sweep.case must be one of A, B, C, D, got 'E'"),
    (doc(case="a"), "sweep.case must be one of A, B, C, D, got 'a'"),
    (doc(controllers="gsmpc"), f"sweep.controllers must be a list of controller names from {CONTROLLER_NAMES}, "
                               "got 'gsmpc'"),
    (doc(controllers=["gsmpc", 3]), f"sweep.controllers must be a list of controller names from {CONTROLLER_NAMES}, "
                                    "got ['gsmpc', 3]"),
    (doc(controllers=[]), "sweep.controllers must name at least one controller"),
    (doc(controllers=["gsmpc", "nope", "zz"]), "sweep.controllers has unknown controller(s) ['nope', 'zz']; valid "
                                               "controllers: " + ", ".join(CONTROLLERS)),
    (doc(controllers_if_registered="lqr"), "sweep.controllers_if_registered must be a list of controller names "
                                           f"from {CONTROLLER_NAMES}, got 'lqr'"),
    (doc(plant="real"), "sweep.plant must be one of mujoco, ode, got 'real'"),
    (doc(stop_on_fall=1), "sweep.stop_on_fall must be true or false, got 1"),
    (doc(stop_on_fall="yes"), "sweep.stop_on_fall must be true or false, got 'yes'"),
    (doc(combine="cross"), "sweep.combine must be 'product' or 'zip', got 'cross'"),
    (doc(description=3), "sweep.description must be a string, got 3"),
    (doc(set=3), "sweep.set must be a table of dotted scenario keys, got 3"),
    (doc(set={"duration": -1.0}), "sweep.set gives a bad scenario: paper.toml: scenario 'pulse_xd1': duration must be "
                                  ">= 0.1 and <= 3600, got -1.0"),
    (doc(set={"plant": {"etaa": 1.0}}), "sweep.set gives a bad scenario: paper.toml: scenario 'pulse_xd1': "
                                        "plant.etaa is not a key of [plant]; valid keys: M, m, l, eta"),
    (doc(scenario=3), "sweep.scenario must be a scenario name, got 3"),
    (doc(scenario="nope"), f"sweep.scenario 'nope' is not a known scenario; valid: {', '.join(all_shipped())}"),
    (doc(scenario_file=3), "sweep.scenario_file must be a path, got 3"),
    (doc(scenario_file="/nonexistent/x.toml"), "sweep.scenario_file cannot be read: No such file or directory "
                                               "(/nonexistent/x.toml)"),
    (doc(drop=("axis",)), "sweep.axis needs at least one [[sweep.axis]] table"),
    (doc(axis=[]), "sweep.axis needs at least one [[sweep.axis]] table"),
    (doc(axis={"key": "seed", "values": [0]}), "sweep.axis needs at least one [[sweep.axis]] table"),
])
def test_a_bad_sweep_table_is_refused_by_its_rule(d, message):
    assert refused(d) == f"s.toml: {message}"


@pytest.mark.parametrize("axes, message", [
    ([3], "sweep.axis[0] must be a table, got 3"),
    ([{"key": "seed", "values": [0]}, "x"], "sweep.axis[1] must be a table, got 'x'"),
    ([{"key": "seed", "values": [0], "zz": 1, "step": 2}], "sweep.axis[0].step is not an axis key; valid keys: key, "
                                                           "grid, values, random"),
    ([{"key": "9x", "values": [0]}], "sweep.axis[0].key must be a dotted scenario key such as 'plant.eta', got '9x'"),
    ([{"key": "plant.", "values": [0]}], "sweep.axis[0].key must be a dotted scenario key such as 'plant.eta', got "
                                         "'plant.'"),
    ([{"key": "plant eta", "values": [0]}], "sweep.axis[0].key must be a dotted scenario key such as 'plant.eta', got "
                                            "'plant eta'"),
    ([{"key": 3, "values": [0]}], "sweep.axis[0].key must be a dotted scenario key such as 'plant.eta', got 3"),
    ([{"values": [0]}], "sweep.axis[0].key must be a dotted scenario key such as 'plant.eta', got None"),
    ([{"key": "name", "values": ["a"]}], "sweep.axis[0].key 'name' cannot be swept (it names the base scenario)"),
    ([{"key": "seed"}], "axis 'seed' needs exactly one of grid, values, random; got none"),
    ([{"key": "seed", "values": [0], "grid": {}}], "axis 'seed' needs exactly one of grid, values, random; got "
                                                   "['grid', 'values']"),
    ([{"key": "seed", "random": {}, "values": [0]}], "axis 'seed' needs exactly one of grid, values, random; got "
                                                     "['values', 'random']"),
    ([{"key": "seed", "values": []}], "axis 'seed' values must be a non-empty list, got []"),
    ([{"key": "seed", "values": 3}], "axis 'seed' values must be a non-empty list, got 3"),
    ([{"key": "cases", "values": [["A"]]}], "axis 'cases' cannot be swept: a sweep runs one case (sweep.case); run "
                                            "one sweep per case"),
    ([{"key": "x_d", "values": [1.0, [2.0]]}], "axis 'x_d' values must be numbers or strings, got [2.0]"),
    ([{"key": "x_d", "values": [{"a": 1}, 1.0]}], "axis 'x_d' values must be numbers or strings, got {'a': 1}"),
    ([{"key": "x_d", "values": [1.0, 2.0, 1.0]}], "axis 'x_d' values repeats a value (each point is a row, keyed by "
                                                  "its values)"),
    ([{"key": "x_d", "grid": {"start": 1.0, "stop": 1.0, "num": 2}}], "axis 'x_d' grid repeats a value (each point is "
                                                                      "a row, keyed by its values)"),
    ([{"key": "x_d", "values": [1.0]}, {"key": "x_d", "values": [2.0]}], "axis 'x_d' is given twice"),
    ([{"key": "seed", "values": [0]}, {"key": "duration", "values": [1.0, 2.0]}],
     "axis 'duration' is also in [sweep.set]; give it in one place"),
    ([{"key": "controller", "values": ["lqr"]}], "axis 'controller' is not a scenario key (controllers are "
                                                 "sweep.controllers)"),
    ([{"key": "x_d", "values": [1.0, "far"]}], "axis 'x_d' value 'far' gives a bad scenario: paper.toml: scenario "
                                               "'pulse_xd1': x_d must be a number (finite, |x_d| <= 1e4), got 'far'"),
    ([{"key": "seed", "values": [0, 1]}, {"key": "x_d", "values": [1.0, 2.0, 3.0]}],
     None),  # a product of unequal lengths is fine: 6 points
])
def test_a_bad_axis_is_refused_by_its_rule(axes, message):
    if message is None:
        assert len(values(*axes)) == 6
    else:
        assert refused(doc(*axes)) == f"s.toml: {message}"


def grid_axis(**g):
    return {"key": "x_d", "grid": g}


def random_axis(key="x_d", **r):
    return {"key": key, "random": r}


NORMAL = dict(distribution="normal", n=2, seed=0, mean=0.0, std=1.0)


@pytest.mark.parametrize("axis, message", [
    ({"key": "x_d", "grid": 3}, "grid must be a table { start, stop, num }, got 3"),
    ({"key": "x_d", "grid": [0.0, 1.0]}, "grid must be a table { start, stop, num }, got [0.0, 1.0]"),
    (grid_axis(start=0.0, stop=1.0, num=2, step=1, abc=1), "grid.abc is not a grid key; valid: start, stop, num, log"),
    (grid_axis(stop=1.0, num=2), "grid.start must be a finite number, got None"),
    (grid_axis(start="0", stop=1.0, num=2), "grid.start must be a finite number, got '0'"),
    (grid_axis(start=0.0, num=2), "grid.stop must be a finite number, got None"),
    (grid_axis(start=0.0, stop=True, num=2), "grid.stop must be a finite number, got True"),
    (grid_axis(start=0.0, stop=math.inf, num=2), "grid.stop must be a finite number, got inf"),
    (grid_axis(start=math.nan, stop=1.0, num=2), "grid.start must be a finite number, got nan"),
    (grid_axis(start=0.0, stop=1.0), "grid.num must be an integer in 1 .. 1000000, got None"),
    (grid_axis(start=0.0, stop=1.0, num=0), "grid.num must be an integer in 1 .. 1000000, got 0"),
    (grid_axis(start=0.0, stop=1.0, num=True), "grid.num must be an integer in 1 .. 1000000, got True"),
    (grid_axis(start=0.0, stop=1.0, num=2.0), "grid.num must be an integer in 1 .. 1000000, got 2.0"),
    (grid_axis(start=0.0, stop=1.0, num=1_000_001), "grid.num must be an integer in 1 .. 1000000, got 1000001"),
    (grid_axis(start=0.0, stop=1.0, num=2, log=1), "grid.log must be true or false, got 1"),
    (grid_axis(start=0.0, stop=1.0, num=2, log=True), "grid with log = true needs start and stop > 0, got 0.0, 1.0"),
    (grid_axis(start=1.0, stop=-1.0, num=2, log=True), "grid with log = true needs start and stop > 0, got 1.0, -1.0"),
    ({"key": "x_d", "random": 3}, "random must be a table { distribution, n, seed, ... }, got 3"),
    (random_axis(distribution="gamma", n=2, seed=0), "random.distribution must be one of 'uniform', 'loguniform', "
                                                     "'normal', 'integers', got 'gamma'"),
    (random_axis(n=2, seed=0), "random.distribution must be one of 'uniform', 'loguniform', 'normal', 'integers', got "
                               "None"),
    (random_axis(**NORMAL, low=1, b=2), "random.b is not a key of a 'normal' axis; valid: distribution, n, seed, mean, "
                                        "std"),
    (random_axis(**{**NORMAL, "n": 0}), "random.n must be an integer in 1 .. 1000000, got 0"),
    (random_axis(**{**NORMAL, "n": True}), "random.n must be an integer in 1 .. 1000000, got True"),
    (random_axis(**{**NORMAL, "n": 2.0}), "random.n must be an integer in 1 .. 1000000, got 2.0"),
    (random_axis(**{**NORMAL, "n": 1_000_001}), "random.n must be an integer in 1 .. 1000000, got 1000001"),
    (random_axis(**{k: v for k, v in NORMAL.items() if k != "n"}), "random.n must be an integer in 1 .. 1000000, "
                                                                   "got None"),
    (random_axis(**{**NORMAL, "seed": -1}), "random.seed must be an integer >= 0 (the draws must be repeatable), got -1"),
    (random_axis(**{**NORMAL, "seed": True}), "random.seed must be an integer >= 0 (the draws must be repeatable), "
                                              "got True"),
    (random_axis(**{**NORMAL, "seed": 1.0}), "random.seed must be an integer >= 0 (the draws must be repeatable), "
                                             "got 1.0"),
    (random_axis(**{k: v for k, v in NORMAL.items() if k != "seed"}), "random.seed must be an integer >= 0 (the draws "
                                                                      "must be repeatable), got None"),
    (random_axis(**{k: v for k, v in NORMAL.items() if k != "std"}), "random.std is required for 'normal' and must be a "
                                                                     "finite number, got None"),
    (random_axis(**{**NORMAL, "mean": math.inf}), "random.mean is required for 'normal' and must be a finite number, "
                                                  "got inf"),
    (random_axis(**{**NORMAL, "mean": False}), "random.mean is required for 'normal' and must be a finite number, got "
                                               "False"),
    (random_axis(**{**NORMAL, "std": -1.0}), "random.std must be >= 0, got -1.0"),
    (random_axis(distribution="uniform", n=2, seed=0, low=1.0, high=1.0), "random needs low < high, got 1.0, 1.0"),
    (random_axis(distribution="uniform", n=2, seed=0, low=2.0, high=1.0), "random needs low < high, got 2.0, 1.0"),
    (random_axis(distribution="loguniform", n=2, seed=0, low=0.0, high=1.0), "random needs 0 < low < high, got 0.0, "
                                                                             "1.0"),
    (random_axis(distribution="loguniform", n=2, seed=0, low=2.0, high=2.0), "random needs 0 < low < high, got 2.0, "
                                                                             "2.0"),
    (random_axis(distribution="uniform", n=2, seed=0, low=1.0), "random.high is required for 'uniform' and must be a "
                                                                "finite number, got None"),
    (random_axis("seed", distribution="integers", n=2, seed=0, low=0.5, high=3), "random needs integers low <= high, "
                                                                                 "got 0.5, 3"),
    (random_axis("seed", distribution="integers", n=2, seed=0, low=0, high=3.0), "random needs integers low <= high, "
                                                                                 "got 0, 3.0"),
    (random_axis("seed", distribution="integers", n=2, seed=0, low=4, high=3), "random needs integers low <= high, "
                                                                               "got 4, 3"),
])
def test_a_bad_grid_or_random_axis_is_refused_by_its_rule(axis, message):
    assert refused(doc(axis)) == f"s.toml: axis {axis['key']!r} {message}"


def test_the_limits_of_num_and_n_and_of_the_points_are_inclusive(monkeypatch):
    """At most MAX_POINTS values on an axis and points in a sweep, and at least one value (the
    limit moved to 4 here: the real one is a million points)."""
    monkeypatch.setattr(spec_module, "MAX_POINTS", 4)
    assert len(values(grid_axis(start=1.0, stop=4.0, num=4))) == 4
    assert len(values(grid_axis(start=1.0, stop=4.0, num=1))) == 1
    assert refused(doc(grid_axis(start=1.0, stop=4.0, num=5))) == ("s.toml: axis 'x_d' grid.num must be an integer in "
                                                                  "1 .. 4, got 5")
    assert len(values(random_axis(**{**NORMAL, "n": 4}))) == 4
    assert len(values(random_axis(**{**NORMAL, "n": 1}))) == 1
    assert refused(doc(random_axis(**{**NORMAL, "n": 5}))) == ("s.toml: axis 'x_d' random.n must be an integer in "
                                                               "1 .. 4, got 5")
    assert len(values({"key": "x_d", "values": [1.0, 2.0, 3.0, 4.0]})) == 4
    assert refused(doc({"key": "x_d", "values": [1.0, 2.0, 3.0, 4.0, 5.0]})) == ("s.toml: axis 'x_d' values has 5 "
                                                                                 "values; at most 4")
    two, three = {"key": "x_d", "values": [1.0, 2.0]}, {"key": "seed", "values": [0, 1, 2]}
    assert len(values(two, {"key": "seed", "values": [0, 1]})) == 4
    assert refused(doc(two, three)) == "s.toml: sweep.axis make 6 points; at most 4"
    assert len(values({"key": "x_d", "values": [1.0, 2.0, 3.0, 4.0]}, {"key": "seed", "values": [0, 1, 2, 3]},
                      combine="zip")) == 4  # zip: as many points as one axis has values
    assert spec_module.MAX_POINTS == 4 and parse_sweep(doc(), "s.toml").runs == 2


def test_the_documented_limits():
    """docs/robustness.md: a million points at most; progress from 20 000 points on."""
    assert spec_module.MAX_POINTS == 1_000_000 and spec_module.PROGRESS_POINTS == 20_000


# -- the values of an axis ---------------------------------------------------------------------------

def test_a_grid_is_num_values_from_start_to_stop():
    assert values(grid_axis(start=-0.3, stop=0.3, num=3)) == ((-0.3,), (0.0,), (0.3,))
    assert values(grid_axis(start=5.0, stop=20.0, num=4)) == ((5.0,), (10.0,), (15.0,), (20.0,))
    assert values(grid_axis(start=2.0, stop=1.0, num=3)) == ((2.0,), (1.5,), (1.0,))  # downwards too
    assert values(grid_axis(start=2.5, stop=5.0, num=1)) == ((2.5,),)  # one value: start
    (pts,) = zip(*values(grid_axis(start=1.0, stop=2.0, num=5)))
    assert pts == tuple(float(v) for v in np.linspace(1.0, 2.0, 5)) and all(type(v) is float for v in pts)


def test_a_log_grid_is_geometric():
    assert values(grid_axis(start=1.0, stop=100.0, num=3, log=True)) == ((1.0,), (10.0,), (100.0,))
    (pts,) = zip(*values(grid_axis(start=0.5, stop=2.0, num=9, log=True)))
    assert pts == tuple(float(v) for v in np.geomspace(0.5, 2.0, 9))
    assert pts[4] == pytest.approx(1.0, abs=1e-15)  # the middle of a symmetric ratio: 1x included
    assert values(grid_axis(start=1.0, stop=100.0, num=3, log=False)) == ((1.0,), (50.5,), (100.0,))


def test_an_integer_grid_stays_integers_and_any_other_is_floats():
    seeds = {"key": "seed", "grid": {"start": 0, "stop": 10, "num": 6}}
    (pts,) = zip(*values(seeds))
    assert pts == (0, 2, 4, 6, 8, 10) and all(type(v) is int for v in pts)
    assert values({"key": "seed", "grid": {"start": 3, "stop": 3, "num": 1}}) == ((3,),)
    for g, want in [({"start": 0, "stop": 1, "num": 3}, (0.0, 0.5, 1.0)),  # integer ends, fractional steps
                    ({"start": 0.0, "stop": 2, "num": 3}, (0.0, 1.0, 2.0)),  # a float end
                    ({"start": 0, "stop": 2.0, "num": 3}, (0.0, 1.0, 2.0)),
                    ({"start": 1, "stop": 100, "num": 3, "log": True}, (1.0, 10.0, 100.0))]:  # log: floats
        (pts,) = zip(*values(grid_axis(**g)))
        assert pts == want and all(type(v) is float for v in pts), g


def test_random_axes_are_seeded_draws_of_their_distribution():
    def draws(**r):
        (pts,) = zip(*values(random_axis(**r)))
        return pts

    rng = np.random.default_rng
    got = draws(distribution="uniform", low=5.0, high=20.0, n=4, seed=3)
    assert got == tuple(float(v) for v in rng(3).uniform(5.0, 20.0, 4)) and all(type(v) is float for v in got)
    assert all(5.0 <= v < 20.0 for v in got)
    got = draws(distribution="loguniform", low=0.5, high=2.0, n=4, seed=1)
    assert got == tuple(float(v) for v in np.exp(rng(1).uniform(math.log(0.5), math.log(2.0), 4)))
    assert all(0.5 <= v < 2.0 for v in got)
    got = draws(distribution="normal", mean=1.0, std=0.5, n=4, seed=0)
    assert got == tuple(float(v) for v in rng(0).normal(1.0, 0.5, 4))
    got = draws(distribution="normal", mean=1.0, std=0.0, n=1, seed=0)  # std 0: the mean
    assert got == (1.0,)
    ramp = {"key": "x_d", "grid": {"start": 1.0, "stop": 20.0, "num": 20}}  # zip: 20 distinct points
    seeds, _ = zip(*values(random_axis("seed", distribution="integers", low=0, high=3, n=20, seed=5), ramp,
                           combine="zip"))
    assert seeds == tuple(int(v) for v in rng(5).integers(0, 3, 20, endpoint=True))
    assert set(seeds) == {0, 1, 2, 3} and all(type(v) is int for v in seeds)  # high inclusive
    assert draws(distribution="uniform", low=5.0, high=20.0, n=4, seed=3) != draws(distribution="uniform", low=5.0,
                                                                                  high=20.0, n=4, seed=4)


def test_a_random_axis_that_draws_a_point_twice_is_refused():
    twice = random_axis("seed", distribution="integers", low=0, high=0, n=2, seed=0)  # 0, 0
    assert refused(doc(twice)) == ("s.toml: sweep.axis give the same point twice (a random axis drew a value "
                                   "twice?); each point is one row, keyed by its values")
    assert values(random_axis("seed", distribution="integers", low=0, high=0, n=1, seed=0)) == ((0,),)


def test_values_keep_their_order_and_type():
    assert values({"key": "x_d", "values": [3.0, 1.0, 2]}) == ((3.0,), (1.0,), (2,))
    pts = values({"key": "seed", "values": [np.int64(2), np.int64(0)]}, {"key": "x_d", "values": [np.float64(1.5)]})
    assert pts == ((2, 1.5), (0, 1.5)) and [type(v) for v in pts[0]] == [int, float]  # numpy -> Python numbers
    pts = values({"key": "estimator.kind", "values": ["own", "none"]})  # strings
    assert pts == (("own",), ("none",))


# -- combine: product and zip -----------------------------------------------------------------------

A3 = {"key": "x_d", "values": [1.0, 2.0, 3.0]}
B2 = {"key": "seed", "values": [7, 8]}


def test_product_is_every_combination_the_last_axis_fastest():
    spec = parse_sweep(doc(A3, B2), "s.toml")
    assert spec.combine == "product" and spec.keys == ("x_d", "seed")
    assert spec.points == ((1.0, 7), (1.0, 8), (2.0, 7), (2.0, 8), (3.0, 7), (3.0, 8))
    assert spec.axes == (Axis("x_d", (1.0, 2.0, 3.0)), Axis("seed", (7, 8)))
    assert [(sc.x_d, sc.seed) for sc in spec.scenarios] == list(spec.points)
    assert spec.runs == 6
    assert parse_sweep(doc(B2, A3, combine="product"), "s.toml").points == (
        (7, 1.0), (7, 2.0), (7, 3.0), (8, 1.0), (8, 2.0), (8, 3.0))
    three = parse_sweep(doc(A3, B2, {"key": "initial.theta", "values": [0.1, 0.2]}), "s.toml")
    assert len(three.points) == 12 and three.points[:3] == ((1.0, 7, 0.1), (1.0, 7, 0.2), (1.0, 8, 0.1))
    assert three.scenarios[1].initial == (0.0, 0.0, 0.2, 0.0)


def test_zip_puts_the_axes_side_by_side():
    a2 = {"key": "x_d", "values": [1.0, 2.0]}
    spec = parse_sweep(doc(a2, B2, combine="zip"), "s.toml")
    assert spec.combine == "zip" and spec.points == ((1.0, 7), (2.0, 8))
    assert [(sc.x_d, sc.seed) for sc in spec.scenarios] == [(1.0, 7), (2.0, 8)]
    assert refused(doc(A3, B2, combine="zip")) == "s.toml: sweep.combine = 'zip' needs axes of one length; got [3, 2]"
    assert parse_sweep(doc(A3, combine="zip"), "s.toml").points == ((1.0,), (2.0,), (3.0,))  # one axis: itself


def test_a_point_is_checked_as_a_whole():
    """Each value alone is fine; one combination is not (eta / M too fast): the point is named."""
    eta, mass = {"key": "plant.eta", "values": [10.0, 1500.0]}, {"key": "plant.M", "values": [0.5, 1.0]}
    assert refused(doc(eta, mass)) == (
        "s.toml: point (plant.eta = 1500.0, plant.M = 0.5) gives a bad scenario: paper.toml: scenario 'pulse_xd1': "
        "plant: eta / M = 3000 1/s is faster than the 1 ms physics step integrates (at most 2000 1/s, "
        "docs/scenarios.md); with M = 0.5 kg, m = 1 kg, l = 0.5 m, eta = 1500 kg/s")
    spec = parse_sweep(doc(eta, mass, combine="zip"), "s.toml")  # zip never pairs 1500 with 0.5
    assert [(sc.plant_params.eta, sc.plant_params.M) for sc in spec.scenarios] == [(10.0, 0.5), (1500.0, 1.0)]


# -- the other keys and their defaults ---------------------------------------------------------------

def test_the_defaults_of_the_optional_keys():
    spec = parse_sweep(doc(drop=("set",)), "s.toml")
    assert (spec.name, spec.scenario, spec.case, spec.controllers) == ("s", "pulse_xd1", "A", ("gsmpc",))
    assert (spec.plant, spec.stop_on_fall, spec.combine, spec.description) == ("mujoco", True, "product", "")
    assert dict(spec.settings) == {} and spec.source == "s.toml"
    assert spec.document == doc(drop=("set",))
    assert spec.scenarios[0].duration == all_shipped()["pulse_xd1"].duration
    spec = parse_sweep(doc(plant="ode", stop_on_fall=False, description="a map", name="a-b_9", case="D"), "x.toml")
    assert (spec.plant, spec.stop_on_fall, spec.description, spec.name, spec.case) == ("ode", False, "a map",
                                                                                      "a-b_9", "D")
    assert spec.source == "x.toml"


def test_set_is_applied_at_every_point_as_dotted_keys():
    spec = parse_sweep(doc(B2, set={"duration": 2.0, "plant": {"M": 1.5}, "x_d": 0.5}), "s.toml")
    assert dict(spec.settings) == {"duration": 2.0, "plant.M": 1.5, "x_d": 0.5}
    for sc, (seed,) in zip(spec.scenarios, spec.points):
        assert (sc.duration, sc.plant_params.M, sc.x_d, sc.seed) == (2.0, 1.5, 0.5, seed)
    assert spec.scenarios[0].plant_params.eta == all_shipped()["pulse_xd1"].plant_params.eta  # the rest kept
    dotted = parse_sweep(doc(B2, set={"plant.M": 1.5}), "s.toml")
    assert dict(dotted.settings) == {"plant.M": 1.5} and dotted.scenarios[0].plant_params.M == 1.5


def test_optional_controllers_join_where_registered_in_order_once():
    spec = parse_sweep(doc(controllers=["single", "gsmpc"], controllers_if_registered=["lqr", "nothere", "gsmpc"]),
                       "s.toml")
    assert spec.controllers == ("single", "gsmpc", "lqr")
    assert spec.runs == 2 * 3
    assert parse_sweep(doc(controllers=["gsmpc", "gsmpc"]), "s.toml").controllers == ("gsmpc",)
    assert parse_sweep(doc(controllers_if_registered=[]), "s.toml").controllers == ("gsmpc",)


def test_every_controller_must_read_the_settings_its_points_set():
    horizon = {"key": "controller.horizon", "values": [10, 20]}
    assert parse_sweep(doc(horizon), "s.toml").scenarios[1].controller == (("horizon", 20),)
    assert refused(doc(horizon, controllers=["gsmpc", "lqr"])) == (
        "s.toml: sweep.controllers 'lqr' cannot run these points: scenario 'pulse_xd1': controller.horizon is not a "
        "setting of the lqr controller; valid keys: kind, r, model, governor, Ts, u_max, w_x, w_theta (an MPC key also "
        "as mpc.KEY)")
    # an optional controller is checked as well once it joins
    assert "'lqr' cannot run these points" in refused(doc(horizon, controllers_if_registered=["lqr"]))


def test_the_sweep_and_axis_keys_are_documented():
    assert list(SWEEP_KEYS)[:5] == ["name", "scenario", "scenario_file", "case", "controllers"]
    assert list(AXIS_KEYS) == ["key", "grid", "values", "random"]
    assert AXIS_KEYS["random"].endswith("distributions uniform (low, high), loguniform (low, high), normal (mean, std), "
                                        "integers (low, high)")
    assert spec_module.DISTRIBUTIONS == {"uniform": ("low", "high"), "loguniform": ("low", "high"),
                                         "normal": ("mean", "std"), "integers": ("low", "high")}


# -- apply_values -----------------------------------------------------------------------------------

def test_apply_values_sets_dotted_keys_in_a_copy():
    table = {"name": "b", "plant": {"M": 1.0, "m": 1.0}, "x_d": 1.0}
    out = apply_values(table, {"plant.M": 2.0, "x_d": 3.0, "initial.theta": 0.1, "a.b.c": 1})
    assert out == {"name": "b", "plant": {"M": 2.0, "m": 1.0}, "x_d": 3.0, "initial": {"theta": 0.1},
                   "a": {"b": {"c": 1}}}
    assert table == {"name": "b", "plant": {"M": 1.0, "m": 1.0}, "x_d": 1.0}  # the table is not changed
    assert apply_values(table, {}) == table and apply_values(table, {}) is not table
    with pytest.raises(ScenarioFileError) as e:
        apply_values({"plant": 3}, {"plant.eta": 1.0})
    assert str(e.value) == "plant.eta cannot be set: plant is not a table"
    with pytest.raises(ScenarioFileError) as e:
        apply_values({"a": {"b": "x"}}, {"a.b.c": 1.0})
    assert str(e.value) == "a.b.c cannot be set: a.b is not a table"
    assert apply_values({"plant": None}, {"plant.M": 2.0}) == {"plant": {"M": 2.0}}


def test_a_key_that_is_not_a_table_is_refused_with_the_axis_named():
    assert refused(doc({"key": "x_d.y", "values": [1.0]})) == (
        "s.toml: axis 'x_d.y' value 1.0 gives a bad scenario: x_d.y cannot be set: x_d is not a table")


# -- a scenario file beside the sweep file ---------------------------------------------------------

BASE_FILE = '[[scenario]]\nname = "mine"\nx_d = 2.0\nduration = 1.0\n'


def test_a_scenario_file_is_read_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "base.toml").write_text(BASE_FILE)
    d = doc(scenario="mine", scenario_file="base.toml", drop=("set",))
    spec = parse_sweep(d, "s.toml", tmp_path)
    assert spec.scenarios[0].x_d == 2.0 and spec.scenarios[0].source == str(tmp_path / "base.toml")
    assert parse_sweep(doc(scenario="mine", scenario_file=str(tmp_path / "base.toml"), drop=("set",)), "s.toml",
                       tmp_path / "elsewhere").scenarios[0].x_d == 2.0  # an absolute path as it is
    spec = parse_sweep(doc(scenario="pulse_xd20", scenario_file="base.toml"), "s.toml", tmp_path)
    assert spec.scenarios[0].x_d == 20.0  # the shipped scenarios stay available
    message = refused(doc(scenario="nope", scenario_file="base.toml"), base_dir=tmp_path)
    assert message == f"s.toml: sweep.scenario 'nope' is not a known scenario; valid: {', '.join(all_shipped())}, mine"
    assert refused(doc(scenario="mine", scenario_file="base.toml"), base_dir=None).startswith(
        "s.toml: sweep.scenario_file cannot be read: No such file or directory (base.toml)")


def test_a_bad_scenario_file_is_refused_naming_it(tmp_path):
    p = tmp_path / "base.toml"
    d = doc(scenario="mine", scenario_file="base.toml")
    p.write_text("[[scenario]\n")
    assert refused(d, base_dir=tmp_path).startswith("s.toml: sweep.scenario_file malformed TOML: ")
    assert refused(d, base_dir=tmp_path).endswith(f" ({p})")
    p.write_text('[[scenario]]\nname = "mine"\nx_d = "far"\n')
    assert refused(d, base_dir=tmp_path) == (
        f"s.toml: sweep.scenario_file is not a valid scenario file: {p}: scenario 'mine': x_d must be a number (finite, "
        "|x_d| <= 1e4), got 'far'")
    p.unlink()
    p.mkdir()
    assert refused(d, base_dir=tmp_path) == (f"s.toml: sweep.scenario_file is not a regular file (a folder, a FIFO or "
                                             f"a device) ({p})")


def test_load_sweep_reads_a_file_or_a_shipped_name(tmp_path):
    (tmp_path / "base.toml").write_text(BASE_FILE)
    path = write(tmp_path, '[sweep]\nname = "f"\nscenario = "mine"\nscenario_file = "base.toml"\ncase = "B"\n'
                           'controllers = ["gsmpc"]\n[[sweep.axis]]\nkey = "seed"\nvalues = [4]\n')
    spec = load_sweep(path)
    assert (spec.name, spec.case, spec.points, spec.source) == ("f", "B", ((4,),), str(path))
    assert spec.scenarios[0].x_d == 2.0  # base.toml beside the file, wherever the command runs
    assert load_sweep(str(path)).points == ((4,),)
    roa = load_sweep("roa")
    assert roa.source == "roa (shipped)" and roa.name == "roa"
    assert roa.keys == ("initial.theta", "initial.theta_dot") and len(roa.points) == 15 * 15
    with pytest.raises(SweepFileError) as e:
        load_sweep(tmp_path / "nope.toml")
    assert str(e.value) == (f"{tmp_path / 'nope.toml'}: cannot read the sweep file (No such file or directory); "
                            f"shipped sweeps: {', '.join(shipped_sweeps())}")
    with pytest.raises(SweepFileError) as e:
        load_sweep(write(tmp_path, "[sweep\n", "bad.toml"))
    assert str(e.value).startswith(f"{tmp_path / 'bad.toml'}: malformed TOML: ")
    (tmp_path / "roa").mkdir()  # a path that exists is a path, not a shipped name
    with pytest.raises(SweepFileError, match="is not a regular file"):
        load_sweep(tmp_path / "roa")


def test_the_shipped_sweeps_are_the_toml_files_beside_the_module():
    assert shipped_sweeps() == {"eta_M": "eta_M.toml", "gauss_mc": "gauss_mc.toml", "horizon": "horizon.toml",
                                "roa": "roa.toml", "roa_circle": "roa_circle.toml", "roa_circle_lqr": "roa_circle_lqr.toml",
                                "roa_circle_robust": "roa_circle_robust.toml"}


def test_progress_is_called_every_tenth_of_a_large_sweep(monkeypatch):
    monkeypatch.setattr(spec_module, "PROGRESS_POINTS", 25)
    calls = []
    grid = {"key": "x_d", "grid": {"start": 1.0, "stop": 25.0, "num": 25}}
    parse_sweep(doc(grid), "s.toml", progress=lambda done, total: calls.append((done, total)))
    assert calls == [(i, 25) for i in (0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24)]  # every 25 // 10 points
    calls.clear()
    parse_sweep(doc({"key": "x_d", "grid": {"start": 1.0, "stop": 24.0, "num": 24}}), "s.toml",
                progress=lambda done, total: calls.append((done, total)))
    assert calls == []  # below PROGRESS_POINTS: no progress
    monkeypatch.setattr(spec_module, "PROGRESS_POINTS", 5)
    parse_sweep(doc({"key": "x_d", "values": [1.0, 2.0, 3.0, 4.0, 5.0]}), "s.toml",
                progress=lambda done, total: calls.append((done, total)))
    assert calls == [(i, 5) for i in range(5)]  # fewer than 10 points: every point
    assert parse_sweep(doc({"key": "x_d", "values": [1.0, 2.0, 3.0, 4.0, 5.0]}), "s.toml", progress=None).runs == 5


class _Built(Exception):
    pass


def test_progress_starts_at_twenty_thousand_points():
    """The real threshold: a 20 000-point sweep reports (0, 20000) before building its first point."""
    def progress(done, total):
        raise _Built((done, total))

    axes = ({"key": "x_d", "grid": {"start": 1.0, "stop": 2.0, "num": 200}},
            {"key": "initial.theta", "grid": {"start": -0.1, "stop": 0.1, "num": 100}})
    with pytest.raises(_Built) as e:
        parse_sweep(doc(*axes), "s.toml", progress=progress)
    assert e.value.args[0] == (0, 20_000)


def test_a_sweep_spec_built_in_code_has_the_files_defaults():
    """SweepSpec's defaults are a sweep file's (plant, stop_on_fall, combine, settings, description,
    source, document), and its repr leaves out the scenarios and the document (long)."""
    spec = parse_sweep(doc(drop=("set",)), "s.toml")
    built = spec_module.SweepSpec(spec.name, spec.scenario, spec.case, spec.controllers, spec.axes, spec.points,
                                  spec.scenarios)
    assert (built.plant, built.stop_on_fall, built.combine, dict(built.settings)) == ("mujoco", True, "product", {})
    assert (built.description, built.source, dict(built.document)) == ("", "", {})
    assert built == dataclasses.replace(spec, source="", document={})
    text = repr(spec)
    assert "scenarios=" not in text and "document=" not in text and "Scenario(" not in text
    assert text.startswith("SweepSpec(name='s', scenario='pulse_xd1', case='A', controllers=('gsmpc',), axes=")


def test_the_first_unknown_top_level_key_is_named_whatever_its_place():
    assert refused({**DOC, "zz": 1}) == "s.toml: unknown top-level key 'zz'; a sweep file holds one [sweep] table"
    assert refused({**DOC, "zz": 1, "aa": 2}) == ("s.toml: unknown top-level key 'aa'; a sweep file holds one [sweep] "
                                                  "table")


def test_the_first_axis_given_twice_is_named():
    x, s = {"key": "x_d", "values": [1.0]}, {"key": "seed", "values": [0]}
    assert refused(doc(x, s, x, s)) == "s.toml: axis 'x_d' is given twice"
    assert refused(doc(s, x, x)) == "s.toml: axis 'x_d' is given twice"


def test_a_log_grid_needs_both_ends_above_zero():
    assert values(grid_axis(start=1.0, stop=0.25, num=3, log=True)) == ((1.0,), (0.5,), (0.25,))  # downwards
    assert refused(doc(grid_axis(start=1.0, stop=0.0, num=3, log=True))) == (
        "s.toml: axis 'x_d' grid with log = true needs start and stop > 0, got 1.0, 0.0")


def test_every_points_controller_settings_are_checked_with_every_controller():
    """The second point's setting is the one gsmpc refuses: each distinct set of settings is
    checked, not only the first point's."""
    w_x = {"key": "controller.w_x", "values": [1.0, -1.0]}
    assert refused(doc(w_x)) == ("s.toml: sweep.controllers 'gsmpc' cannot run these points: scenario 'pulse_xd1': "
                                 "controller: MPCSettings.w_x must be >= 0 (weights cannot be negative), got -1.0")


def test_a_shipped_sweep_reports_its_progress_too(monkeypatch):
    monkeypatch.setattr(spec_module, "PROGRESS_POINTS", 100)
    calls = []
    spec = load_sweep("roa", lambda done, total: calls.append((done, total)))
    assert len(spec.points) == 225 and calls == [(i, 225) for i in range(0, 225, 22)]  # every 225 // 10 points
