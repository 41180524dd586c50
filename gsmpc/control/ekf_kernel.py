"""The extended Kalman filter's step compiled by Numba: eq. 14, its Jacobians, RK4, the
transition's series and the Joseph update in one machine-code function.

The NumPy step (``gsmpc.control.estimator.ExtendedKalman``'s reference path) spends some 200 us
a control period in the interpreter: 8 evaluations of eq. 14, the Jacobians, 9 matrix products of
the series and the covariance update, each a handful of NumPy calls on 4- and 6-vectors. This
kernel does the same arithmetic in one call of a few microseconds (docs/bench.md).

It is a second implementation of eq. 14 and its Jacobians (gsmpc.model.dynamics is the first):
tests/control/test_ekf_kernel.py holds the two to 1e-12 on random states, and the filter's step to
the reference path's.

Numba is optional (the ``fast`` extra). Without it, ``available()`` is False and the filter keeps
its NumPy path; nothing else changes. The compiled code is cached on disk (``cache=True``), so
the compile (some seconds) is paid once per installation, not per run; loading the cache and
importing Numba cost about half a second, paid only by runs that use the EKF.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["available", "ekf_step", "rhs", "jacobian"]

try:  # the optional compiler
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None


def available() -> bool:
    """True when Numba is installed (the compiled step is used)."""
    return numba is not None


def _jit(fn):
    return numba.njit(cache=True, fastmath=False, nogil=True)(fn) if numba is not None else fn


@_jit
def rhs(x_dot, theta, theta_dot, u, fm, fM, M, m, l, eta, g, out):  # noqa: E741 - the paper's l
    """Eq. 14 into out[0:4] (docs/conventions.md: f_m and f_M > 0 push along -x)."""
    s = math.sin(theta)
    c = math.cos(theta)
    D = M + m * s * s
    N = u - fm - fM - eta * x_dot - m * l * theta_dot * theta_dot * s + (fm * c + m * g * s) * c
    xdd = N / D
    out[0] = x_dot
    out[1] = xdd
    out[2] = theta_dot
    out[3] = c / l * xdd + fm * c / (m * l) + g * s / l


@_jit
def jacobian(z, u, M, m, l, eta, g, Ac):  # noqa: E741
    """The continuous Jacobian of the augmented model z = [X, d_cart, d_pole] into Ac (6 x 6):
    eqs. 22-25 with f_m = d_pole and f_M = d_cart."""
    x_dot, th, thd = z[1], z[2], z[3]
    fm, fM = z[5], z[4]
    s = math.sin(th)
    c = math.cos(th)
    s2 = math.sin(2.0 * th)
    c2 = math.cos(2.0 * th)
    D = M + m * s * s
    N = u - fm - fM - eta * x_dot - m * l * thd * thd * s + (fm * c + m * g * s) * c
    f2 = N / D
    df2_dxd = -eta / D
    df2_dth = (m * g * c2 - m * l * thd * thd * c - fm * s2) / D - N * m * s2 / (D * D)
    df2_dthd = -2.0 * m * l * thd * s / D
    for i in range(6):
        for j in range(6):
            Ac[i, j] = 0.0
    Ac[0, 1] = 1.0
    Ac[1, 1] = df2_dxd
    Ac[1, 2] = df2_dth
    Ac[1, 3] = df2_dthd
    Ac[2, 3] = 1.0
    Ac[3, 1] = c / l * df2_dxd
    Ac[3, 2] = -s / l * f2 + c / l * df2_dth - fm * s / (m * l) + g * c / l
    Ac[3, 3] = c / l * df2_dthd
    # the disturbance columns: d_cart acts like f_M, d_pole like f_m
    Ac[1, 4] = -1.0 / D
    Ac[1, 5] = -s * s / D
    Ac[3, 4] = -c / (l * D)
    Ac[3, 5] = c / (m * l) - c * s * s / (l * D)


@_jit
def _matmul(A, B, out, scale=1.0):
    """out = scale * A @ B, by loops: on 6 x 6 matrices a call of BLAS costs more than its
    arithmetic."""
    n, k = A.shape
    m = B.shape[1]
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for q in range(k):
                acc += A[i, q] * B[q, j]
            out[i, j] = acc * scale


@_jit
def _cholesky_solve(S, B, out):
    """out = S^-1 B for a symmetric positive definite S (k x k, small), by its Cholesky factor."""
    k = S.shape[0]
    Lc = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1):
            acc = S[i, j]
            for q in range(j):
                acc -= Lc[i, q] * Lc[j, q]
            Lc[i, j] = math.sqrt(acc) if i == j else acc / Lc[j, j]
    for c in range(B.shape[1]):
        for i in range(k):  # forward: Lc w = b
            acc = B[i, c]
            for q in range(i):
                acc -= Lc[i, q] * out[q, c]
            out[i, c] = acc / Lc[i, i]
        for i in range(k - 1, -1, -1):  # back: Lc' x = w
            acc = out[i, c]
            for q in range(i + 1, k):
                acc -= Lc[q, i] * out[q, c]
            out[i, c] = acc / Lc[i, i]


@_jit
def ekf_step(z, P, y, u, idx, Q, R, phys, Ts, substeps, terms, z_out, P_out):
    """One period of the EKF: (z, P) predicted with u over Ts and corrected with the reading y of
    z[idx], written into (z_out, P_out); phys = [M, m, l, eta, g]. The inputs are not changed.
    (Outputs passed in, and the parameters in one array: a returned array and each argument cost
    the call some tenths of a microsecond to box, more than most of the arithmetic.)"""
    M, m, l, eta, g = phys[0], phys[1], phys[2], phys[3], phys[4]  # noqa: E741
    n = 6
    # the transition: e^(Ac Ts) by its series (EXPM_TERMS terms), at the period's start
    Ac = np.empty((n, n))
    jacobian(z, u, M, m, l, eta, g, Ac)
    F = np.eye(n)
    T = np.eye(n)
    T2 = np.empty((n, n))
    for k in range(1, terms):
        _matmul(T, Ac, T2, Ts / k)
        T, T2 = T2, T
        for i in range(n):
            for j in range(n):
                F[i, j] += T[i, j]
    # the mean: RK4 on eq. 14, d held
    X = z[:4].copy()
    fm, fM = z[5], z[4]
    h = Ts / substeps
    k1 = np.empty(4)
    k2 = np.empty(4)
    k3 = np.empty(4)
    k4 = np.empty(4)
    for _ in range(substeps):
        rhs(X[1], X[2], X[3], u, fm, fM, M, m, l, eta, g, k1)
        rhs(X[1] + 0.5 * h * k1[1], X[2] + 0.5 * h * k1[2], X[3] + 0.5 * h * k1[3], u, fm, fM, M, m, l, eta, g, k2)
        rhs(X[1] + 0.5 * h * k2[1], X[2] + 0.5 * h * k2[2], X[3] + 0.5 * h * k2[3], u, fm, fM, M, m, l, eta, g, k3)
        rhs(X[1] + h * k3[1], X[2] + h * k3[2], X[3] + h * k3[3], u, fm, fM, M, m, l, eta, g, k4)
        for i in range(4):
            X[i] = X[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    zp = z.copy()
    zp[:4] = X
    # the covariance: Pp = F P F' + Q
    FP = np.empty((n, n))
    _matmul(F, P, FP)
    Pp = np.empty((n, n))
    _matmul(FP, F.T, Pp)
    for i in range(n):
        for j in range(n):
            Pp[i, j] += Q[i, j]
    # the gain K = Pp C' S^-1 with S = C Pp C' + R; C selects the entries idx
    k = idx.shape[0]
    S = np.empty((k, k))
    CP = np.empty((k, n))
    for a in range(k):
        for j in range(n):
            CP[a, j] = Pp[idx[a], j]
        for b in range(k):
            S[a, b] = Pp[idx[a], idx[b]] + R[a, b]
    Kt = np.empty((k, n))
    _cholesky_solve(S, CP, Kt)  # K' = S^-1 C Pp (S and Pp symmetric)
    # the Joseph form: (I - K C) Pp (I - K C)' + K R K'
    IKC = np.eye(n)
    for i in range(n):
        for a in range(k):
            IKC[i, idx[a]] -= Kt[a, i]
    A1 = np.empty((n, n))
    _matmul(IKC, Pp, A1)
    _matmul(A1, IKC.T, P_out)
    RK = np.empty((k, n))
    _matmul(R, Kt, RK)
    KRK = np.empty((n, n))
    _matmul(Kt.T, RK, KRK)
    for i in range(n):
        for j in range(n):
            P_out[i, j] += KRK[i, j]
        acc = 0.0
        for a in range(k):
            acc += Kt[a, i] * (y[a] - zp[idx[a]])
        z_out[i] = zp[i] + acc
