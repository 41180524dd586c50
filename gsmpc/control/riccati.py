"""The discrete Riccati solution shared by the controllers: the LQR's gain (gsmpc.control.lqr), the
linear MPC's prestabilising gain and terminal cost (gsmpc.control.mpc), and the terminal costs of
the tracking and nonlinear MPCs. A module of its own, below all of them: the LQR controller
imports the controller base, which imports the MPC's settings, so dlqr cannot live in lqr.py
without an import cycle."""

from __future__ import annotations

import numpy as np

__all__ = ["dlqr"]


def dlqr(A, B, Q, R):
    """Discrete LQR: (K, P) with u = -K x minimising sum x'Qx + u'Ru, P the DARE solution."""
    import scipy.linalg as sla  # here, not at the top: only a build needs it (import cost)

    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    R = np.atleast_2d(R)
    P = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P
