"""Sweep files (sweep/spec.py): axes, grids, random points, zip and set; the shipped sweeps; bad
files exit 2 with the key named; list-valued axes and bad points refused; a large grid says that
it is being built."""

import pytest

pytest.importorskip("distributed", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")

from gsmpc.sweep.cli import main  # noqa: E402
from gsmpc.sweep.spec import SweepFileError, load_sweep, shipped_sweeps  # noqa: E402


# 2 s runs: short, but long enough for a tilted start to either settle or fall.
SMALL = """
[sweep]
name = "small"
scenario = "pulse_xd1"
case = "A"
controllers = ["gsmpc", "single"]
set = { duration = 2.0 }

[[sweep.axis]]
key = "plant.eta"
values = [5.0, 10.0]

[[sweep.axis]]
key = "initial.theta"
grid = { start = -0.3, stop = 0.3, num = 3 }
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# -- bad sweep files: exit 2, the key named ---------------------------------------------------------

@pytest.mark.parametrize("change, named", [
    (("plant.eta", "plant.etaa"), "plant.etaa"),
    (("values = [5.0, 10.0]", "values = [5.0, -1.0]"), "plant.eta"),
    (("initial.theta\"\ngrid = { start = -0.3, stop = 0.3", "initial.theta\"\ngrid = { start = -0.3, stop = 1.8"),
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
        assert spec.runs > 0 and "gsmpc" in spec.controllers
        assert name == "horizon" or "single" in spec.controllers  # the maps compare the paper's baseline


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
