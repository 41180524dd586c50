"""The figures the docs quote come from the code (tools/results.py): the README's case-A settle
times are what ``python -m gsmpc.sim --scenario all`` prints (slow), and every generated block
is where the generator looks for it."""

import importlib.util
import json
import re
from pathlib import Path

import pytest

from gsmpc.cli import main
from gsmpc.study.scenarios import SCENARIOS

ROOT = Path(__file__).resolve().parents[2]


def results_tool():
    spec = importlib.util.spec_from_file_location("results_tool", ROOT / "tools" / "results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_generated_block_is_in_its_file():
    tool = results_tool()
    for file, name, _ in tool.BLOCKS:
        body = tool.block((ROOT / file).read_text(encoding="utf-8"), name)
        assert body is not None and "(generated)" not in body, f"{file}: block {name} missing or never generated"


def test_a_block_is_replaced_and_the_rest_kept():
    tool = results_tool()
    a, b = tool.marker("x")
    text = f"head\n{a}\nold\nlines\n{b}\ntail\n"
    assert tool.replace_block(text, "x", "new") == f"head\n{a}\nnew\n{b}\ntail\n"
    assert tool.block(tool.replace_block(text, "x", r"a \1 b"), "x") == r"a \1 b"  # the body is taken as it is
    with pytest.raises(ValueError, match="no <!-- results:y -->"):
        tool.replace_block(text, "y", "new")


@pytest.mark.slow
def test_the_readme_quotes_the_case_a_settle_times_that_scenario_all_gives(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["--scenario", "all", "--out", str(out), "--quiet", "--no-mcap", "--no-rerun", "--no-figure"]) == 0
    printed = capsys.readouterr().out
    assert "24/24 cases pass" in printed
    got = []
    for name in results_tool().PULSES:
        doc = json.loads((out / name / "metrics.json").read_text())
        t = f"{doc['cases']['A']['settle_time']:.2f}"  # the CLI's rounding (its summary table)
        assert re.search(rf"│\s+A\s+│\s+yes\s+│\s+{re.escape(t)}\s+│", printed), (name, t)
        got.append(t)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    quoted = re.search(r"\*\*([\d.]+) / ([\d.]+) / ([\d.]+) s\*\* for x_d = 1 / 20 / 40 m", readme)
    assert quoted, "the README's result sentence moved: regenerate it with python -m tools.results"
    assert list(quoted.groups()) == got, f"README says {quoted.groups()}, --scenario all gives {got}"
    assert f"All {4 * len(SCENARIOS)} cases pass" in readme
