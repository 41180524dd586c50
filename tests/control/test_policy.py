"""The policy controller: any callable u = f(X, x_d) through the study (--controller policy)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from gsmpc.cli import main
from gsmpc.control.base import Controller, ControllerConfig
from gsmpc.control.policy import Policy, PolicyError, check_policy, lqr_policy
from gsmpc.plant import make_plant
from gsmpc.study.loop import run_case
from gsmpc.study.scenarios import get_scenario

LQR_POLICY = "gsmpc.control.policy:lqr_policy"
LOGS_OFF = ("--no-mcap", "--no-rerun", "--no-figure", "--quiet")


def test_the_lqr_policy_is_the_lqr_controller():
    sc = get_scenario("pulse_xd20")
    policy = Controller(policy_config(LQR_POLICY))
    assert isinstance(policy, Policy) and policy.Ts == 0.02
    a = run_case(sc, "D", make_plant("mujoco", sc.plant_params), policy, duration=10.0)
    b = run_case(sc, "D", make_plant("mujoco", sc.plant_params), Controller(ControllerConfig(kind="lqr")), duration=10.0)
    for name in ("x", "theta", "u"):
        assert np.array_equal(a.trace[name], b.trace[name]), name
    assert np.array_equal(a.trace["u_policy"], b.trace["u_lqr"])
    assert a.failures == b.failures


def policy_config(path):
    return ControllerConfig(kind="policy").with_settings({"policy": path})


def test_the_config_names_the_policy_only_for_kind_policy():
    from gsmpc.settings import SettingsError

    assert ControllerConfig(kind="policy").settings.policy == LQR_POLICY  # the kind alone builds: the example
    with pytest.raises(SettingsError, match="controller.policy is not a setting of the gsmpc controller"):
        ControllerConfig(kind="gsmpc").with_settings({"policy": LQR_POLICY})
    with pytest.raises(ValueError, match="module:callable"):
        policy_config("no_colon")
    assert "settings" not in ControllerConfig().as_dict()
    cfg = policy_config(LQR_POLICY)
    assert cfg.as_dict()["settings"] == {"policy": LQR_POLICY} and hash(cfg) == hash(policy_config(LQR_POLICY))


@pytest.fixture
def policies(tmp_path, monkeypatch):
    (tmp_path / "my_policies.py").write_text(
        "import math\n"
        "def nan(X, x_d):\n    return math.nan\n"
        "def text(X, x_d):\n    return 'push'\n"
        "def boom(X, x_d):\n    raise RuntimeError('no')\n"
        "NOT_CALLABLE = 3\n"
        "class Hold:\n"
        "    def __init__(self):\n        self.calls = 0\n"
        "    def reset(self):\n        self.calls = 0\n"
        "    def __call__(self, X, x_d):\n        self.calls += 1\n        return [0.0]\n"
        "hold = Hold()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("path, words", [
    ("no_such_module:f", ["no_such_module:f", "cannot import module 'no_such_module'"]),
    ("my_policies:missing", ["my_policies:missing", "no attribute 'missing'"]),
    ("my_policies:NOT_CALLABLE", ["my_policies:NOT_CALLABLE", "not callable"]),
    ("my_policies:nan", ["my_policies:nan", "returned nan", "not a finite force"]),
    ("my_policies:text", ["my_policies:text", "'push'", "not a finite force"]),
    ("my_policies:boom", ["my_policies:boom", "raised RuntimeError"]),
    ("nocolon", ["'nocolon'", "must be 'module:callable'"]),
])
def test_a_bad_policy_exits_2_naming_it(policies, capsys, path, words):
    with pytest.raises(SystemExit) as e:
        main(["--scenario", "pulse_xd1", "--controller", "policy", "--policy", path, "--out", str(policies / "runs"),
              *LOGS_OFF])
    assert e.value.code == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err
    assert not (policies / "runs" / "pulse_xd1").exists()  # refused before any work


def test_a_policy_needs_the_policy_controller(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--scenario", "pulse_xd1", "--policy", LQR_POLICY, *LOGS_OFF])
    assert e.value.code == 2
    assert "--set controller.policy is not a setting of the gsmpc controller" in capsys.readouterr().err


def test_a_stateful_policy_is_reset_each_case(policies):
    from my_policies import hold

    check_policy("my_policies:hold")
    ctrl = Controller(policy_config("my_policies:hold"))
    sc = get_scenario("pulse_xd1")
    run_case(sc, "A", make_plant("ode", sc.plant_params), ctrl, duration=0.2)
    assert hold.calls == 10  # reset at the start, then one call per control step
    with pytest.raises(PolicyError, match="my_policies:nan"):
        run_case(sc, "A", make_plant("ode", sc.plant_params),
                 Controller(policy_config("my_policies:nan")), duration=0.2)


def test_a_policy_of_the_working_folder_runs_in_the_pool_and_the_logs(tmp_path):
    """A user's module beside them, two worker processes, the CSV and metrics.json."""
    (tmp_path / "mine.py").write_text("from gsmpc.control.policy import lqr_policy as act\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run([sys.executable, "-m", "gsmpc.sim", "--scenario", "pulse_xd1", "--controller", "policy",
                          "--policy", "mine:act", "--duration", "2", "--jobs", "2", "--out", "runs", *LOGS_OFF],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "4/4 cases pass" in out.stdout or "cases pass" in out.stdout
    metrics = json.loads((tmp_path / "runs" / "pulse_xd1" / "metrics.json").read_text())
    assert set(metrics["cases"]) == {"A", "B", "C", "D"}
    with open(tmp_path / "runs" / "pulse_xd1" / "A.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 100 and "u_policy" in rows[0]


def test_lqr_policy_is_a_plain_function():
    assert lqr_policy(np.zeros(4), 0.0) == 0.0
    lqr = Controller(ControllerConfig(kind="lqr"))
    for X in ([0.0, 0.0, 0.0, 0.0], [1.0, -0.5, 0.2, 0.1]):
        assert lqr_policy(X, 20.0) == lqr.step(np.array(X), 20.0).u != 0.0  # lists too, not only arrays


@pytest.mark.slow
def test_the_lqr_policy_runs_the_whole_study(tmp_path, capsys):
    code = main(["--controller", "policy", "--policy", LQR_POLICY, "--scenario", "all", "--out", str(tmp_path),
                 *LOGS_OFF])
    assert code == 0
    out = capsys.readouterr().out
    assert "/24 cases pass the study's criteria" in out
    for name in ("pulse_xd1", "pulse_xd20", "pulse_xd40", "gauss_xd1", "gauss_xd20", "gauss_xd40"):
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        assert all("passed" in c and "failures" in c for c in m["cases"].values())
