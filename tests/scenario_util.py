"""What the scenario tests share: a one-scenario document parsed or refused, a valid scenario
file's text, and writing a file into the test's folder."""

import pytest

from gsmpc.study.scenarios import ScenarioFileError, parse_scenarios

#: A scenario file that uses most keys, every one valid.
GOOD = """
[[scenario]]
name = "my-push_1"
x_d = 2.0
duration = 4.0
cases = ["A", "C"]
seed = 11
settle_by = 3.5
f_M = { kind = "step", value = 3.0, t_start = 1.0 }
[scenario.plant]
M = 1.2
eta = 9.0
[scenario.initial]
theta = 0.1
x_dot = -0.5
"""


def parse(**table):
    """The one scenario of a document ``{name = "s", x_d = 1, **table}``."""
    (only,) = parse_scenarios({"scenario": [{"name": "s", "x_d": 1.0, **table}]}, "f.toml").values()
    return only


def refused(needle, doc=None, **table):
    """The message of the ScenarioFileError that such a document (or ``doc``) raises; it names the
    file and holds ``needle``."""
    with pytest.raises(ScenarioFileError) as e:
        parse_scenarios(doc if doc is not None else {"scenario": [{"name": "s", "x_d": 1.0, **table}]}, "f.toml")
    msg = str(e.value)
    assert msg.startswith("f.toml: ") and needle in msg, msg
    return msg


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p
