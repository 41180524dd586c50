"""Everything the file parser refuses, the Python API refuses too (the rules live in the dataclasses'
own validation, ``gsmpc.study.scenarios.validate``), and the smaller red-team probes: very short
durations, delays that are not whole periods, a noise hold below the physics step, names that
would leave the output folder, files that are not files."""

import math
import os
import subprocess
import sys
import time
from dataclasses import replace

import pytest

import gsmpc as gs
from gsmpc.plant.sensors import SensorSettings
from gsmpc.study.disturbances import DisturbanceSpec
from gsmpc.study.scenarios import MAX_NAME, MIN_DURATION, SCENARIOS, ScenarioFileError, load_scenarios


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


def test_a_name_that_would_leave_the_output_folder_writes_nothing(tmp_path):
    with pytest.raises(ValueError, match="name must be lowercase"):
        gs.run_study([gs.Scenario(name="../escaped", x_d=1.0)], gs.RunOptions(out=tmp_path / "out"))
    assert not (tmp_path / "escaped").exists()


def test_run_case_runs_only_the_scenarios_cases():
    sc = replace(SCENARIOS["pulse_xd1"], cases=("A",), duration=1.0)
    with pytest.raises(ValueError, match=r"case 'B' is not one of scenario 'pulse_xd1'\'s cases \(A\)"):
        gs.run_case(sc, "B", gs.MujocoPlant(), gs.Controller())


def test_run_case_needs_two_control_periods():
    sc = replace(SCENARIOS["pulse_xd1"], duration=1.0)
    with pytest.raises(ValueError, match="shorter than two control periods"):
        gs.run_case(sc, "A", gs.MujocoPlant(), gs.Controller(), duration=0.02)


def test_cases_given_as_a_list_become_a_tuple():
    assert gs.Scenario(name="s", x_d=1.0, cases=["A", "C"]).cases == ("A", "C")


def run(*args, timeout=60, **kw):
    return subprocess.run([sys.executable, "-m", "gsmpc.sim", *args], capture_output=True, text=True,
                          timeout=timeout, **kw)


@pytest.mark.parametrize("args, needle", [
    (["--scenario", "pulse_xd1", "--duration", "0.02"], "--duration must be at least 0.1 s"),
    (["--scenario", "pulse_xd1", "--duration", "0.001"], "--duration must be at least 0.1 s"),
    (["--scenario", "push_xd1", "--case", "A"], "--case A: scenario 'push_xd1' has cases B, C, D"),
])
def test_the_cli_refuses_short_runs_and_cases_a_scenario_lacks(tmp_path, args, needle):
    p = run(*args, "--out", str(tmp_path))
    assert p.returncode == 2 and needle in p.stderr and "Traceback" not in p.stderr, p.stderr


@pytest.mark.parametrize("body, needle", [
    ("duration = 0.02\n", "duration must be >= 0.1"),
    ("duration = 0.001\n", "duration must be >= 0.1"),
    ("[scenario.sensor]\ndelay = 0.03\n", "sensor.delay: sensor delay 0.03 s is not a whole number of control periods"),
    ('f_m = { kind = "gauss", sigma = 1.0, hold = 1e-12 }\n', "f_m.hold must be >= 0.001 (the physics step)"),
    ("[scenario.plant]\neta = 1e12\n", "plant: eta / M = 1e+12 1/s"),
])
def test_a_file_is_refused_at_parse_time_naming_the_file_and_the_key(tmp_path, body, needle):
    path = tmp_path / "s.toml"
    path.write_text('[[scenario]]\nname = "s"\nx_d = 1.0\n' + body)
    t0 = time.monotonic()
    p = run("--scenario-file", str(path), "--out", str(tmp_path / "runs"))
    assert p.returncode == 2 and str(path) in p.stderr and needle in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert time.monotonic() - t0 < 30  # refused while parsing, not after allocating or running
    assert not (tmp_path / "runs" / "s").exists()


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
