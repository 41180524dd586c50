"""The compiled EKF step (gsmpc/control/ekf_kernel.py) against eq. 14's reference implementation
(gsmpc.model.dynamics) and the filter's NumPy path."""

import numpy as np
import pytest

from gsmpc.control import ekf_kernel
from gsmpc.control.estimator import ExtendedKalman
from gsmpc.model.dynamics import f, jacobians
from gsmpc.model.params import PARAMS, Params
from gsmpc.plant.sensors import ENCODERS, SensorSettings

pytestmark = pytest.mark.skipif(not ekf_kernel.available(), reason="Numba is not installed (the fast extra)")

HEAVY = Params(M=1.7, m=0.8, l=0.45, eta=7.0)


@pytest.mark.parametrize("p", [PARAMS, HEAVY])
def test_the_kernels_eq_14_and_jacobian_are_the_reference(p):
    rng = np.random.default_rng(11)
    out, Ac = np.empty(4), np.empty((6, 6))
    for _ in range(200):
        X = rng.normal(size=4) * [1, 2, 1.5, 4]
        d = rng.normal(size=2) * 3  # [d_cart, d_pole]
        u = float(rng.normal() * 50)
        U = np.array([u, d[1], d[0]])  # d_pole acts like f_m, d_cart like f_M
        ekf_kernel.rhs(X[1], X[2], X[3], u, d[1], d[0], p.M, p.m, p.l, p.eta, p.g, out)
        np.testing.assert_allclose(out, f(X, U, p), rtol=1e-12, atol=1e-12)
        ekf_kernel.jacobian(np.concatenate([X, d]), u, p.M, p.m, p.l, p.eta, p.g, Ac)
        A, B = jacobians(X, U, p)
        np.testing.assert_allclose(Ac[:4, :4], A, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Ac[:4, 4], B[:, 2], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Ac[:4, 5], B[:, 1], rtol=1e-12, atol=1e-12)
        assert not Ac[4:].any()


@pytest.mark.parametrize("sensor", [SensorSettings(), SensorSettings(measure=ENCODERS, x_sigma=1e-3, theta_sigma=1e-3)])
def test_the_compiled_filter_follows_the_numpy_filter(sensor):
    fast = ExtendedKalman(sensor, 0.02, compiled=True)
    ref = ExtendedKalman(sensor, 0.02, compiled=False)
    rng = np.random.default_rng(5)
    fast.reset(), ref.reset()
    X = np.array([0.0, 0.0, 0.2, 0.0])
    for k in range(300):
        y = X[list(sensor.indices)] + rng.normal(size=len(sensor.indices)) * 1e-3
        u = float(30 * np.sin(0.05 * k))
        a, b = fast.update(y, u), ref.update(y, u)
        np.testing.assert_allclose(a.X, b.X, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(a.d, b.d, rtol=1e-7, atol=1e-9)  # rounding, summed over 300 steps
        X = X + 0.02 * f(X, np.array([u, 0.0, 0.0]))
    np.testing.assert_allclose(fast.P, ref.P, rtol=1e-7, atol=1e-14)


def test_the_kernel_writes_its_outputs_only():
    est = ExtendedKalman(SensorSettings(), 0.02, compiled=True)
    z, P, y = np.array([0.1, 0.2, 0.3, -0.1, 0.5, 0.1]), est.P0.copy(), np.zeros(4)
    z0, P0 = z.copy(), P.copy()
    p = PARAMS
    phys = np.array([p.M, p.m, p.l, p.eta, p.g])
    z_out, P_out = np.full(6, np.nan), np.full((6, 6), np.nan)
    ekf_kernel.ekf_step(z, P, y, 1.0, np.arange(4), est.Q, est.R, phys, 0.02, 2, 9, z_out, P_out)
    assert np.array_equal(z, z0) and np.array_equal(P, P0)
    ref = ExtendedKalman(SensorSettings(), 0.02, compiled=False)
    ref.P = P0.copy()
    np.testing.assert_allclose(z_out, ref.filter(z0, y, 1.0), rtol=1e-9, atol=1e-11)  # rounding, with cancellation
    np.testing.assert_allclose(P_out, ref.P, rtol=1e-9, atol=1e-16)
