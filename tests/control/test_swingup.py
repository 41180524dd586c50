"""The swing-up controller (gsmpc/control/swingup.py): the energy pump, the hand-over to the
catcher through the LQR funnel and back, the cart kept near x_d, wrapped angles, its settings
from a scenario file, and the scenario keys it needs (any initial angle, allow_fall, cart_bound)."""

import math

import numpy as np
import pytest

from gsmpc.cli import main
from gsmpc.control import Controller, ControllerConfig
from gsmpc.control.swingup import PLAN, PUMP, SwingUp, SwingUpSettings, pole_energy
from gsmpc.model.angles import wrap_angle, wrap_angles
from gsmpc.model.params import PARAMS
from gsmpc.plant.ode import OdePlant
from gsmpc.study.disturbances import Zero
from gsmpc.study.loop import closed_loop, run_case
from gsmpc.study.metrics import case_metrics, check_case
from gsmpc.study.runner import RunOptions, controller_config
from gsmpc.study.scenarios import Scenario, get_scenario, load_scenarios

HANGING = (0.0, 0.0, math.pi, 0.0)


def pump_only(**kw) -> SwingUp:
    """The swing-up without its planned move (no CasADi solve: fast)."""
    return Controller(ControllerConfig(kind="swingup").with_settings({"planned": False, **kw}))


def run(ctrl, X0, x_d=0.0, duration=6.0, plant=None):
    return closed_loop(plant or OdePlant(), ctrl, x_d, Zero(), Zero(), duration, X0=X0).arrays()


def settled_at(a, x_d=0.0) -> float:
    return case_metrics(a, x_d)["settle_time"]


# -- the parts --------------------------------------------------------------------------------------

def test_wrap_keeps_angles_within_half_a_turn_bit_for_bit():
    for th in (0.0, 1e-17, -0.3, math.pi, -math.pi, 3.0):
        assert wrap_angle(th) == th
    assert wrap_angle(2 * math.pi + 0.1) == pytest.approx(0.1)
    assert wrap_angle(-2 * math.pi - 0.1) == pytest.approx(-0.1)
    a = np.array([0.2, 7.0, -7.0, math.pi])
    assert np.array_equal(wrap_angles(a)[[0, 3]], a[[0, 3]])
    assert wrap_angles(a)[1:3] == pytest.approx([7.0 - 2 * math.pi, 2 * math.pi - 7.0])


def test_pole_energy_is_zero_upright_and_minus_2mgl_hanging():
    assert pole_energy(0.0, 0.0) == 0.0
    assert pole_energy(math.pi, 0.0) == pytest.approx(-2 * PARAMS.m * PARAMS.g * PARAMS.l)
    assert pole_energy(2 * math.pi, 1.0) == pytest.approx(pole_energy(0.0, 1.0))


def test_the_pump_raises_the_energy_from_hanging():
    c = pump_only()
    a = run(c, HANGING, duration=1.0)
    E = a["energy"]
    assert E[0] == pytest.approx(-9.81)
    assert np.all(a["mode"][:10] == "pump") and np.all(a["controller"][:10] == PUMP)
    assert E[25] > E[0] + 5.0  # half a second in, more than half of the 9.81 J is in
    assert np.max(np.abs(a["u"])) <= PARAMS.u_max


def test_from_hanging_the_pump_hands_over_and_the_bank_catches_the_pole():
    c = pump_only()
    a = run(c, HANGING, duration=6.0)
    modes = list(dict.fromkeys(a["mode"].tolist()))
    assert modes == ["pump", "catch"]  # one hand-over, never back
    k = int(np.argmax(a["mode"] == "catch"))
    assert a["funnel"][k] <= c.settings.catch_level < a["funnel"][k - 1]
    assert a["controller"][k] >= 2  # the GSMPC's MPC i is 2 + i
    st = settled_at(a)
    assert 1.5 < st < 4.0  # measured 3.06 s (ODE and MuJoCo)
    assert np.max(np.abs(a["x"])) < 2.0  # the cart term keeps it near x_d (measured 1.34 m)


def test_the_lqr_catches_too():
    a = run(pump_only(catcher="lqr"), HANGING, duration=6.0)
    assert settled_at(a) < 4.5 and set(a["mode"].tolist()) == {"pump", "catch"}


@pytest.mark.parametrize("X0", [(0.0, 0.0, 0.4, -5.0), (0.0, 0.0, 1.6, 5.0), (0.0, 0.0, -2.7, 5.0)])
def test_from_falling_and_spinning_starts_the_cart_stays_within_3m(X0):
    a = run(pump_only(), X0, duration=8.0)
    m = case_metrics(a, 0.0)
    assert m["settle_time"] < 6.0 and m["max_x_err"] <= 3.0


def test_a_state_in_the_funnel_is_the_catchers_from_the_first_step():
    sw, gs = pump_only(), Controller(ControllerConfig(kind="gsmpc"))
    X0 = (0.0, 0.0, 0.2, 0.0)
    a, b = run(sw, X0, x_d=1.0, duration=3.0), run(gs, X0, x_d=1.0, duration=3.0)
    assert np.all(a["mode"] == "catch")
    assert np.array_equal(a["u"], b["u"]) and np.array_equal(a["controller"] - 2, b["controller"])


def test_release_to_the_pump_when_the_pole_leaves_the_funnel():
    c = pump_only()
    c.reset()
    assert c.step(np.zeros(4), 0.0).diagnostics["mode"] == "catch"
    d = c.step(np.array([0.0, 0.0, 1.7, 0.0]), 0.0)  # past release_angle (90 deg)
    assert d.diagnostics["mode"] == "pump" and d.event.startswith("catch -> pump")
    d = c.step(np.array([0.0, 0.0, 0.05, 0.0]), 0.0)
    assert d.diagnostics["mode"] == "catch" and "pump -> catch" in d.event
    # hysteresis: between catch_level and release_level the mode stays what it was
    s = c.settings
    X = np.array([0.0, 0.0, 0.6, 0.0])
    V = c.funnel(0.0, 0.6, 0.0)
    assert s.catch_level < V < s.release_level
    assert c.step(X, 0.0).diagnostics["mode"] == "catch"
    c.reset()
    assert c.step(X, 0.0).diagnostics["mode"] == "pump"


def test_theta_plus_2pi_is_the_same_pole():
    """theta0 = pi and -pi are the same hanging pole: the same cart motion, the angle 2 pi apart;
    a start 2 pi further on is the same again; and the mirror image of a start is mirrored."""
    a, b = run(pump_only(), HANGING, duration=4.0), run(pump_only(), (0.0, 0.0, -math.pi, 0.0), duration=4.0)
    assert np.allclose(a["x"], b["x"], atol=1e-6) and np.allclose(a["u"], b["u"], atol=1e-4)
    assert np.allclose(wrap_angles(a["theta"] - b["theta"]), 0.0, atol=1e-6)
    assert settled_at(a) == settled_at(b)
    X0 = (0.0, 0.0, 2.5, 1.0)
    c = run(pump_only(), X0, duration=4.0)
    d = run(pump_only(), (0.0, 0.0, 2.5 + 2 * math.pi, 1.0), duration=4.0)
    assert np.allclose(c["x"], d["x"], atol=1e-6) and settled_at(c) == settled_at(d)
    m = run(pump_only(), (0.0, 0.0, -2.5, -1.0), duration=4.0)  # the mirror image
    assert np.allclose(m["x"], -c["x"], atol=1e-6) and np.allclose(m["u"], -c["u"], atol=1e-4)
    assert np.allclose(m["theta"], -c["theta"], atol=1e-6)


def test_the_caught_pole_after_a_turn_counts_as_upright():
    """The metrics take theta as a position: a pole caught at 2 pi is in the band."""
    t = np.arange(5) * 0.02
    tr = {"t": t, "x": np.zeros(5), "x_dot": np.zeros(5), "theta": np.full(5, 2 * math.pi), "u": np.zeros(5),
          "controller": np.zeros(5, int)}
    m = case_metrics(tr, 0.0)
    assert m["settle_time"] == 0.0 and m["final_theta"] == pytest.approx(0.0) and not m["fell"]
    assert m["peak_theta"] == pytest.approx(2 * math.pi)  # how far it turned: continuous


def test_allow_fall_and_cart_bound_judge_a_case():
    m = {"fell": True, "peak_theta": math.pi, "peak_u": 50.0, "duration": 10.0, "settle_time": 3.0, "recovery": [],
         "final_x_err": 0.0, "final_theta": 0.0, "final_x_dot": 0.0, "max_x_err": 3.5}
    assert any(f.startswith("fell") for f in check_case(m, "A", False, 8.0, min_duration=10.0))
    assert check_case(m, "A", False, 8.0, min_duration=10.0, allow_fall=True) == []
    fails = check_case(m, "A", False, 8.0, min_duration=10.0, allow_fall=True, cart_bound=3.0)
    assert fails == ["the cart went 3.50 m from x_d (> 3 m)"]


# -- scenarios --------------------------------------------------------------------------------------

def test_a_scenario_may_start_at_any_angle_and_the_run_is_not_stopped_at_a_fall():
    sc = Scenario("hang", 0.0, duration=4.0, cases=("A",), initial=(0.0, 0.0, math.pi, 0.0), allow_fall=True,
                  cart_bound=3.0)
    res = run_case(sc, "A", OdePlant(), pump_only(), stop_on_fall=True)
    assert res.metrics["duration"] == pytest.approx(4.0) and res.metrics["fell"]
    assert res.passed, res.failures
    assert "falls allowed" in sc.description and "cart within 3 m of x_d" in sc.description
    # without allow_fall the same start is judged fallen and, asked to, stopped at once
    res = run_case(Scenario("hang", 0.0, duration=4.0, cases=("A",), initial=(0.0, 0.0, math.pi, 0.0)), "A",
                   OdePlant(), pump_only(), stop_on_fall=True)
    assert len(res.trace["t"]) == 1 and not res.passed


@pytest.mark.parametrize("text, needle", [
    ("theta = nan", "initial.theta must be finite"), ("theta = inf", "initial.theta must be finite"),
    ("theta = 1e5", "initial.theta must be finite, |theta| <= 1e4"), ('theta = "pi"', "initial.theta must be a number")])
def test_a_bad_initial_theta_exits_2(tmp_path, capsys, text, needle):
    f = tmp_path / "s.toml"
    f.write_text(f'[[scenario]]\nname = "s"\nx_d = 0.0\n[scenario.initial]\n{text}\n')
    with pytest.raises(SystemExit) as e:
        main(["--scenario-file", str(f), "--plant", "ode", "--out", str(tmp_path / "runs")])
    assert e.value.code == 2
    assert needle in capsys.readouterr().err


@pytest.mark.parametrize("text, needle", [("allow_fall = 1", "allow_fall must be true or false"),
                                          ("cart_bound = 0", "cart_bound must be > 0")])
def test_bad_judging_keys_are_refused(tmp_path, text, needle):
    from gsmpc.study.scenarios import ScenarioFileError

    f = tmp_path / "s.toml"
    f.write_text(f'[[scenario]]\nname = "s"\nx_d = 0.0\n{text}\n')
    with pytest.raises(ScenarioFileError, match=needle):
        load_scenarios(f)


def test_settings_reach_the_controller_from_a_scenario_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[scenario]]\nname = "s"\nx_d = 0.0\n[scenario.controller]\nkind = "swingup"\ncatcher = "lqr"\n'
                 'energy_gain = 3.0\nplan.force_reserve = 5.0\nhorizon = 30\n')
    (sc,) = load_scenarios(f).values()
    cfg = controller_config(sc, RunOptions())
    c = Controller(cfg)
    assert isinstance(c, SwingUp) and c.settings.catcher == "lqr" and c.settings.energy_gain == 3.0
    assert c.settings.plan.force_reserve == 5.0 and cfg.mpc.horizon == 30
    assert type(c.catcher).__name__ == "LQR"
    with pytest.raises(ValueError, match="catcher must be one of 'gsmpc', 'lqr'"):
        SwingUpSettings(catcher="nmpc")
    with pytest.raises(ValueError, match="release_level must be finite and > catch_level"):
        SwingUpSettings(catch_level=10.0, release_level=5.0)


def test_the_shipped_swing_up_scenarios():
    for name, x_d in (("swingup_xd0", 0.0), ("swingup_xd5", 5.0)):
        sc = get_scenario(name)
        assert sc.initial == (0.0, 0.0, math.pi, 0.0) and sc.x_d == x_d and sc.allow_fall


# -- the planned swing-up (CasADi) ------------------------------------------------------------------

@pytest.mark.slow
def test_the_planned_swing_up_settles_near_the_time_optimal_one():
    pytest.importorskip("casadi")
    from gsmpc.control.swingup_plan import time_optimal_swingup

    c = Controller(ControllerConfig(kind="swingup"))
    a = run(c, HANGING, duration=3.0)
    assert a["controller"][0] == PLAN and a["mode"][0] == "plan"
    assert settled_at(a) < 0.7  # measured 0.62 s
    opt = time_optimal_swingup(0.0)
    assert opt.T == pytest.approx(0.570, abs=2e-3)
    assert settled_at(a) <= 2 * opt.T
    b = run(c, HANGING, x_d=-5.0, duration=3.0)  # the plan mirrored
    assert settled_at(b, -5.0) < 1.2
