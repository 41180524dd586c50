"""python -m gsmpc.play: the option checks and the keys (fast), and a scripted mouse drag in MuJoCo's
viewer under Xvfb (marker ``viewer``: skipped, naming what is missing, without Xvfb, glfw or GL)."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gsmpc.logs.files import read_csv
from gsmpc.logs.mcap_sink import verify_mcap
from gsmpc.study.runner import RunOptions
from gsmpc.study.scenarios import all_shipped, get_scenario

ROOT = Path(__file__).resolve().parent.parent
HOLD = textwrap.dedent("""
    [[scenario]]
    name = "hold"
    x_d = 0.0
""")


def _run(args, tmp_path, timeout=120, xvfb=False):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "gsmpc.play", *args]
    if xvfb:
        env.update(MUJOCO_GL="glfw", LIBGL_ALWAYS_SOFTWARE="1")
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=tmp_path, env=env)


# -- fast: the option checks exit 2 naming the bad value, before any window ------------------------

@pytest.mark.parametrize("args, named", [
    (["--scenario", "no_such"], "no_such"),
    (["--scenario", "pulse_xd1", "--controller", "pid"], "pid"),
    (["--scenario", "pulse_xd1", "--steps", "0"], "--steps"),
    (["--scenario", "pulse_xd1", "--set", "controller.nope=1"], "nope"),
    (["--scenario", "pulse_xd1", "--duration", "1e9"], "--duration"),
    (["--scenario", "pulse_xd1", "--drag", "wheel:0:1:0.1"], "--drag"),
    ([], "--scenario"),
])
def test_bad_options_exit_2_naming_them(tmp_path, args, named):
    r = _run([*args, "--out", str(tmp_path / "out")], tmp_path)
    assert r.returncode == 2, r.stderr
    assert "gsmpc.play: error:" in r.stderr and named in r.stderr, r.stderr
    assert not (tmp_path / "out" / "no_such").exists()


def test_keys_move_the_target_pause_and_switch_the_controller():
    from gsmpc.play import _DOWN, _LEFT, _RIGHT, _SPACE, _UP, TARGET_STEP, _Play

    sc = get_scenario("pulse_xd1", all_shipped())
    said, events = [], []
    p = _Play(sc, "A", RunOptions(), said.append)
    assert p.controller.config.kind == "gsmpc" and p.x_d == 1.0
    for key in (_RIGHT, _RIGHT, _LEFT, _SPACE, 49):  # 49 ("1") is the viewer's, not ours
        p.on_key(key)
    assert p.apply_keys(0.5, lambda t, text: events.append((t, text)))  # the pause restarts the clock
    assert p.x_d == 1.0 + TARGET_STEP and p.paused
    assert [e[1] for e in events][:3] == ["target x_d = 2 m (key Right)", "target x_d = 3 m (key Right)",
                                           "target x_d = 2 m (key Left)"]
    p.on_key(_UP)
    p.on_key(_UP)
    p.on_key(_DOWN)  # queued keys add up: one build, of the kind they end on
    p.apply_keys(1.0, lambda t, text: events.append((t, text)))
    assert p.controller.config.kind == "single" and set(p.built) == {"gsmpc", "single"}
    assert events[-1] == (1.0, "controller single")
    p.on_key(_DOWN)
    p.apply_keys(1.5, lambda t, text: events.append((t, text)))
    assert p.controller.config.kind == "gsmpc"


# -- under Xvfb: a scripted drag through the viewer's own perturbation ------------------------------

@pytest.fixture(scope="module")
def viewer_here(tmp_path_factory):
    """Skip unless MuJoCo's passive viewer opens under Xvfb here."""
    if shutil.which("xvfb-run") is None or shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (Debian: apt-get install xvfb xauth)")
    try:
        import glfw  # noqa: F401
    except ImportError:
        pytest.skip("the glfw package is not installed (pip install glfw; MuJoCo's viewer needs it)")
    probe = ("import mujoco, mujoco.viewer, threading\n"
             "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"0.1\"/></worldbody></mujoco>')\n"
             "before = set(threading.enumerate())\n"
             "v = mujoco.viewer.launch_passive(m, mujoco.MjData(m)); v.sync(); v.close()\n"
             "[t.join(10) for t in set(threading.enumerate()) - before]\n")
    env = dict(os.environ, MUJOCO_GL="glfw", LIBGL_ALWAYS_SOFTWARE="1")
    r = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-c", probe],
                       capture_output=True, text=True, timeout=120, env=env)
    if r.returncode != 0:
        pytest.skip(f"MuJoCo's viewer does not open under Xvfb here (no GL?): {r.stderr.strip()[-300:]}")


@pytest.mark.viewer
def test_a_scripted_drag_on_the_pole_is_logged_and_moves_the_pole(viewer_here, tmp_path):
    (tmp_path / "hold.toml").write_text(HOLD)
    out = tmp_path / "out"
    # x_d = 0 from rest: without the pull nothing moves, so every motion is the pull's
    r = _run(["--scenario-file", "hold.toml", "--scenario", "hold", "--steps", "100", "--out", str(out),
              "--drag", "pole:0.5:0.8:0.05"], tmp_path, timeout=300, xvfb=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Left" in r.stdout and "space" in r.stdout  # the keys are told
    csv, mcap = out / "hold" / "A.csv", out / "hold" / "A.mcap"
    verify_mcap(mcap)
    a = read_csv(csv)
    assert len(a["t"]) == 100
    pushed = np.flatnonzero(a["f_user_pole"])
    assert pushed[0] == 25 and pushed[-1] < 40  # 0.5 s to 0.8 s at Ts = 0.02 s
    # the pull to +x is along -x negative in gsmpc's sign: -stiffness x mass x 0.05 m at first
    assert -30 < a["f_user_pole"][25] < -5
    np.testing.assert_array_equal(a["f_m"], a["f_user_pole"])  # case A: the pull is all of f_m
    assert not a["f_user_cart"].any() and not a["f_M"].any()
    assert np.all(a["theta"][:25] == 0) and np.all(a["x"][:25] == 0)
    # the pole leans toward +x (theta < 0) under the pull, then the controller catches it
    assert a["theta"][26:32].min() < -math.radians(0.5)
    assert abs(a["theta"][-1]) < math.radians(2)
    assert set(a["driver"]) == {"gsmpc"}
    with open(mcap, "rb") as f:
        from mcap.reader import make_reader

        reader = make_reader(f)
        result = {m.name: dict(m.metadata) for m in reader.iter_metadata()}["result"]
    assert result["rows"] == "100" and result["interrupted"] == "false"
    assert float(result["peak_f_user_pole"]) > 5
