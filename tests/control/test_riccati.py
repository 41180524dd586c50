"""The discrete Riccati solution the controllers share (control/riccati.py)."""

import numpy as np

from gsmpc.control.mpc import dlqr


def test_dlqr_is_the_riccati_gain():
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([0.005, 0.1])
    K, P_ = dlqr(A, B, np.eye(2), 0.5)
    # P solves the DARE and K is its gain
    Bc = B.reshape(2, 1)
    np.testing.assert_allclose(K, np.linalg.solve(0.5 + Bc.T @ P_ @ Bc, Bc.T @ P_ @ A))
    np.testing.assert_allclose(A.T @ P_ @ A - A.T @ P_ @ Bc @ K + np.eye(2), P_, atol=1e-10)
    assert np.all(np.abs(np.linalg.eigvals(A - Bc @ K)) < 1)


def reference_tv_riccati(Ad, Bd, Q, r, P):
    """The recursion as NumPy matrix products (what tracking_gains did before the kernel)."""
    K, Ps = np.zeros((len(Ad), 4)), np.zeros((len(Ad), 4, 4))
    for k in range(len(Ad) - 1, -1, -1):
        A, B = Ad[k], Bd[k].reshape(4, 1)
        Kk = np.linalg.solve(r + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ Kk)
        P = (P + P.T) / 2
        K[k], Ps[k] = Kk[0], P
    return K, Ps


def random_models(n, seed=0):
    rng = np.random.default_rng(seed)
    Ad = np.eye(4) + 0.02 * rng.normal(0, 3, (n, 4, 4))
    Bd = 0.02 * rng.normal(0, 1, (n, 4))
    return Ad, Bd


def test_tv_riccati_is_the_backward_recursion():
    from gsmpc.control.riccati import tv_riccati

    Ad, Bd = random_models(40)
    Q, r = np.diag([100.0, 1.0, 100.0, 1.0]), 1e-3
    P_end, _ = np.eye(4) * 50.0, None
    K, Ps = tv_riccati(Ad, Bd, Q, r, P_end)
    Kr, Pr = reference_tv_riccati(Ad, Bd, Q, r, P_end)
    np.testing.assert_allclose(K, Kr, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Ps, Pr, rtol=1e-10, atol=1e-12)
    assert np.array_equal(Ps, np.transpose(Ps, (0, 2, 1)))  # each cost-to-go symmetric
    assert P_end[0, 0] == 50.0  # the terminal cost is not written to


def test_tv_riccati_compiled_and_in_python_agree():
    from gsmpc.control import riccati

    if not riccati.compiled():
        import pytest
        pytest.skip("numba is not installed: the recursion already runs as Python")
    Ad, Bd = random_models(25, seed=1)
    Q, r = np.diag([10.0, 1.0, 30.0, 2.0]), 0.01
    args = (np.ascontiguousarray(Ad), np.ascontiguousarray(Bd), Q, r)
    K, Ps = riccati.tv_riccati(*args, np.eye(4))
    Kp, Pp = np.zeros((25, 4)), np.zeros((25, 4, 4))
    riccati._tv_riccati(*args, np.eye(4), Kp, Pp)  # the uncompiled function the kernel is made of
    np.testing.assert_allclose(K, Kp, rtol=1e-12)
    np.testing.assert_allclose(Ps, Pp, rtol=1e-12)
