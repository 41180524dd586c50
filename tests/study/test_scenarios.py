"""The scenario registry and the command line's errors."""

import dataclasses
import subprocess
import sys

import pytest

from gsmpc.study.scenarios import CASES, SCENARIOS, UnknownScenario, get_scenario
from gsmpc.cli import main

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
