"""``--check``: the exit status says whether every case passed the study's criteria."""

import json

from gsmpc.cli import EXIT_FAILED_CHECK, main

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
