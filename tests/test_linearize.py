"""Linear models at the operating angles and their zero-order hold."""

import numpy as np
import pytest
from scipy.signal import cont2discrete

from gsmpc.model.dynamics import f, jacobians
from gsmpc.model.linearize import OPERATING_ANGLES, ModelKind, linearize, model_bank, zoh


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
