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
