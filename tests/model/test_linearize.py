"""Linear models at the operating angles and their zero-order hold, also at parameters other than
Table 1's (against the Lagrangian's finite-difference Jacobians, tests/lagrangian.py), and the
model banks and controllers built with them."""


import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from gsmpc.control import Controller
from gsmpc.control.schedule import build_gsmpc, build_single
from gsmpc.model.dynamics import f, jacobians
from gsmpc.model.linearize import OPERATING_ANGLES, ZOH_TERMS, ModelKind, linearize, model_bank, zoh, zoh_series

from lagrangian import P, fd_jacobians, lagrange


def test_operating_angles_are_the_papers():
    np.testing.assert_allclose(OPERATING_ANGLES / np.pi, [-4 / 9, -1 / 3, -1 / 6, 0, 1 / 6, 1 / 3, 4 / 9])


@pytest.mark.parametrize("Ts", [0.001, 0.02, 0.05])
@pytest.mark.parametrize("theta", list(OPERATING_ANGLES))
def test_zoh_against_scipy(theta, Ts):
    A, B = jacobians([0, 0, theta, 0], np.zeros(3))
    Ad, Bd = zoh(A, B, Ts)
    Ad_s, Bd_s, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 3))), Ts, method="zoh")
    assert np.abs(Ad - Ad_s).max() <= 1e-10
    assert np.abs(Bd - Bd_s).max() <= 1e-10


@pytest.mark.parametrize("theta", list(OPERATING_ANGLES))
def test_affine_model_keeps_the_drift(theta):
    Xo = np.array([0, 0, theta, 0])
    aff = linearize(theta, 0.02, ModelKind.AFFINE)
    pap = linearize(theta, 0.02, ModelKind.PAPER)
    dlt = linearize(theta, 0.02, ModelKind.DELTA)
    # continuous models: the affine one reproduces f at X_o, the delta model is zero there, and
    # the paper's (eqs. 27, 30) is A X in absolute coordinates
    np.testing.assert_allclose(aff.A @ Xo + aff.c, f(Xo, np.zeros(3)), atol=1e-12)
    np.testing.assert_allclose(dlt.A @ Xo + dlt.c, 0, atol=1e-12)
    np.testing.assert_array_equal(pap.c, 0)
    np.testing.assert_array_equal(pap.A, aff.A)
    np.testing.assert_array_equal(pap.cd, 0)
    # discrete affine model against a fine simulation of its own continuous ODE
    X = Xo + np.array([0.1, 0.2, 0.01, -0.1])
    u = 3.0
    Xn = X.copy()
    h = 0.02 / 2000
    for _ in range(2000):
        Xn = Xn + h * (aff.A @ Xn + aff.B[:, 0] * u + aff.c)
    np.testing.assert_allclose(aff.Ad @ X + aff.Bu * u + aff.cd, Xn, atol=1e-5)


def test_models_coincide_upright():
    a, p, d = (linearize(0.0, 0.02, k) for k in ("affine", "paper", "delta"))
    np.testing.assert_array_equal(a.Ad, p.Ad)
    np.testing.assert_array_equal(a.Ad, d.Ad)
    np.testing.assert_allclose(a.cd, 0, atol=0)
    np.testing.assert_allclose(p.cd, 0, atol=0)
    np.testing.assert_allclose(d.cd, 0, atol=0)


def test_affine_model_predicts_the_nonlinear_step_better_off_upright():
    theta = np.pi / 3
    X = np.array([0.0, 0.0, theta, 0.0])
    truth = X.copy()
    h = 1e-4
    for _ in range(200):  # 0.02 s of eq. 14 with u = 0
        truth = truth + h * f(truth, np.zeros(3))
    err = {k: np.abs(linearize(theta, 0.02, k).Ad @ X + linearize(theta, 0.02, k).cd - truth).max()
           for k in ("affine", "paper", "delta")}
    assert err["affine"] < 1e-3 < err["paper"] < err["delta"]


def test_bank_and_bad_input():
    bank = model_bank(0.02)
    assert [m.theta_o for m in bank] == list(OPERATING_ANGLES)
    with pytest.raises(ValueError, match="Ts"):
        zoh(np.eye(2), np.ones((2, 1)), 0.0)
    with pytest.raises(ValueError):
        linearize(0.0, 0.02, "exact")


#: States and inputs of the planned moves and the EKF (the upright at rest, mid-move at speed,
#: full force at a large angle), where the series must equal the ZOH.
SERIES_STATES = [((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.0, 8.0, 0.9, 3.0), (90.0, 0.0, 0.0)),
                 ((0.0, 4.0, 1.0, 6.0), (100.0, 2.0, 3.0)), ((0.0, -6.0, -1.2, -8.0), (-100.0, 0.0, 0.0))]


def _series_error(A, B, Ts, terms):
    Ad, Bd = zoh(A, B, Ts)
    As, Bs = zoh_series(A, B, Ts, terms)
    return max(np.max(np.abs(As - Ad)), np.max(np.abs(Bs - Bd)))


@pytest.mark.parametrize("X, U", SERIES_STATES)
def test_zoh_series_is_the_zoh(X, U):
    A, B = jacobians(np.array(X), np.array(U))
    assert _series_error(A, B, 0.02, ZOH_TERMS) <= 1e-15
    Ad, Bd = zoh_series(A, B, 0.02)  # the default is ZOH_TERMS
    assert np.array_equal(Ad, zoh_series(A, B, 0.02, ZOH_TERMS)[0])
    assert Bd.shape == B.shape


def test_zoh_series_terms_are_the_series():
    A = np.array([[0.0, 1.0], [-4.0, -0.5]])
    B = np.array([[0.0], [2.0]])
    Ts = 0.1
    Ad, Bd = zoh_series(A, B, Ts, 1)
    assert np.array_equal(Ad, np.eye(2)) and np.allclose(Bd, Ts * B, atol=0)
    Ad, Bd = zoh_series(A, B, Ts, 2)
    assert np.allclose(Ad, np.eye(2) + A * Ts, atol=1e-15)
    assert np.allclose(Bd, (np.eye(2) * Ts + A * Ts ** 2 / 2) @ B, atol=1e-15)
    Ad, Bd = zoh_series(A, B, Ts, 3)
    assert np.allclose(Ad, np.eye(2) + A * Ts + A @ A * Ts ** 2 / 2, atol=1e-15)
    assert np.allclose(Bd, (np.eye(2) * Ts + A * Ts ** 2 / 2 + A @ A * Ts ** 3 / 6) @ B, atol=1e-15)


def test_zoh_terms_is_the_floor_plus_two_in_reserve():
    # the documented reason: 12 terms reach the rounding floor at the reference states, 11 do not
    errs = {t: max(_series_error(*jacobians(np.array(X), np.array(U)), 0.02, t) for X, U in SERIES_STATES)
            for t in (11, 12)}
    assert errs[12] <= 3e-16 < 1e-15 < errs[11]
    assert ZOH_TERMS == 12 + 2


def test_zoh_series_is_the_zoh_mid_move():
    """At a state of the planned moves (the tracker's TV-LQR takes its models from zoh_series)."""
    A, B = jacobians(np.array([0.0, 8.0, 0.9, 3.0]), np.array([90.0, 0.0, 0.0]))
    for a, b in zip(zoh_series(A, B, 0.02), zoh(A, B, 0.02)):
        assert np.allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("theta_o", [0.0, np.pi / 6, -4 * np.pi / 9])
@pytest.mark.parametrize("kind", list(ModelKind))
def test_linear_models_use_the_parameters(theta_o, kind):
    Ts = 0.02
    mdl = linearize(theta_o, Ts, kind, P)
    assert mdl.kind is kind and mdl.theta_o == theta_o and mdl.Ts == Ts
    Xo = np.array([0.0, 0.0, theta_o, 0.0])
    Af, Bf = fd_jacobians(Xo, np.zeros(3), P)
    np.testing.assert_allclose(mdl.A, Af, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(mdl.B, Bf, rtol=1e-6, atol=1e-6)
    drift = {ModelKind.AFFINE: lagrange(Xo, np.zeros(3), P) - Af @ Xo, ModelKind.PAPER: np.zeros(4),
             ModelKind.DELTA: -Af @ Xo}[kind]
    np.testing.assert_allclose(mdl.c, drift, rtol=1e-6, atol=1e-6)
    # ZOH: one held step of the continuous model, integrated numerically
    X0, U = np.array([0.3, -0.2, theta_o + 0.05, 0.4]), np.array([7.0, 0.5, -1.0])
    sol = solve_ivp(lambda t, x: Af @ x + Bf @ U + drift, (0.0, Ts), X0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mdl.Ad @ X0 + mdl.Bd @ U + mdl.cd, sol.y[:, -1], rtol=1e-6, atol=1e-8)


def test_model_bank_and_controllers_carry_the_parameters():
    Ts = 0.02
    bank = model_bank(Ts, p=P)
    for th, mdl in zip(OPERATING_ANGLES, bank):
        np.testing.assert_array_equal(mdl.A, linearize(th, Ts, p=P).A)
    assert not np.allclose(bank[3].A, linearize(0.0, Ts).A)
    for sched in (build_gsmpc(p=P), build_single(p=P)):
        np.testing.assert_array_equal(sched.controllers[-1].model.A,
                                      linearize(sched.points[-1], Ts, p=P).A)
    ctrl = Controller(p=P)
    np.testing.assert_array_equal(ctrl.schedule.controllers[3].model.A, linearize(0.0, Ts, p=P).A)
