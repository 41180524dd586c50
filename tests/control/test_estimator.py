"""The estimators (Kalman filter on the scheduled models, EKF on eq. 14) and offset-free MPC; and
their parts, each against its definition: the settings and their messages, the covariances built
from them, the augmented model, the Kalman gain, the series for e^M, the first reading and the
delay line, one step of each filter written out by hand, the logged row and info, the registry."""

import math

import numpy as np
import pytest
import scipy.linalg as sla

from gsmpc.control import Controller
from gsmpc.control.estimator import (DEFAULT_ESTIMATOR, ESTIMATE_FIELDS, ESTIMATE_KEYS, ESTIMATORS, EXPM_TERMS, MEASURE_FIELDS,
                                     Estimate, Estimator, EstimatorSettings, ExactState, ExtendedKalman,
                                     ScheduledKalman, augmented, make_estimator, steady_state_gain, taylor_expm)
from gsmpc.control.mpc import DISTURBANCE_COLUMNS, dlqr
from gsmpc.model.dynamics import f, jacobians
from gsmpc.model.linearize import OPERATING_ANGLES, linearize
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


NOISY_ENC = SensorSettings(measure=ENCODERS, x_sigma=1e-3, theta_resolution=2e-3)
NOISY_FULL = SensorSettings(x_sigma=1e-3)
#: Settings with every value distinct, so that a swapped pair shows.
DISTINCT = EstimatorSettings(q_position=0.11, q_velocity=0.23, w_cart=0.37, q_d_cart=0.41, w_pole=0.53,
                             q_d_pole=0.67, r_floor=0.013, ekf_substeps=3)
SETTING_NAMES = ("q_position", "q_velocity", "w_cart", "q_d_cart", "w_pole", "q_d_pole", "r_floor")


# -- settings ---------------------------------------------------------------------------------------

def test_defaults_are_the_documented_ones():
    s = EstimatorSettings()
    assert (s.q_position, s.q_velocity) == (1e-5, 1e-3)
    assert (s.w_cart, s.q_d_cart, s.w_pole, s.q_d_pole) == (0.3, 0.1, 2.0, 0.03)
    assert s.r_floor == 1e-6 and s.ekf_substeps == 2
    # ... and the docstring's table says the same
    rows = {}
    for line in EstimatorSettings.__doc__.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] in EstimatorSettings.__dataclass_fields__:
            rows[parts[0]] = parts[1]
    assert len(rows) == 8
    for name, text in rows.items():
        assert float(text) == getattr(s, name), name


@pytest.mark.parametrize("name", SETTING_NAMES)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan])
def test_each_covariance_setting_is_refused_by_name(name, bad):
    with pytest.raises(ValueError) as err:
        EstimatorSettings(**{name: bad})
    assert str(err.value) == f"EstimatorSettings.{name} must be a finite number > 0, got {bad!r}"


@pytest.mark.parametrize("bad", [0, -2, 1.5, 2.0])
def test_substeps_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError) as err:
        EstimatorSettings(ekf_substeps=bad)
    assert str(err.value) == f"EstimatorSettings.ekf_substeps must be an integer >= 1, got {bad!r}"


def test_smallest_settings_are_accepted():
    s = EstimatorSettings(ekf_substeps=1, **{n: 1e-300 for n in SETTING_NAMES})
    assert s.ekf_substeps == 1 and s.r_floor == 1e-300


def test_process_noise_covariance_from_its_parts(rng):
    G = rng.normal(size=(4, 2))
    s = DISTINCT
    want = np.diag(np.array([s.q_position, s.q_velocity, s.q_position, s.q_velocity, s.q_d_cart, s.q_d_pole]) ** 2)
    want[:4, :4] += np.outer(G[:, 0], G[:, 0]) * s.w_cart ** 2 + np.outer(G[:, 1], G[:, 1]) * s.w_pole ** 2
    np.testing.assert_allclose(s.Q(G), want, rtol=1e-14, atol=0)


def test_measurement_noise_covariance_is_the_sensors_plus_the_floor():
    R = DISTINCT.R(NOISY_ENC)
    want = np.diag([1e-3 ** 2 + 0.013 ** 2, 2e-3 ** 2 / 12.0 + 0.013 ** 2])
    np.testing.assert_allclose(R, want, rtol=1e-14, atol=0)


# -- the linear-algebra parts ---------------------------------------------------------------------

def test_augmented_model_layout(rng):
    Ad, Bd, cd = rng.normal(size=(4, 4)), rng.normal(size=(4, 3)), rng.normal(size=4)
    Aa, Ba, ca = augmented(Ad, Bd, cd)
    want = np.eye(6)
    want[:4, :4] = Ad
    want[:4, 4] = Bd[:, 2]  # d_cart acts like f_M (U's column 2) ...
    want[:4, 5] = Bd[:, 1]  # ... d_pole like f_m (column 1)
    np.testing.assert_array_equal(Aa, want)
    np.testing.assert_array_equal(Ba, np.concatenate([Bd[:, 0], [0.0, 0.0]]))
    np.testing.assert_array_equal(ca, np.concatenate([cd, [0.0, 0.0]]))


def test_steady_state_gain_is_the_filters_riccati_fixed_point(rng):
    A = np.array([[1.0, 0.02, 0.0], [0.0, 1.0, 0.02], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    Q, R = np.diag([1e-4, 2e-3, 3e-2]), np.diag([1e-2, 4e-2])
    L, P = steady_state_gain(A, C, Q, R)
    S = C @ P @ C.T + R
    np.testing.assert_allclose(L, P @ C.T @ np.linalg.inv(S), rtol=1e-12)
    # P is the a-priori covariance: one update then one prediction gives P back
    np.testing.assert_allclose(A @ (P - L @ C @ P) @ A.T + Q, P, rtol=1e-9, atol=1e-14)


def test_taylor_expm_is_the_nine_term_series(rng):
    assert EXPM_TERMS == 9
    M = 0.8 * rng.normal(size=(5, 5)) / 5 ** 0.5
    series, term = np.eye(5), np.eye(5)
    for k in range(1, 9):  # terms k = 0 .. 8
        term = term @ M / k
        series = series + term
    np.testing.assert_allclose(taylor_expm(M), series, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(taylor_expm(0.02 * M), sla.expm(0.02 * M), rtol=1e-12)


# -- the base class: first reading, delay line, row, info -----------------------------------------

class Recording(Estimator):
    """An estimator whose filter and prediction are simple marks, to follow the inputs."""

    def __init__(self, sensor, Ts):
        self.calls = []
        super().__init__(sensor, Ts)

    def filter(self, z, y, u):
        self.calls.append(("filter", u))
        out = z.copy()
        out[self.idx] = y
        out[4] += u
        return out

    def predict(self, z, u):
        self.calls.append(("predict", u))
        out = z.copy()
        out[5] += u
        return out


def test_first_reading_sets_the_positions_and_no_disturbance():
    est = Recording(SensorSettings(measure=ENCODERS), TS)
    e = est.update(np.array([0.4, -0.1]), 7.0)
    assert isinstance(e, Estimate)
    np.testing.assert_array_equal(e.X, [0.4, 0.0, -0.1, 0.0])
    np.testing.assert_array_equal(e.d, [0.0, 0.0])
    assert est.calls == []  # no delay: nothing to predict, and the first reading is not filtered


def test_the_delay_line_hands_each_input_to_its_period():
    """Readings 2 periods old: the filter predicts the reading's state with the input of the
    period that led to it, then the estimate is carried to now through the 2 inputs since."""
    est = Recording(SensorSettings(measure=ENCODERS, delay=0.04), TS)
    assert est.n_delay == 2
    e = est.update(np.array([1.0, 0.0]), 1.0)
    assert est.calls == [("predict", 0.0), ("predict", 1.0)]
    assert e.d[1] == 1.0 and est.z[5] == 0.0  # the prediction is not stored
    est.calls.clear()
    est.update(np.array([2.0, 0.0]), 2.0)
    assert est.calls == [("filter", 0.0), ("predict", 1.0), ("predict", 2.0)]
    est.calls.clear()
    e = est.update(np.array([3.0, 0.0]), 3.0)
    assert est.calls == [("filter", 1.0), ("predict", 2.0), ("predict", 3.0)]
    assert est.z[0] == 3.0 and est.z[4] == 0.0 + 1.0 and e.d[1] == 5.0
    est.reset()
    est.calls.clear()
    assert est.z is None
    est.update(np.array([9.0, 0.0]), 4.0)
    assert est.calls == [("predict", 0.0), ("predict", 4.0)]  # the line starts empty (zeros) again


def test_row_and_fields_of_an_encoder_sensor():
    est = Recording(NOISY_ENC, TS)
    assert est.fields == MEASURE_FIELDS + ESTIMATE_FIELDS
    y = np.array([0.5, 0.25])
    e = Estimate(np.array([1.0, 2.0, 3.0, 4.0]), np.array([5.0, 6.0]))
    row = est.row(y, e)
    assert list(row) == [f.name for f in est.fields]
    assert row == {"x_meas": 0.5, "theta_meas": 0.25, "x_hat": 1.0, "x_dot_hat": 2.0, "theta_hat": 3.0,
                   "theta_dot_hat": 4.0, "d_cart_hat": 5.0, "d_pole_hat": 6.0}


def test_row_of_a_noisy_full_state_sensor_reads_theta_third():
    est = Recording(NOISY_FULL, TS)
    row = est.row(np.array([0.5, 9.0, 0.25, 8.0]), Estimate(np.zeros(4), np.zeros(2)))
    assert (row["x_meas"], row["theta_meas"]) == (0.5, 0.25)


def test_exact_sensor_row_has_no_reading():
    est = Recording(SensorSettings(), TS)
    assert est.fields == ESTIMATE_FIELDS
    row = est.row(np.arange(4.0), Estimate(np.arange(4.0), np.array([5.0, 6.0])))
    assert list(row) == [f.name for f in ESTIMATE_FIELDS]


def test_info_names_the_sensor_and_every_setting():
    est = Recording(NOISY_ENC, TS)
    info = est.info()
    assert info == {"estimator.sensor": NOISY_ENC.as_dict(), "estimator.q_position": 1e-5, "estimator.q_velocity": 1e-3,
                    "estimator.w_cart": 0.3, "estimator.q_d_cart": 0.1, "estimator.w_pole": 2.0,
                    "estimator.q_d_pole": 0.03, "estimator.r_floor": 1e-6, "estimator.ekf_substeps": 2}


def test_estimator_base_has_its_parts():
    est = Recording(NOISY_ENC, 0.05)
    assert est.Ts == 0.05 and est.sensor is NOISY_ENC and isinstance(est.settings, EstimatorSettings)
    np.testing.assert_array_equal(est.C, np.eye(6)[[0, 2]])
    np.testing.assert_array_equal(est.R, EstimatorSettings().R(NOISY_ENC))
    with pytest.raises(NotImplementedError):
        Estimator.filter(est, np.zeros(6), np.zeros(2), 0.0)
    with pytest.raises(NotImplementedError):
        Estimator.predict(est, np.zeros(6), 0.0)
    assert Estimator.ESTIMATES_DISTURBANCE is True and ExactState.ESTIMATES_DISTURBANCE is False


# -- no estimator -----------------------------------------------------------------------------------

def test_exact_state_hands_the_reading_on():
    for sensor in (SensorSettings(), NOISY_FULL):
        est = make_estimator("none", sensor)
        y = np.array([0.5, 9.0, 0.25, 8.0])
        e = est.update(y, 3.0)
        assert e.X is y and e.d is None
        est.reset()
        assert est.Ts == 0.02 and est.sensor is sensor
    exact, noisy = make_estimator("none"), make_estimator("none", NOISY_FULL)
    y = np.array([0.5, 9.0, 0.25, 8.0])
    assert exact.fields == () and exact.row(y, None) == {} and exact.info() == {}
    assert noisy.fields == MEASURE_FIELDS
    assert noisy.row(y, None) == {"x_meas": 0.5, "theta_meas": 0.25}
    assert noisy.info() == {"estimator.sensor": NOISY_FULL.as_dict()}


def test_exact_state_refuses_a_partial_sensor_by_name():
    with pytest.raises(ValueError) as err:
        ExactState(NOISY_ENC, TS)
    assert str(err.value) == ("--estimator none hands the reading to the controller, which needs the full state; "
                              "this sensor measures only ['x', 'theta']: use an estimator (kalman, ekf)")


# -- the scheduled Kalman filter, one step by hand ---------------------------------------------------

def test_scheduled_kalman_models_and_gains_are_those_of_its_angles():
    p = PARAMS.replace(M=1.6, m=0.7)
    kf = ScheduledKalman(NOISY_ENC, TS, DISTINCT, params=p, model="paper", angles=[0.0, 0.5])
    np.testing.assert_array_equal(kf.points, [0.0, 0.5])
    for i, th in enumerate((0.0, 0.5)):
        mdl = linearize(th, TS, "paper", p)
        Aa, Ba, ca = augmented(mdl.Ad, mdl.Bd, mdl.cd)
        for got, want in zip(kf.models[i], (Aa, Ba, ca)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
        Q = DISTINCT.Q(mdl.Bd[:, [2, 1]])
        np.testing.assert_allclose(kf.Qs[i], Q, rtol=1e-12)
        L, P = steady_state_gain(Aa, np.eye(6)[[0, 2]], Q, DISTINCT.R(NOISY_ENC))
        np.testing.assert_allclose(kf.gains[i][0], L, rtol=1e-9)
    assert len(ScheduledKalman(NOISY_ENC, TS).models) == len(OPERATING_ANGLES)


def test_scheduled_kalman_step_uses_the_model_nearest_the_angle():
    kf = ScheduledKalman(NOISY_ENC, TS, angles=[0.0, 0.5])
    z = np.array([0.1, 0.2, 0.4, -0.3, 1.0, 0.5])  # theta = 0.4: nearer 0.5
    assert kf.active(z) == 1 and kf.active(np.array([0, 0, 0.2, 0, 0, 0])) == 0
    Aa, Ba, ca = kf.models[1]
    pred = Aa @ z + Ba * 3.0 + ca
    np.testing.assert_allclose(kf.predict(z, 3.0), pred, rtol=1e-14)
    y = np.array([0.15, 0.38])
    L = kf.gains[kf.active(pred)][0]
    np.testing.assert_allclose(kf.filter(z, y, 3.0), pred + L @ (y - pred[[0, 2]]), rtol=1e-12)


def test_scheduled_kalman_fast_step_is_the_two_step_filter_also_across_the_midpoints():
    """The loop's step (one fused call while the prediction stays in its point's region) gives
    the very floats of predict-then-correct, on a run that crosses every midpoint of the default
    bank and sits on one within the margin."""
    kf, ref = ScheduledKalman(NOISY_ENC, TS), ScheduledKalman(NOISY_ENC, TS)
    mids = kf.nearest.mids
    thetas = np.concatenate([np.linspace(-1.6, 1.6, 60), [mids[2], mids[4] + 0.5e-9, mids[1] - 2e-9]])
    kf.update(np.array([0.0, 0.0]), 0.0)
    ref.update(np.array([0.0, 0.0]), 0.0)
    fused = {"yes": 0, "no": 0}
    for k, th in enumerate(thetas):
        y, u = np.array([0.01 * k, th]), 5.0 * math.sin(k)
        zl = kf._zl
        fused["yes" if kf._filters[kf.nearest(zl[2])](*zl, u, *y.tolist()) is not None else "no"] += 1
        est = kf.update(y, u)
        want = ref.filter(ref.z, y, u)
        ref.z = want
        assert np.concatenate([est.X, est.d]).tolist() == want.tolist()
        assert kf.row(y, est) == {**{"x_meas": y[0], "theta_meas": y[1]}, **dict(zip(ESTIMATE_KEYS, want.tolist()))}
    assert fused["yes"] > 30 and fused["no"] >= 3  # both paths ran


# -- the EKF, one step by hand ------------------------------------------------------------------------

def rk4(X, U, p, Ts, n):
    h = Ts / n
    for _ in range(n):
        k1 = f(X, U, p)
        k2 = f(X + h / 2 * k1, U, p)
        k3 = f(X + h / 2 * k2, U, p)
        k4 = f(X + h * k3, U, p)
        X = X + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
    return X


P2 = PARAMS.replace(M=1.4, m=0.8, l=0.6)


def test_ekf_predicts_with_eq14_and_the_disturbances_as_forces():
    ekf = ExtendedKalman(NOISY_ENC, TS, DISTINCT, params=P2)
    z = np.array([0.1, 0.5, 0.3, -1.0, 2.0, 0.7])
    # d_cart = z[4] acts like f_M, d_pole = z[5] like f_m: U = [u, f_m, f_M]
    want = rk4(z[:4], np.array([4.0, 0.7, 2.0]), P2, TS, 3)
    got = ekf.predict(z, 4.0)
    np.testing.assert_allclose(got[:4], want, rtol=1e-13)
    np.testing.assert_array_equal(got[4:], z[4:])
    # 3 substeps, not 2: RK4 of one step is another answer
    assert np.abs(rk4(z[:4], np.array([4.0, 0.7, 2.0]), P2, TS, 2) - want).max() > 1e-13


def test_ekf_transition_is_e_to_the_held_jacobian():
    ekf = ExtendedKalman(NOISY_ENC, TS, params=P2)
    z = np.array([0.1, 0.5, 0.3, -1.0, 2.0, 0.7])
    A, B = jacobians(z[:4], np.array([4.0, 0.7, 2.0]), P2)
    Ac = np.zeros((6, 6))
    Ac[:4, :4], Ac[:4, 4], Ac[:4, 5] = A, B[:, 2], B[:, 1]
    np.testing.assert_allclose(ekf.transition(z, 4.0), sla.expm(Ac * TS), rtol=1e-7, atol=1e-12)


def test_ekf_step_is_the_joseph_update():
    ekf = ExtendedKalman(NOISY_ENC, TS, DISTINCT, params=P2)
    y0 = np.array([0.1, 0.3])
    ekf.update(y0, 0.0)
    np.testing.assert_array_equal(ekf.P, ekf.P0)
    z, P = ekf.z.copy(), ekf.P.copy()
    y, u = np.array([0.12, 0.29]), 4.0
    F = ekf.transition(z, u)
    pred = ekf.predict(z, u)
    Pp = F @ P @ F.T + ekf.Q
    C, R = np.eye(6)[[0, 2]], DISTINCT.R(NOISY_ENC)
    K = Pp @ C.T @ np.linalg.inv(C @ Pp @ C.T + R)
    P_new = (np.eye(6) - K @ C) @ Pp @ (np.eye(6) - K @ C).T + K @ R @ K.T
    e = ekf.update(y, u)
    np.testing.assert_allclose(ekf.z, pred + K @ (y - pred[[0, 2]]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ekf.P, P_new, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(e.X, ekf.z[:4])
    # the start covariance is kept for the next run
    assert not np.allclose(ekf.P, ekf.P0)
    ekf.reset()
    ekf.update(y0, 0.0)
    np.testing.assert_array_equal(ekf.P, ekf.P0)


def test_ekf_start_covariance_is_the_linear_filters_at_upright():
    ekf = ExtendedKalman(NOISY_ENC, TS, DISTINCT, params=P2)
    m0 = linearize(0.0, TS, "affine", P2)
    Q = DISTINCT.Q(m0.Bd[:, [2, 1]])
    np.testing.assert_allclose(ekf.Q, Q, rtol=1e-12)
    _, P0 = steady_state_gain(augmented(m0.Ad, m0.Bd, m0.cd)[0], np.eye(6)[[0, 2]], Q, DISTINCT.R(NOISY_ENC))
    np.testing.assert_allclose(ekf.P0, P0, rtol=1e-9)
    assert ekf.params is P2


# -- the registry -------------------------------------------------------------------------------------

def test_make_estimator_passes_everything_on():
    p = PARAMS.replace(M=1.6)
    kf = make_estimator("kalman", NOISY_ENC, 0.05, params=p, model="paper", settings=DISTINCT)
    assert isinstance(kf, ScheduledKalman) and kf.Ts == 0.05 and kf.settings is DISTINCT and kf.sensor is NOISY_ENC
    for th, (Aa, Ba, ca) in zip(OPERATING_ANGLES, kf.models):  # the paper's models (no drift c)
        mdl = linearize(th, 0.05, "paper", p)
        np.testing.assert_allclose(Aa, augmented(mdl.Ad, mdl.Bd, mdl.cd)[0], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ca, augmented(mdl.Ad, mdl.Bd, mdl.cd)[2], atol=1e-15)
    assert np.abs(make_estimator("kalman", NOISY_ENC, 0.05, params=p).models[-1][2]).max() > 1e-3  # affine: drift
    ekf = make_estimator("ekf", NOISY_ENC, 0.05, params=p, settings=DISTINCT)
    assert isinstance(ekf, ExtendedKalman) and ekf.params is p and ekf.settings is DISTINCT
    default = make_estimator("kalman")
    assert default.Ts == 0.02 and default.sensor == SensorSettings() and default.settings == EstimatorSettings()


def test_registry_names_and_default():
    assert {k: ESTIMATORS.load(k) for k in ESTIMATORS} == {"none": ExactState, "kalman": ScheduledKalman,
                                                          "ekf": ExtendedKalman}
    assert DEFAULT_ESTIMATOR == "kalman"
    with pytest.raises(ValueError) as err:
        make_estimator("luenberger")
    assert str(err.value) == "unknown estimator 'luenberger'; valid estimators: none, kalman, ekf"


def test_fields_are_the_logged_names_with_units():
    assert [(f.name, f.unit) for f in MEASURE_FIELDS] == [("x_meas", "m"), ("theta_meas", "rad")]
    assert [(f.name, f.unit) for f in ESTIMATE_FIELDS] == [
        ("x_hat", "m"), ("x_dot_hat", "m/s"), ("theta_hat", "rad"), ("theta_dot_hat", "rad/s"),
        ("d_cart_hat", "N"), ("d_pole_hat", "N")]
