"""The estimators (Kalman filter on the scheduled models, EKF on eq. 14) and offset-free MPC."""

import math

import numpy as np
import pytest
import scipy.linalg as sla

from gsmpc.control import Controller
from gsmpc.control.estimator import (ESTIMATORS, EstimatorSettings, ExactState, ScheduledKalman, augmented,
                                     make_estimator, steady_state_gain)
from gsmpc.control.mpc import DISTURBANCE_COLUMNS, LinearMPC, MPCSettings, dlqr
from gsmpc.model.linearize import linearize
from gsmpc.model.params import PARAMS
from gsmpc.plant.ode import OdePlant
from gsmpc.plant.sensors import ENCODERS, Sensor, SensorSettings
from gsmpc.study.disturbances import Step, Zero
from gsmpc.study.loop import closed_loop

TS = 0.02
ENC = SensorSettings(measure=ENCODERS)


def test_steady_state_covariance_is_the_riccati_solution():
    """Iterating the filter's covariance recursion from P0 = I ends at solve_discrete_are's P."""
    kf = ScheduledKalman(ENC, TS, angles=[0.0, math.pi / 6])
    for (Aa, _, _), Q, (L, P) in zip(kf.models, kf.Qs, kf.gains):
        C, R = kf.C, kf.R
        Pk = np.eye(6)
        for _ in range(20000):
            K = Pk @ C.T @ np.linalg.inv(C @ Pk @ C.T + R)
            Pk = Aa @ (Pk - K @ C @ Pk) @ Aa.T + Q
        dare = sla.solve_discrete_are(Aa.T, C.T, Q, R)
        assert np.allclose(Pk, dare, rtol=1e-6, atol=1e-12 * np.abs(dare).max())
        assert np.allclose(P, dare)
        assert np.allclose(L, Pk @ C.T @ np.linalg.inv(C @ Pk @ C.T + R), rtol=1e-5, atol=1e-9)


def _lqr(Aa, Ba):
    K, _ = dlqr(Aa[:4, :4], Ba[:4], np.eye(4), 1.0)
    return K[0]


def test_estimate_converges_to_the_state_of_the_linear_model():
    """No noise, the filter's own model (theta = 0), wrong start: the error dies out. The
    truth is held up by an LQR on the true state, plus a sine to excite it."""
    kf = ScheduledKalman(ENC, TS, angles=[0.0])
    Aa, Ba, ca = kf.models[0]
    K = _lqr(Aa, Ba)
    z = np.array([0.3, -0.5, 0.05, 0.8, 0.0, 0.0])  # the truth (no disturbance)
    u_last, errs = 0.0, []
    for k in range(1500):
        est = kf.update(z[[0, 2]], u_last)  # the encoders read x and theta exactly
        errs.append(np.abs(est.X - z[:4]).max())
        u_last = float(-K @ z[:4]) + 0.5 * math.sin(0.3 * k)
        z = Aa @ z + Ba * u_last + ca
    assert errs[0] > 0.1  # it did start wrong (velocities unknown)
    assert errs[-1] < 1e-6 and np.abs(est.d).max() < 1e-6


@pytest.mark.parametrize("name, tol, before", [("ekf", 0.01, 1e-3), ("kalman", 0.05, 0.02)])
def test_disturbance_estimate_converges_to_the_true_push_on_the_ode_plant(name, tol, before):
    """Constant pushes on eq. 14's plant, the GSMPC holding the pole: d_hat -> (f_M, f_m). The
    EKF predicts with eq. 14 itself; the scheduled filter's d_hat also holds what its linear
    models miss while the pole leans (``before``: on the way to x_d, no push yet)."""
    plant, ctrl = OdePlant(), Controller()
    est = make_estimator(name, ENC, ctrl.Ts)
    tr = closed_loop(plant, ctrl, 0.5, Step(0.4, 1.0, "f_m"), Step(2.0, 1.0, "f_M"), 12.0,
                     sensor=Sensor(ENC, ctrl.Ts), estimator=est).arrays()
    assert tr["d_cart_hat"][-1] == pytest.approx(2.0, rel=tol)
    assert tr["d_pole_hat"][-1] == pytest.approx(0.4, rel=tol)
    assert abs(tr["d_cart_hat"][40]) < before  # before the push (t = 0.8 s) there is none


def test_offset_free_under_a_constant_push():
    """Today's exact-state GSMPC rests off target under a cart push; with the Kalman filter it
    rests on target (the MPC predicts with d_hat)."""
    plant, ctrl = OdePlant(), Controller()
    push = Step(3.0, 0.5, "f_M")
    exact = closed_loop(plant, ctrl, 0.5, Zero("f_m"), push, 8.0).arrays()
    est = make_estimator("kalman", SensorSettings(), ctrl.Ts)
    free = closed_loop(plant, ctrl, 0.5, Zero("f_m"), push, 8.0, estimator=est).arrays()
    assert abs(exact["x"][-1] - 0.5) > 0.05
    assert abs(free["x"][-1] - 0.5) < 1e-3 and abs(free["theta"][-1]) < math.radians(0.05)
    assert "d_cart_hat" in free and "d_cart_hat" not in exact


def test_pole_push_rests_leaning_at_the_only_equilibrium():
    plant, ctrl = OdePlant(), Controller()
    est = make_estimator("kalman", SensorSettings(), ctrl.Ts)
    tr = closed_loop(plant, ctrl, 0.5, Step(1.0, 0.5, "f_m"), Zero("f_M"), 12.0, estimator=est).arrays()
    assert abs(tr["x"][-1] - 0.5) < 2e-3
    assert tr["theta"][-1] == pytest.approx(-math.atan2(1.0, PARAMS.m * PARAMS.g), abs=math.radians(0.1))


@pytest.mark.slow  # long: in the slow suite, which CI runs too
@pytest.mark.study_run
def test_a_push_scenario_is_passed_offset_free_and_failed_without_the_estimator():
    """push_xd1 judged end to end on the ODE plant (30 s): the Kalman filter's run passes the
    study's criteria, theta measured from the rest angle; the exact-state run fails on x alone."""
    from gsmpc.study.loop import run_case
    from gsmpc.study.scenarios import all_shipped

    sc, plant, ctrl = all_shipped()["push_xd1"], OdePlant(), Controller()
    est = make_estimator("kalman", sc.sensor, ctrl.Ts)
    for case in ("B", "C"):
        free = run_case(sc, case, plant, ctrl, estimator=est)
        assert free.passed, free.failures
        exact = run_case(sc, case, plant, ctrl)
        assert len(exact.failures) == 1 and exact.failures[0].startswith("final |x - x_d| "), exact.failures
    assert free.metrics["rest_theta"] == 0.0  # C: a cart push leaves the pole upright
    b = run_case(sc, "B", plant, ctrl, estimator=est).metrics
    assert b["rest_theta"] == pytest.approx(math.radians(-5.82), abs=math.radians(0.01))


def test_mpc_without_d_and_with_zero_d_is_the_same_qp():
    mpc = LinearMPC(linearize(math.pi / 6, TS), MPCSettings())
    X = np.array([0.1, 0.2, 0.3, -0.1])
    q0, l0, u0, _ = mpc.qp_vectors(X, 1.0, 2.0)
    q1, l1, u1, _ = mpc.qp_vectors(X, 1.0, 2.0, np.zeros(2))
    assert np.array_equal(q0, q1) and np.array_equal(l0, l1) and np.array_equal(u0, u1)
    a = mpc.solve(X, 1.0, 2.0).u
    mpc.reset()
    b = mpc.solve(X, 1.0, 2.0, np.zeros(2)).u
    assert a == b
    mpc.reset()
    assert mpc.solve(X, 1.0, 2.0, np.array([3.0, 0.0])).u != a  # ... and d does enter


def test_mpc_target_is_the_model_equilibrium_under_d():
    mdl = linearize(0.0, TS)
    mpc = LinearMPC(mdl, MPCSettings())
    d = np.array([2.0, 0.7])
    Xs = np.array([1.0, 0.0, 0.0, 0.0]) + mpc.T @ d
    assert Xs[2] == pytest.approx(-0.7 / (PARAMS.m * PARAMS.g), rel=1e-6)  # small-angle rest lean
    # some u_s holds the model still there: X_s = Ad X_s + Bu u_s + Bd d + cd
    resid = (mdl.Ad - np.eye(4)) @ Xs + mdl.Bd[:, DISTURBANCE_COLUMNS] @ d + mdl.cd
    u_s = -np.linalg.lstsq(mdl.Bu[:, None], resid, rcond=None)[0][0]
    assert np.abs(resid + mdl.Bu * u_s).max() < 1e-12
    assert u_s == pytest.approx(2.0 + 0.7, rel=1e-6)  # u = f_M + f_m at rest


def test_delay_is_compensated_by_forward_prediction():
    """Readings two periods late, on the filter's own linear model without noise: the estimate
    of now still converges to the state now."""
    st = SensorSettings(measure=ENCODERS, delay=0.04)
    kf = ScheduledKalman(st, TS, angles=[0.0])
    sensor = Sensor(st, TS)
    Aa, Ba, ca = kf.models[0]
    K = _lqr(Aa, Ba)
    z = np.array([0.1, 0.2, -0.02, 0.1, 0.0, 0.0])
    u_last = 0.0
    for k in range(1500):
        est = kf.update(sensor.read(z[:4]), u_last)
        if k == 5:
            assert np.abs(est.X - z[:4]).max() > 1e-3  # not yet
        u_last = float(-K @ z[:4]) + 0.3 * math.cos(0.2 * k)
        z = Aa @ z + Ba * u_last + ca
    assert np.abs(est.X - np.linalg.solve(Aa, z - Ba * u_last - ca)[:4]).max() < 1e-6


def test_registry_and_none():
    assert list(ESTIMATORS) == ["none", "kalman", "ekf"]
    with pytest.raises(ValueError, match="valid estimators: none, kalman, ekf"):
        make_estimator("luenberger")
    with pytest.raises(ValueError, match="needs the full state"):
        make_estimator("none", ENC)
    X = np.arange(4.0)
    assert make_estimator("none").update(X, 0.0).X is X and isinstance(make_estimator("none"), ExactState)
    with pytest.raises(ValueError, match="q_d_pole"):
        EstimatorSettings(q_d_pole=0.0)


def test_augmented_model_holds_d():
    mdl = linearize(0.3, TS)
    Aa, Ba, ca = augmented(mdl.Ad, mdl.Bd, mdl.cd)
    z = np.array([0, 0, 0.3, 0, 1.0, 2.0])
    nxt = Aa @ z + Ba * 0.0 + ca
    assert np.allclose(nxt[4:], [1.0, 2.0])
    L, P = steady_state_gain(Aa, np.eye(6)[[0, 2]], np.eye(6) * 1e-4, np.eye(2) * 1e-6)
    assert L.shape == (6, 2) and np.all(np.linalg.eigvalsh(P) > 0)


def test_taylor_expm_matches_scipy_on_the_ekf_jacobians():
    from gsmpc.control.estimator import taylor_expm
    from gsmpc.model.dynamics import jacobians

    for th in (0.0, 0.5, 1.2):
        A, B = jacobians(np.array([0.0, 1.0, th, -2.0]), np.array([5.0, 0.5, 1.0]))
        Ac = np.zeros((6, 6))
        Ac[:4, :4], Ac[:4, 4:] = A, B[:, DISTURBANCE_COLUMNS]
        assert np.allclose(taylor_expm(Ac * TS), sla.expm(Ac * TS), rtol=1e-6, atol=1e-9)
