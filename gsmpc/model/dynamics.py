"""The paper's analytic model of the CIPS (eq. 14) and its analytic Jacobians (eqs. 22-25).

Conventions (docs/conventions.md §2), used everywhere in gsmpc:

- state  X = [x, x_dot, theta, theta_dot]     [m, m/s, rad, rad/s]
- inputs U = [u, f_m, f_M]                    [N, N, N]
- theta = 0 is upright; theta > 0 leans the pole toward -x; u > 0 pushes the cart toward +x.
- f_m (on the pole's centre of mass) and f_M (on the cart) push along -x when positive.
"""

from __future__ import annotations

import numpy as np

from .params import PARAMS, Params

__all__ = ["f", "jacobians", "jacobians_along", "rest_angle", "N_STATE", "N_INPUT"]

N_STATE = 4
N_INPUT = 3


def _split(X, U):
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    if X.shape != (N_STATE,):
        raise ValueError(f"state X must have shape (4,) = [x, x_dot, theta, theta_dot], got {X.shape}")
    if U.shape != (N_INPUT,):
        raise ValueError(f"input U must have shape (3,) = [u, f_m, f_M], got {U.shape}")
    return X, U


def f(X, U, p: Params = PARAMS) -> np.ndarray:
    """Right-hand side of eq. 14: Xdot = f(X, U).

    D = M + m sin^2(theta)
    N = u - f_m - f_M - eta x_dot - m l theta_dot^2 sin(theta) + (f_m cos(theta) + m g sin(theta)) cos(theta)
    x_ddot = N / D
    theta_ddot = cos(theta)/l * x_ddot + f_m cos(theta)/(m l) + g sin(theta)/l
    """
    X, U = _split(X, U)
    _, xd, th, thd = X
    u, fm, fM = U
    s, c = np.sin(th), np.cos(th)
    D = p.M + p.m * s * s
    N = u - fm - fM - p.eta * xd - p.m * p.l * thd * thd * s + (fm * c + p.m * p.g * s) * c
    xdd = N / D
    thdd = c / p.l * xdd + fm * c / (p.m * p.l) + p.g * s / p.l
    return np.array([xd, xdd, thd, thdd])


def jacobians(X, U, p: Params = PARAMS) -> tuple[np.ndarray, np.ndarray]:
    """Analytic Jacobians of eq. 14 (paper eqs. 22-25): A = df/dX (4x4), B = df/dU (4x3).

    Columns of B are ordered as U = [u, f_m, f_M].
    """
    X, U = _split(X, U)
    A, B = jacobians_along(X[None], U[None], p)
    return A[0], B[0]


def jacobians_along(X, U, p: Params = PARAMS) -> tuple[np.ndarray, np.ndarray]:
    """``jacobians`` at n points at once: X (n, 4), U (n, 3) -> A (n, 4, 4), B (n, 4, 3) (a plan's
    time-varying LQR linearizes at every step of the plan)."""
    X, U = np.asarray(X, dtype=float), np.asarray(U, dtype=float)
    if X.ndim != 2 or X.shape[1] != N_STATE or U.shape != (len(X), N_INPUT):
        raise ValueError(f"jacobians_along needs X (n, 4) and U (n, 3), got {X.shape} and {U.shape}")
    xd, th, thd = X[:, 1], X[:, 2], X[:, 3]
    u, fm, fM = U[:, 0], U[:, 1], U[:, 2]
    M, m, l, eta, g = p.M, p.m, p.l, p.eta, p.g
    s, c = np.sin(th), np.cos(th)
    s2, c2 = np.sin(2 * th), np.cos(2 * th)
    D = M + m * s * s
    N = u - fm - fM - eta * xd - m * l * thd * thd * s + (fm * c + m * g * s) * c
    f2 = N / D

    df2_dxd = -eta / D
    df2_dth = (m * g * c2 - m * l * thd * thd * c - fm * s2) / D - N * m * s2 / (D * D)
    df2_dthd = -2.0 * m * l * thd * s / D
    df2_du, df2_dfm, df2_dfM = 1.0 / D, -s * s / D, -1.0 / D

    A = np.zeros((len(X), 4, 4))
    A[:, 0, 1] = 1.0
    A[:, 1, 1] = df2_dxd
    A[:, 1, 2] = df2_dth
    A[:, 1, 3] = df2_dthd
    A[:, 2, 3] = 1.0
    A[:, 3, 1] = c / l * df2_dxd
    A[:, 3, 2] = -s / l * f2 + c / l * df2_dth - fm * s / (m * l) + g * c / l
    A[:, 3, 3] = c / l * df2_dthd

    B = np.zeros((len(X), 4, 3))
    B[:, 1, 0], B[:, 1, 1], B[:, 1, 2] = df2_du, df2_dfm, df2_dfM
    B[:, 3, 0], B[:, 3, 1], B[:, 3, 2] = c / (l * D), c / (m * l) - c * s * s / (l * D), -c / (l * D)
    return A, B


def rest_angle(f_m: float, p: Params = PARAMS) -> float:
    """The only angle [rad] at which the pole can rest (x_ddot = theta_ddot = 0) under a constant
    pole push f_m [N]: eq. 14's theta_ddot = 0 gives f_m cos(theta) + m g sin(theta) = 0, so
    tan(theta_s) = -f_m / (m g) (-5.82 deg for 1 N on Table 1's pole). The cart push f_M moves no
    rest angle: at rest u = f_m + f_M balances both."""
    return -float(np.arctan2(f_m, p.m * p.g))
