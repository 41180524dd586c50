"""The study's command line (gsmpc/cli.py, ``python -m gsmpc.sim``): short closed-loop runs of each
family and the output contract; ``--check``: the exit status says whether every case passed the
study's criteria; ``--list``; a user's scenario file; bad options and files exit 2 with a message
and no traceback, before any work."""

import csv
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from gsmpc.cli import EXIT_FAILED_CHECK, main
from gsmpc.control.estimator import ESTIMATE_FIELDS
from gsmpc.control.gsmpc import SCHEDULE_FIELDS
from gsmpc.logs.records import csv_columns, record_fields
from gsmpc.study.scenarios import get_scenario

from scenario_util import GOOD, write


NAMES = ["pulse_xd1", "pulse_xd20", "pulse_xd40", "gauss_xd1", "gauss_xd20", "gauss_xd40"]


SCENARIO = """
[[scenario]]
name = "step1"
x_d = 1.0
cases = ["A"]
{extra}
"""


def run(tmp_path, extra, *flags):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO.format(extra=extra))
    out = tmp_path / "runs"
    code = main(["--scenario-file", str(f), "--scenario", "step1", "--out", str(out), "--plant", "ode",
                 "--no-mcap", "--no-rerun", "--no-figure", "--quiet", "--jobs", "1", *flags])
    return code, json.loads((out / "step1" / "metrics.json").read_text())["cases"]["A"]


def test_exit_code_of_a_failed_check_is_one():
    assert EXIT_FAILED_CHECK == 1


def test_a_passing_scenario_exits_0_with_check(tmp_path):
    code, m = run(tmp_path, "", "--check")
    assert code == 0
    assert m["passed"] and m["failures"] == [] and m["settle_time"] < 8.0


def test_a_failing_scenario_exits_1_with_check_and_0_without(tmp_path, capsys):
    code, m = run(tmp_path, "settle_by = 0.5", "--check")  # nothing settles a 1 m step in 0.5 s
    assert code == 1
    assert not m["passed"] and len(m["failures"]) == 1 and m["failures"][0].startswith("case A settled")
    assert "0/1 cases pass" in capsys.readouterr().out
    code, _ = run(tmp_path, "settle_by = 0.5")
    assert code == 0  # without --check the verdict is reported, not the exit status


def test_a_short_run_fails_the_duration_criterion(tmp_path):
    code, m = run(tmp_path, "", "--check", "--duration", "2")
    assert code == 1 and any("< 30 s" in f for f in m["failures"])


CONTRACT = ["t", "x", "x_dot", "theta", "theta_dot", "u", "f_m", "f_M", "x_ref", "controller"]


def run_cli(tmp_path, *args):
    return main(["--out", str(tmp_path), "--no-mcap", "--no-rerun", "--quiet", *args])


@pytest.mark.parametrize("name, duration", [("pulse_xd1", 10.0), ("gauss_xd1", 4.0)])
def test_short_run_of_each_family(tmp_path, name, duration, capsys):
    assert run_cli(tmp_path, "--scenario", name, "--case", "D", "--duration", str(duration)) == 0
    out = capsys.readouterr().out
    assert "settle [s]" in out and "switches" in out  # the summary table
    d = tmp_path / name
    with open(d / "D.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0].keys())[: len(CONTRACT)] == CONTRACT
    # the paper's scenario, exact sensor: no estimator by default, the diagnostics end the row
    assert tuple(rows[0].keys()) == csv_columns(record_fields(SCHEDULE_FIELDS, ()))
    assert not {f.name for f in ESTIMATE_FIELDS} & set(rows[0])
    Ts = float(rows[1]["t"]) - float(rows[0]["t"])
    assert len(rows) == round(duration / Ts)
    t = np.array([float(r["t"]) for r in rows])
    u = np.array([float(r["u"]) for r in rows])
    ctrl = np.array([int(r["controller"]) for r in rows])
    assert np.all(np.abs(u) <= 100.0) and set(ctrl) <= set(range(7)) and len(set(ctrl)) > 1
    assert all(float(r["x_ref"]) == 1.0 for r in rows)
    # the disturbance columns are the scenario's disturbances at the control instants
    f_m, f_M = get_scenario(name).disturbances("D")
    np.testing.assert_allclose([float(r["f_m"]) for r in rows], f_m(t), atol=1e-12)
    np.testing.assert_allclose([float(r["f_M"]) for r in rows], f_M(t), atol=1e-12)
    m = json.loads((d / "metrics.json").read_text())
    assert m["scenario"] == name and set(m["cases"]) == {"D"}
    assert m["cases"]["D"]["peak_u"] == pytest.approx(np.abs(u).max())
    assert (d / f"{name}.png").stat().st_size > 10_000
    assert not list(d.glob("*.part"))


def test_single_controller_and_ode_plant(tmp_path):
    assert run_cli(tmp_path, "--scenario", "pulse_xd1", "--case", "A", "--duration", "3",
                   "--controller", "single", "--plant", "ode") == 0
    with open(tmp_path / "pulse_xd1" / "A.csv", newline="") as fh:
        assert {int(r["controller"]) for r in csv.DictReader(fh)} == {0}
    m = json.loads((tmp_path / "pulse_xd1" / "metrics.json").read_text())
    assert m["plant"] == "ode" and m["controller"]["kind"] == "single"


def test_the_figure_has_the_four_cases(tmp_path):
    assert run_cli(tmp_path, "--scenario", "gauss_xd1", "--duration", "2") == 0
    for c in "ABCD":
        assert (tmp_path / "gauss_xd1" / f"{c}.csv").is_file()
    m = json.loads((tmp_path / "gauss_xd1" / "metrics.json").read_text())
    assert set(m["cases"]) == set("ABCD")
    assert all(math.isfinite(m["cases"][c]["peak_theta"]) for c in "ABCD")


def test_daqp_backend_from_the_cli(tmp_path):
    pytest.importorskip("daqp")
    assert run_cli(tmp_path, "--scenario", "pulse_xd1", "--case", "A", "--duration", "3", "--qp-solver", "daqp") == 0
    m = json.loads((tmp_path / "pulse_xd1" / "metrics.json").read_text())
    assert m["controller"]["mpc"]["solver"] == "daqp" and m["cases"]["A"]["fallbacks"] == 0


def test_list_prints_one_line_each(capsys):
    assert main(["--list"]) == 0
    out = capsys.readouterr().out
    paper, beyond = out.strip().split("\n\n")
    lines = paper.splitlines()
    assert lines[0].startswith("# paper.toml") and [ln.split()[0] for ln in lines[1:]] == NAMES
    lines = beyond.splitlines()
    assert lines[0].startswith("# beyond.toml") and "push_xd1" in [ln.split()[0] for ln in lines[1:]]
    assert not set(NAMES) & {ln.split()[0] for ln in lines[1:]}


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--scenario", "nope"], "pulse_xd1, pulse_xd20"),
        ([], "--scenario is required"),
        (["--scenario", "gauss_xd1", "--case", "E"], "invalid choice: 'E'"),
        (["--scenario", "gauss_xd1", "--plant", "bullet"], "invalid choice: 'bullet'"),
        (["--scenario", "gauss_xd1", "--controller", "no-such-controller"], "invalid choice: 'no-such-controller'"),
        (["--scenario", "gauss_xd1", "--duration", "-1"], "--duration must be at least 0.1 s (two control periods of 0.02 s, and MIN_DURATION)"),
        (["--scenario", "gauss_xd1", "--seed", "-3"], "--seed must be an integer in 0 .. 2**63-1"),
        (["--scenario", "gauss_xd1", "--governor", "far"], "--governor must be"),
    ],
)
def test_bad_values_exit_2_with_a_message(args, needle, capsys):
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2
    assert needle in capsys.readouterr().err


def test_module_entry_point_exits_2_on_unknown_scenario():
    r = subprocess.run([sys.executable, "-m", "gsmpc.sim", "--scenario", "bogus"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "valid scenarios: pulse_xd1" in r.stderr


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


def test_estimator_none_with_encoders_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--scenario", "pulse_xd1_encoders", "--estimator", "none", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "needs the full state" in capsys.readouterr().err


def test_scenario_all_is_the_papers_six_and_names_find_every_shipped_file(tmp_path):
    from gsmpc.cli import parse_options
    from gsmpc.study.scenarios import SCENARIOS

    scs = parse_options(["--scenario", "all", "--out", str(tmp_path)])[0]
    assert [s.name for s in scs] == list(SCENARIOS)
    scs, opts = parse_options(["--scenario", "push_xd1", "--out", str(tmp_path), "--estimator", "ekf"])[:2]
    assert [s.name for s in scs] == ["push_xd1"] and scs[0].source == "beyond.toml" and opts.estimator == "ekf"
    assert parse_options(["--scenario", "pulse_xd1", "--out", str(tmp_path)])[1].estimator is None  # the scenario's


def sim_process(*args, timeout=60, **kw):
    return subprocess.run([sys.executable, "-m", "gsmpc.sim", *args], capture_output=True, text=True,
                          timeout=timeout, **kw)


@pytest.mark.parametrize("args, needle", [
    (["--scenario", "pulse_xd1", "--duration", "0.02"], "--duration must be at least 0.1 s"),
    (["--scenario", "pulse_xd1", "--duration", "0.001"], "--duration must be at least 0.1 s"),
    (["--scenario", "push_xd1", "--case", "A"], "--case A: scenario 'push_xd1' has cases B, C, D"),
])
def test_the_cli_refuses_short_runs_and_cases_a_scenario_lacks(tmp_path, args, needle):
    p = sim_process(*args, "--out", str(tmp_path))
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
    p = sim_process("--scenario-file", str(path), "--out", str(tmp_path / "runs"))
    assert p.returncode == 2 and str(path) in p.stderr and needle in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert time.monotonic() - t0 < 30  # refused while parsing, not after allocating or running
    assert not (tmp_path / "runs" / "s").exists()


def test_the_red_teams_file_exits_2_naming_the_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[[scenario]]\nname = "s"\nx_d = 0.0\n[scenario.plant]\neta = 1e12\n'
                    '[scenario.initial]\ntheta = 0.3\n')
    p = subprocess.run([sys.executable, "-m", "gsmpc.sim", "--scenario-file", str(path), "--check", "--out",
                        str(tmp_path / "runs")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "plant: eta / M = 1e+12 1/s" in p.stderr and "Traceback" not in p.stderr
