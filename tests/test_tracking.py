"""The planned-move controller: a short closed loop (default suite), the 24 cases and the
+-10 % plant errors (slow suite)."""

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the tracking controller plans with CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import Controller, ControllerConfig  # noqa: E402
from gsmpc.control.tracking import TRACKER, Tracking, TrackingSettings  # noqa: E402
from gsmpc.model.linearize import zoh_series  # noqa: E402
from gsmpc.control.trajectory import CACHE_ENV  # noqa: E402
from gsmpc.model.dynamics import jacobians  # noqa: E402
from gsmpc.model.linearize import zoh  # noqa: E402
from gsmpc.plant import OdePlant  # noqa: E402
from gsmpc.study.disturbances import TriangularPulse, Zero  # noqa: E402
from gsmpc.study.loop import closed_loop, run_case  # noqa: E402
from gsmpc.study.scenarios import SCENARIOS, get_scenario, load_scenarios  # noqa: E402

DATA = Path(__file__).parent / "data"
#: The study's goals for this controller (issue 9) [rad].
PEAK_THETA_GOAL = math.radians(62.0)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "plans"))
    return tmp_path / "plans"


def test_zoh_series_is_the_zoh():
    A, B = jacobians(np.array([0.0, 8.0, 0.9, 3.0]), np.array([90.0, 0.0, 0.0]))
    for a, b in zip(zoh_series(A, B, 0.02), zoh(A, B, 0.02)):
        assert np.allclose(a, b, rtol=0, atol=1e-13)


def test_tracking_moves_1m_near_the_limit_and_hands_over(cache):
    ctrl = Controller(ControllerConfig(kind="tracking"))
    assert isinstance(ctrl, Tracking)
    res = run_case(get_scenario("pulse_xd1"), "A", OdePlant(), ctrl, duration=4.0)
    tr = res.trace
    names = [f.name for f in ctrl.FIELDS]
    assert names[0] == "controller" and set(names) <= set(tr)
    assert np.all(np.abs(tr["u"]) <= 100.0)
    assert res.metrics["peak_theta"] <= PEAK_THETA_GOAL
    assert res.metrics["settle_time"] <= 0.8  # the 2.16 s of GSMPC is not near the limit
    plan = tr["mode"] == "plan"
    assert plan[0] and not plan[-1] and np.all(tr["controller"][plan] == TRACKER)
    k = int(np.argmin(plan))  # first GSMPC step
    assert np.all(~plan[k:]) and np.all(tr["controller"][k:] >= 1)
    assert any("tracking -> GSMPC (the plan is spent)" in text for _, text in res.events)
    assert abs(tr["u"][k] - tr["u"][k - 1] + tr["u_ff"][k - 1]) < 5.0  # no bump past the feedforward's end
    assert len(list(cache.glob("*.npz"))) == 1  # the plan went to the cache
    again = run_case(get_scenario("pulse_xd1"), "A", OdePlant(), Controller(ControllerConfig(kind="tracking")),
                     duration=1.0)
    assert again.trace["plan_time"][0] < tr["plan_time"][0]  # warm cache: no planning
    assert np.array_equal(again.trace["u"], tr["u"][: len(again.trace["u"])])


def test_decision_keys_are_the_fields(cache):
    ctrl = Controller(ControllerConfig(kind="tracking"))
    X = np.zeros(4)
    for x_d in (0.5, 0.5):
        d = ctrl.step(X, x_d)
        assert list(d.diagnostics) == [f.name for f in ctrl.FIELDS]


def test_not_at_rest_goes_straight_to_gsmpc(cache):
    ctrl = Controller(ControllerConfig(kind="tracking"))
    tr = closed_loop(OdePlant(), ctrl, 0.0, Zero(), Zero(), 3.0, X0=(0.0, 0.0, math.radians(5.0), 0.0)).arrays()
    assert np.all(tr["mode"] == "gsmpc") and np.all(tr["controller"] >= 1)
    assert abs(tr["theta"][-1]) < math.radians(0.5)
    assert not list(cache.glob("*.npz"))


def _shoved(ctrl, peak):
    """The 1 m move with a shove of ``peak`` [N] on the cart (f_M, along -x) over 0.1-0.3 s."""
    events = []
    hit = TriangularPulse(0.1, 0.2, 0.3, peak)
    tr = closed_loop(OdePlant(), ctrl, 1.0, Zero(), hit, 6.0, on_event=lambda t, e: events.append(e)).arrays()
    late = tr["t"] >= 5.0
    assert np.abs(tr["x"][late] - 1.0).max() < 0.02 and np.abs(tr["theta"][late]).max() < math.radians(1.0)
    assert np.abs(tr["theta"]).max() < PEAK_THETA_GOAL
    return tr, events


def test_the_tracker_absorbs_a_shove_during_the_move(cache):
    tr, events = _shoved(Controller(ControllerConfig(kind="tracking")), 60.0)
    assert np.abs(tr["theta"] - tr["theta_ref"])[tr["mode"] == "plan"].max() > math.radians(20.0)  # a real hit
    assert any("the plan is spent" in e for e in events)


def test_leaving_the_plan_hands_over_to_gsmpc(cache):
    ctrl = Tracking(ControllerConfig(kind="tracking"), settings=TrackingSettings(max_theta_error=math.radians(25.0)))
    tr, events = _shoved(ctrl, 40.0)
    plan = tr["mode"] == "plan"
    k = int(np.argmin(plan))
    assert 0 < k < 31 and np.all(~plan[k:])  # left before the plan's 31 steps were spent
    assert any("the state left the plan" in e for e in events)
    assert abs(tr["u"][k] - tr["u"][k - 1]) < 50.0  # GSMPC starts from the applied input


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_tracking_passes_the_24_cases(name, cache):
    from gsmpc.plant import MujocoPlant

    sc = SCENARIOS[name]
    ctrl = Controller(ControllerConfig(kind="tracking"))
    goal = {1.0: 0.8, 20.0: 3.0, 40.0: 5.2}[sc.x_d]
    for case in "ABCD":
        r = run_case(sc, case, MujocoPlant(), ctrl)
        assert r.passed, (name, case, r.failures)
        assert r.metrics["peak_u"] <= 100.0 and r.metrics["peak_theta"] <= PEAK_THETA_GOAL
        if case == "A":
            assert r.metrics["settle_time"] <= goal, (name, r.metrics["settle_time"])


@pytest.mark.slow
@pytest.mark.parametrize("name", list(load_scenarios(DATA / "tracking_robust.toml")))
def test_tracking_survives_10_percent_plant_errors(name, cache):
    from gsmpc.plant import MujocoPlant

    sc = load_scenarios(DATA / "tracking_robust.toml")[name]
    r = run_case(sc, "D", MujocoPlant(sc.plant_params), Controller(ControllerConfig(kind="tracking")))
    assert r.passed, (name, r.failures)
    assert r.metrics["peak_theta"] <= PEAK_THETA_GOAL


def test_tracking_hands_the_estimated_push_to_gsmpc_and_rests_on_target(cache):
    """A constant cart push after the move: with the Kalman filter's d the tracker's GSMPC rests
    on target; without it (the exact state, no estimate) it rests off target, as GSMPC does."""
    from gsmpc.control.estimator import make_estimator
    from gsmpc.plant.sensors import SensorSettings
    from gsmpc.study.disturbances import Step

    ctrl = Controller(ControllerConfig(kind="tracking"))
    assert ctrl.USES_DISTURBANCE
    push = Step(3.0, 2.0, "f_M")
    est = make_estimator("kalman", SensorSettings(), ctrl.Ts)
    free = closed_loop(OdePlant(), ctrl, 1.0, Zero("f_m"), push, 10.0, estimator=est).arrays()
    exact = closed_loop(OdePlant(), ctrl, 1.0, Zero("f_m"), push, 10.0).arrays()
    assert free["mode"][-1] == "gsmpc"
    assert abs(free["x"][-1] - 1.0) < 1e-3 and abs(free["theta"][-1]) < math.radians(0.05)
    assert abs(exact["x"][-1] - 1.0) > 0.05


@pytest.mark.slow
@pytest.mark.parametrize("case", ["A", "D"])
def test_tracking_with_encoders_and_its_ekf_passes_the_20m_move_on_mujoco(case, cache):
    from gsmpc.control.estimator import make_estimator
    from gsmpc.plant import MujocoPlant
    from gsmpc.study.scenarios import all_shipped

    sc = all_shipped()["pulse_xd20_encoders"]
    ctrl = Controller(ControllerConfig(kind="tracking"))
    est = make_estimator(ctrl.ESTIMATOR, sc.sensor, ctrl.Ts)
    res = run_case(sc, case, MujocoPlant(), ctrl, estimator=est)
    assert res.passed, res.failures


def test_settings_defaults_are_the_documented_ones():
    """TrackingSettings' values, pinned to its docstring's reasons: heavy weights on position and
    angle, light on the rates; r as the LQR baseline's; hand-over at 1 m or 60 deg off the plan;
    a new plan only from rest (|x_dot| < 0.05 m/s, |theta| < 1 deg)."""
    from gsmpc.control.lqr import LQR_R
    from gsmpc.control.tracking import TRACKING_FIELDS
    from gsmpc.control.trajectory import PlanSettings

    s = TrackingSettings()
    assert s.q == (100.0, 1.0, 100.0, 1.0)
    assert s.r == LQR_R == 1e-3
    assert s.max_x_error == 1.0 and s.max_theta_error == pytest.approx(math.radians(60.0), rel=1e-15)
    assert s.rest_speed == 0.05 and s.rest_theta == pytest.approx(math.radians(1.0), rel=1e-15)
    assert s.plan == PlanSettings()
    assert TRACKER == 0  # the plan tracker is controller 0; GSMPC's MPC i is 1 + i
    assert [f.name for f in TRACKING_FIELDS if f.wall_clock] == ["solve_time", "plan_time"]  # wall clock only
