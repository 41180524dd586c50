"""The planned-move controller: a short closed loop (default suite), the 24 cases and the
+-10 % plant errors (slow suite)."""

import math
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the tracking controller plans with CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import Controller, ControllerConfig  # noqa: E402
from gsmpc.control.tracking import TRACKER, Tracking, TrackingSettings  # noqa: E402
from gsmpc.control.trajectory import CACHE_ENV  # noqa: E402
from gsmpc.model.dynamics import jacobians  # noqa: E402
from gsmpc.model.linearize import zoh  # noqa: E402
from gsmpc.plant import OdePlant  # noqa: E402
from gsmpc.study.disturbances import TriangularPulse, Zero  # noqa: E402
from gsmpc.study.loop import closed_loop, run_case  # noqa: E402
from gsmpc.study.scenarios import SCENARIOS, get_scenario, load_scenarios  # noqa: E402


DATA = Path(__file__).resolve().parents[1] / "data"
#: The study's goal for this controller's peak pole angle [rad].
PEAK_THETA_GOAL = math.radians(62.0)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "plans"))
    return tmp_path / "plans"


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
    assert s.planning == "inline" and s.plan_latency is None  # the study's runs do not depend on the machine
    assert TRACKER == 0  # the plan tracker is controller 0; GSMPC's MPC i is 1 + i
    assert [f.name for f in TRACKING_FIELDS if f.wall_clock] == ["solve_time", "plan_time"]  # wall clock only


# --- the controller's step, reset, diagnostics and caching, step by step (no closed loop) ---

@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """One plan cache for the tests below: the 1 m move is planned once."""
    from gsmpc.control.trajectory import PlanCache

    return PlanCache(tmp_path_factory.mktemp("plans"))


def _ctrl(plans, **settings):
    return Tracking(ControllerConfig(kind="tracking"), settings=TrackingSettings(**settings), cache=plans)


def _gsmpc_twin(u_prev=0.0):
    from gsmpc.control.gsmpc import GSMPC

    g = GSMPC(ControllerConfig(kind="tracking"))
    g.u_prev = u_prev
    return g


PLAN_KEYS = {"controller", "mode", "plan_step", "x_target", "theta_ref", "u_ff", "theta_i", "qp_status",
             "solve_time", "qp_iter", "fallback", "plan_time"}


def test_plan_mode_applies_the_tv_lqr_law_and_reports_the_plan(plans):
    """u = u_ff_k - K_k (X - X_ref_k), the plan's references in the diagnostics, from an offset start."""
    ctrl = _ctrl(plans)
    g = ctrl.gains_for(1.0)
    x0 = 0.5
    err = np.array([0.01, -0.02, 0.003, 0.01])
    for k in range(4):
        X = g.plan.X[k] + np.array([x0, 0, 0, 0]) + err * k  # at rest at x0 for k = 0
        t0 = time.perf_counter()
        dec = ctrl.step(X, x0 + 1.0)  # the same 1 m move from x = 0.5
        wall = time.perf_counter() - t0
        e = err * k
        u = float(g.plan.u[k]) - float(g.K[k] @ e)
        assert dec.u == pytest.approx(u, abs=1e-9) and ctrl.u_prev == dec.u
        dg = dec.diagnostics
        assert dg["controller"] == TRACKER and dg["mode"] == "plan" and dg["plan_step"] == k
        assert dg["x_target"] == pytest.approx(x0 + g.plan.X[k][0], abs=1e-12)
        assert dg["theta_ref"] == float(g.plan.X[k][2]) and dg["u_ff"] == float(g.plan.u[k])
        assert math.isnan(dg["theta_i"]) and dg["qp_status"] == "plan" and dg["qp_iter"] == 0
        assert dg["fallback"] is False and 0.0 < dg["solve_time"] <= wall and dg["plan_time"] <= wall
        assert (dg["plan_time"] > 0.0) == (k == 0)  # planning (a memory or disk lookup) only at the new target
        assert dec.event is None
    assert len(ctrl.plan_times) == 1


def test_plan_mode_clips_to_the_force_limit(plans):
    ctrl = _ctrl(plans)
    g = ctrl.gains_for(1.0)
    big = np.array([0.0, 0.0, 0.5, 0.0])  # 29 deg off the plan, inside the 60 deg hand-over
    assert ctrl.step(np.zeros(4), 1.0).diagnostics["mode"] == "plan"
    dec = ctrl.step(g.plan.X[1] + big, 1.0)
    assert dec.diagnostics["mode"] == "plan"
    raw = float(g.plan.u[1]) - float(g.K[1] @ big)
    assert raw < -ctrl.u_max and dec.u == -ctrl.u_max
    ctrl.reset()
    ctrl.step(np.zeros(4), 1.0)
    dec = ctrl.step(g.plan.X[1] - 1.6 * big, 1.0)  # 46 deg the other way
    raw = float(g.plan.u[1]) + 1.6 * float(g.K[1] @ big)
    assert raw > ctrl.u_max and dec.u == ctrl.u_max


@pytest.mark.parametrize("which", [0, 2])
def test_hand_over_at_the_error_threshold_and_beyond(plans, which):
    """|e| equal to max_x_error (max_theta_error) keeps the plan; just beyond it (either sign) hands over
    to GSMPC, bumpless from the last applied input, with the event naming the step."""
    g = _ctrl(plans).gains_for(1.0)
    Xr = g.plan.X[1]
    off = 0.3
    thr = float((Xr[which] + off) - Xr[which])  # the error exactly as step computes it
    name = "max_x_error" if which == 0 else "max_theta_error"
    for sign in (1.0, -1.0):
        ctrl = _ctrl(plans, **{name: thr})
        ctrl.step(np.zeros(4), 1.0)
        X = Xr.copy()
        X[which] = Xr[which] + off
        dec = ctrl.step(X, 1.0)
        assert dec.diagnostics["mode"] == "plan" and dec.diagnostics["plan_step"] == 1
        ctrl = _ctrl(plans, **{name: thr})
        u0 = ctrl.step(np.zeros(4), 1.0).u
        X = Xr.copy()
        X[which] = Xr[which] + sign * off * 1.01
        dec = ctrl.step(X, 1.0)
        assert dec.diagnostics["mode"] == "gsmpc" and dec.event == "tracking -> GSMPC (the state left the plan at step 1)"
        twin = _gsmpc_twin(u0).step(X, 1.0)
        assert dec.u == pytest.approx(twin.u, abs=1e-9)
        assert ctrl.u_prev == dec.u
        nxt = ctrl.step(X, 1.0)  # GSMPC keeps the move; no second hand-over
        assert nxt.diagnostics["mode"] == "gsmpc" and nxt.event is None


def test_spent_plan_hands_over_from_the_last_feedback_part(plans):
    ctrl = _ctrl(plans)
    g = ctrl.gains_for(1.0)
    n = g.plan.n
    for k in range(n):
        X = g.plan.X[k] + (np.array([0.002, 0.0, 0.001, 0.0]) if k == n - 1 else 0.0)
        last = ctrl.step(X, 1.0)
        assert last.diagnostics["plan_step"] == k
    u_fb = last.u - last.diagnostics["u_ff"]
    assert abs(u_fb) > 0.01
    X = g.plan.X[n]
    dec = ctrl.step(X, 1.0)
    assert dec.event == "tracking -> GSMPC (the plan is spent)"
    assert dec.u == pytest.approx(_gsmpc_twin(u_fb).step(X, 1.0).u, abs=1e-9)
    assert dec.u != pytest.approx(_gsmpc_twin(last.u).step(X, 1.0).u, abs=1e-6)


def test_gsmpc_mode_reports_gsmpc_and_passes_d(plans):
    ctrl = _ctrl(plans)
    X = np.array([0.0, 0.0, math.radians(3.0), 0.0])  # not at rest: no plan
    d = np.array([1.5, -2.0])
    twin = _gsmpc_twin()
    for i in range(3):
        t0 = time.perf_counter()
        dec = ctrl.step(X, 1.0, d)
        wall = time.perf_counter() - t0
        ref = twin.step(X, 1.0, d)
        assert dec.u == ref.u and ctrl.u_prev == dec.u
        dg, rg = dec.diagnostics, ref.diagnostics
        assert set(dg) == PLAN_KEYS
        assert dg["controller"] == 1 + rg["controller"] and dg["mode"] == "gsmpc" and dg["plan_step"] == -1
        assert dg["x_target"] == rg["x_target"] and dg["theta_i"] == rg["theta_i"]
        assert dg["qp_status"] == rg["qp_status"] and dg["qp_iter"] == rg["qp_iter"]
        assert dg["fallback"] == rg["fallback"] and dg["theta_ref"] == 0.0 and dg["u_ff"] == 0.0
        assert dg["plan_time"] == 0.0 and 0.0 < dg["solve_time"] <= wall and dec.event == ref.event
    assert ctrl.plan_times == []
    assert _ctrl(plans).step(X, 1.0).u != pytest.approx(_ctrl(plans).step(X, 1.0, d).u, abs=1e-6)  # d is used


@pytest.mark.parametrize("index, limit", [(1, "rest_speed"), (2, "rest_theta")])
def test_rest_gates_a_new_plan(plans, index, limit):
    """A new plan only when |x_dot| <= rest_speed and |theta| <= rest_theta (either sign); else GSMPC."""
    s = TrackingSettings()
    v = getattr(s, limit)
    for value, planned in ((v, True), (-v, True), (v * 1.01, False), (-v * 1.01, False)):
        ctrl = _ctrl(plans)
        X = np.zeros(4)
        X[index] = value
        dec = ctrl.step(X, 1.0)
        assert (dec.diagnostics["mode"] == "plan") == planned, (limit, value)
    ctrl = _ctrl(plans, **{limit: 2 * v})
    X = np.zeros(4)
    X[index] = 1.5 * v
    assert ctrl.step(X, 1.0).diagnostics["mode"] == "plan"


def test_a_new_target_is_planned_from_the_current_position(plans):
    ctrl = _ctrl(plans)
    g = ctrl.gains_for(1.0)
    ctrl.step(np.zeros(4), 1.0)
    ctrl.step(g.plan.X[1], 1.0)
    X = np.array([0.25, 0.0, 0.0, 0.0])
    dec = ctrl.step(X, 1.25)  # a new target, 1 m from the current x: the same plan from its start
    assert dec.diagnostics["plan_step"] == 0 and dec.diagnostics["x_target"] == pytest.approx(0.25 + g.plan.X[0][0])
    assert dec.diagnostics["plan_time"] > 0.0
    assert dec.u == pytest.approx(float(g.plan.u[0]) - float(g.K[0] @ (X - g.plan.X[0] - [0.25, 0, 0, 0])))
    moving = ctrl.step(np.array([0.25, 1.0, 0.0, 0.0]), 2.25)  # a new target while moving: GSMPC, the plan dropped
    assert moving.diagnostics["mode"] == "gsmpc" and moving.event is None
    assert ctrl.step(np.zeros(4), 2.25).diagnostics["mode"] == "gsmpc"  # the same target is not replanned


def test_reset_forgets_the_target_plan_and_step(plans):
    ctrl = _ctrl(plans)
    g = ctrl.gains_for(1.0)
    X = np.array([0.0, 0.0, math.radians(3.0), 0.0])
    ctrl.step(X, 1.0)  # GSMPC (not at rest) with a nonzero input
    ctrl.step(np.zeros(4), 2.0)
    ctrl.reset()
    assert ctrl.u_prev == 0.0 and ctrl.gsmpc.u_prev == 0.0
    dec = ctrl.step(np.zeros(4), 1.0)
    assert dec.diagnostics["mode"] == "plan" and dec.diagnostics["plan_step"] == 0
    assert dec.diagnostics["x_target"] == pytest.approx(g.plan.X[0][0], abs=1e-12)
    ctrl.step(g.plan.X[1], 1.0)
    ctrl.reset()
    dec = ctrl.step(np.zeros(4), 1.0)  # the same target again after reset: planned anew, from step 0
    assert dec.diagnostics["plan_step"] == 0 and dec.diagnostics["plan_time"] > 0.0
    ctrl.reset()
    dec = ctrl.step(np.array([0.0, 0.0, math.radians(3.0), 0.0]), 1.0)  # no plan after reset while moving
    assert dec.diagnostics["mode"] == "gsmpc" and dec.event is None
    assert dec.u == _gsmpc_twin().step(np.array([0.0, 0.0, math.radians(3.0), 0.0]), 1.0).u


def test_gains_for_caches_per_distance_in_memory_then_on_disk(tmp_path):
    from gsmpc.control.tracking import tracking_gains
    from gsmpc.control.trajectory import PlanCache

    ctrl = Tracking(ControllerConfig(kind="tracking"), cache=PlanCache(tmp_path))
    t0 = time.perf_counter()
    g = ctrl.gains_for(1.0)
    elapsed = time.perf_counter() - t0
    assert ctrl.gains_for(1.0) is g and len(ctrl.plan_times) == 1
    dist, wall, disk = ctrl.plan_times[0]
    assert dist == 1.0 and 0.0 < wall <= elapsed and disk is False
    assert g.plan.distance == pytest.approx(1.0) and g.plan.Ts == ctrl.Ts
    assert np.array_equal(g.K, tracking_gains(g.plan, ctrl.settings, ctrl.params).K)
    other = Tracking(ControllerConfig(kind="tracking"), cache=PlanCache(tmp_path))
    h = other.gains_for(1.0)
    assert other.plan_times[0][0] == 1.0 and other.plan_times[0][2] is True and other.plan_times[0][1] > 0.0
    assert np.array_equal(h.K, g.K)


def test_settings_take_the_controllers_sample_time_and_info(plans):
    from gsmpc.control.mpc import MPCSettings
    from gsmpc.control.trajectory import PlanSettings

    cfg = ControllerConfig(kind="tracking", mpc=MPCSettings(Ts=0.04, u_max=80.0))
    s = TrackingSettings(plan=PlanSettings(Ts=0.01, force_reserve=12.0), q=(10.0, 2.0, 30.0, 4.0), r=0.01,
                         max_x_error=0.5, max_theta_error=0.7, rest_speed=0.1, rest_theta=0.02)
    ctrl = Tracking(cfg, settings=s, cache=plans)
    assert ctrl.Ts == 0.04 and ctrl.u_max == 80.0 and ctrl.cache is plans
    assert ctrl.config.mpc is cfg.mpc and ctrl.config.settings == ctrl.settings  # what runs is what is recorded
    assert ctrl.settings.plan == PlanSettings(Ts=0.04, force_reserve=12.0)
    assert ctrl.settings == TrackingSettings(**{**s.__dict__, "plan": PlanSettings(Ts=0.04, force_reserve=12.0)})
    same = TrackingSettings(plan=PlanSettings(Ts=0.04))
    assert Tracking(cfg, settings=same, cache=plans).settings.plan is same.plan
    info = ctrl.info()
    assert info == {"operating_angles": ctrl.gsmpc.info()["operating_angles"], "tracker_index": TRACKER,
                    "force_reserve": 12.0, "theta_limit": PlanSettings().theta_limit, "q": [10.0, 2.0, 30.0, 4.0],
                    "r": 0.01, "max_x_error": 0.5, "max_theta_error": 0.7}
    assert len(info["operating_angles"]) == 7
    assert isinstance(Controller(cfg), Tracking) and Controller(cfg).settings == TrackingSettings(
        plan=PlanSettings(Ts=0.04))


def _tv_lqr(plan, s, p):
    """The TV-LQR of tracking_gains' docstring, written out with the exact ZOH (the reference)."""
    from gsmpc.control.mpc import dlqr

    Q, R = np.diag(s.q), np.array([[s.r]])
    A, B = jacobians(np.zeros(4), np.zeros(3), p)
    _, P = dlqr(*zoh(A, B[:, :1], plan.Ts), Q, R)
    K = np.zeros((plan.n, 4))
    for k in reversed(range(plan.n)):
        A, B = jacobians(plan.X[k], np.array([plan.u[k], 0.0, 0.0]), p)
        Ad, Bd = zoh(A, B[:, :1], plan.Ts)
        K[k] = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)[0]
        P = Q + Ad.T @ P @ (Ad - Bd @ K[k:k + 1])
    return K


def test_gains_are_the_tv_lqr_of_the_controllers_params_and_weights(plans):
    """A heavier cart and other weights: the plan is the one of these params, the gains the TV-LQR of
    these params and weights along it, and GSMPC's bank is built for the same params and config."""
    from gsmpc.model.params import PARAMS

    p = PARAMS.replace(M=1.1 * PARAMS.M)
    from gsmpc.control.trajectory import PlanSettings

    s = TrackingSettings(plan=PlanSettings(force_reserve=12.0), q=(50.0, 2.0, 200.0, 0.5), r=2e-3)
    ctrl = Tracking(ControllerConfig(kind="tracking"), p, settings=s, cache=plans)
    assert ctrl.params is p and ctrl.gsmpc.params is p and ctrl.gsmpc.config is ctrl.config
    g = ctrl.gains_for(1.0)
    assert g.plan.key == plans.get(1.0, p, s.plan).key != plans.get(1.0, p).key != plans.get(1.0).key
    assert np.allclose(g.K, _tv_lqr(g.plan, s, p), rtol=1e-8, atol=1e-8)
    assert not np.allclose(g.K, _tv_lqr(g.plan, TrackingSettings(), p), rtol=1e-3)
    assert not np.allclose(g.K, _tv_lqr(g.plan, s, PARAMS), rtol=1e-3)


def test_a_zero_move_hands_over_at_once_from_rest_and_reset_forgets_the_feedback(plans):
    """A step target at the current x: the plan has no steps, so GSMPC takes over at once, bumpless
    from the tracker's feedback part, which is 0 at the start and again after reset."""
    ctrl = _ctrl(plans)
    g = ctrl.gains_for(1.0)
    ctrl.step(np.zeros(4), 1.0)
    ctrl.step(g.plan.X[1] + np.array([0.01, 0.0, 0.01, 0.0]), 1.0)  # a tracked step with feedback
    ctrl.reset()
    X = np.array([0.3, 0.0, 0.0, 0.0])
    dec = ctrl.step(X, 0.3)
    assert dec.event == "tracking -> GSMPC (the plan is spent)" and dec.diagnostics["mode"] == "gsmpc"
    assert dec.u == _gsmpc_twin(0.0).step(X, 0.3).u


def test_the_move_distance_is_rounded_to_a_nanometre(plans):
    """x_d - x is rounded to 1e-9 m: float noise in x at rest reuses the plan, a real 0.5 m stays 0.5 m."""
    ctrl = _ctrl(plans)
    ctrl.step(np.zeros(4), 0.5)
    ctrl.reset()
    ctrl.step(np.array([-3e-10, 0.0, 0.0, 0.0]), 0.5)  # 0.5000000003 m: the same 0.5 m plan
    assert [d for d, _, _ in ctrl.plan_times] == [0.5]
    assert ctrl.gains_for(0.5).plan.distance == pytest.approx(0.5)


# --- a cold plan beside the loop ---

def test_a_cold_plan_beside_the_loop_holds_the_start_and_tracks_it_when_ready(tmp_path):
    """planning = "background" with a fixed latency: GSMPC holds the cart at the start for
    latency / Ts periods, taking no planning time in its steps; then the plan is tracked from
    that start, and the move is the inline one's, 0.3 s later. A plan on disk is used at once."""
    from gsmpc.control.trajectory import PlanCache

    sc = get_scenario("pulse_xd1")
    inline = run_case(sc, "A", OdePlant(), Tracking(ControllerConfig(kind="tracking"), cache=PlanCache(tmp_path / "a")),
                      duration=3.0)
    bg = Tracking(ControllerConfig(kind="tracking"), settings=TrackingSettings(planning="background", plan_latency=0.3),
                  cache=PlanCache(tmp_path / "b"))
    res = run_case(sc, "A", OdePlant(), bg, duration=3.0)
    tr = res.trace
    wait = tr["mode"] == "wait"
    assert np.array_equal(np.flatnonzero(wait), np.arange(15))  # 0.3 s / 0.02 s
    assert np.all(tr["x_target"][wait] == 0.0) and np.all(np.abs(tr["x"][wait]) < 1e-9)  # held where it was
    assert tr["mode"][15] == "plan" and tr["plan_step"][15] == 0
    texts = [text for _, text in res.events]
    assert "planning the 1 m move beside the loop" in texts[0]
    (ready,) = [text for text in texts if text.startswith("plan ready after 0.30 s")]
    wall = float(ready.rsplit(" in ", 1)[1].split()[0])
    assert np.all(tr["plan_time"][1:15] == 0.0)  # the steps that hold plan nothing ...
    # ... the step the plan is due stalls for what is left of it: its wall time less the loop's
    # own (15 fast steps, well under a second; the simulated 0.3 s are not wall time)
    assert max(0.0, wall - 1.0) <= tr["plan_time"][15] <= wall + 0.01
    assert np.all(tr["plan_time"][16:] == 0.0)
    assert res.metrics["settle_time"] == pytest.approx(inline.metrics["settle_time"] + 0.3, abs=0.021)
    np.testing.assert_allclose(tr["u"][15:60], inline.trace["u"][:45], atol=1e-6)  # the same move, delayed
    again = run_case(sc, "A", OdePlant(), bg, duration=0.5)  # the plan is on disk now: no wait
    assert again.trace["mode"][0] == "plan"


def test_a_cold_plan_in_real_time_is_ready_after_its_own_wall_time(tmp_path):
    from gsmpc.control.trajectory import PlanCache

    ctrl = Tracking(ControllerConfig(kind="tracking"), settings=TrackingSettings(planning="background"),
                    cache=PlanCache(tmp_path))
    res = run_case(get_scenario("pulse_xd1"), "A", OdePlant(), ctrl, duration=3.0)
    tr = res.trace
    first = int(np.argmax(tr["mode"] == "plan"))
    (ready,) = [text for _, text in res.events if text.startswith("plan ready")]
    wall = float(ready.rsplit(" in ", 1)[1].split()[0])
    assert first > 0 and np.all(tr["mode"][:first] == "wait")
    # the steps that waited planned nothing: keeping the simulated clock at the wall clock's pace
    # is the simulation's, not planning time (how long a step took is the bench's: --only planning)
    assert np.all(tr["plan_time"][1:first] == 0.0)
    assert (first - 1) * 0.02 < wall + 0.01 and wall <= first * 0.02 + 0.01  # the first period past it
    assert res.metrics["settle_time"] == pytest.approx(first * 0.02 + 0.7, abs=0.1)  # the move, once planned


def test_planning_settings_are_checked():
    with pytest.raises(ValueError, match="planning must be one of 'inline', 'background', got 'later'"):
        TrackingSettings(planning="later")
    with pytest.raises(ValueError, match="plan_latency must be None"):
        TrackingSettings(plan_latency=-1.0)
