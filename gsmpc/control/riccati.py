"""The discrete Riccati solutions shared by the controllers: the LQR's gain (gsmpc.control.lqr), the
linear MPC's prestabilising gain and terminal cost (gsmpc.control.mpc), and the terminal costs of
the tracking and nonlinear MPCs (``dlqr``); the time-varying recursion along a plan
(``tv_riccati``: the tracking, swing-up and robust controllers' TV-LQR). A module of its own, below
all of them: the LQR controller imports the controller base, which imports the MPC's settings, so
dlqr cannot live in lqr.py without an import cycle.

``tv_riccati`` runs compiled by Numba where it is installed (the ``fast`` extra; cached on disk,
so the compile is paid once per installation): a plan's recursion is a few hundred 4 x 4 steps,
which cost some 10 us each as NumPy calls and well under 1 us compiled (tools/bench --only planning)."""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["dlqr", "tv_riccati", "compiled"]



def compiled() -> bool:
    """True when Numba is installed (``tv_riccati`` runs compiled)."""
    return _kernel() is not _tv_riccati


def dlqr(A, B, Q, R):
    """Discrete LQR: (K, P) with u = -K x minimising sum x'Qx + u'Ru, P the DARE solution."""
    import scipy.linalg as sla  # here, not at the top: only a build needs it (import cost)

    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    R = np.atleast_2d(R)
    P = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def _tv_riccati(Ad, Bd, Q, r, P, K, Ps):
    """The backward recursion in place (plain loops: what Numba compiles)."""
    n = Ad.shape[0]
    AP = np.empty((4, 4))
    for k in range(n - 1, -1, -1):
        A = Ad[k]
        B = Bd[k]
        # b = B' P (a row), s = r + b B, K_k = b A / s
        b = np.zeros(4)
        for j in range(4):
            acc = 0.0
            for i in range(4):
                acc += B[i] * P[i, j]
            b[j] = acc
        s = r
        for i in range(4):
            s += b[i] * B[i]
        for j in range(4):
            acc = 0.0
            for i in range(4):
                acc += b[i] * A[i, j]
            K[k, j] = acc / s
        # P <- Q + A' P (A - B K), symmetrized
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for m in range(4):
                    acc += P[i, m] * (A[m, j] - B[m] * K[k, j])
                AP[i, j] = acc
        for i in range(4):
            for j in range(4):
                acc = Q[i, j]
                for m in range(4):
                    acc += A[m, i] * AP[m, j]
                Ps[k, i, j] = acc
        for i in range(4):
            for j in range(4):
                P[i, j] = 0.5 * (Ps[k, i, j] + Ps[k, j, i])
        for i in range(4):
            for j in range(4):
                Ps[k, i, j] = P[i, j]


@functools.lru_cache(maxsize=1)
def _kernel():
    """The compiled recursion, else the Python one. Numba is imported here, on the first plan's
    gains, not with this module: the controllers that only need ``dlqr`` do not pay its import."""
    try:
        import numba
    except ImportError:  # pragma: no cover - exercised where numba is missing
        return _tv_riccati
    return numba.njit(cache=True, nogil=True)(_tv_riccati)


def tv_riccati(Ad, Bd, Q, r: float, P_end) -> tuple[np.ndarray, np.ndarray]:
    """The time-varying LQR along n steps: Ad (n, 4, 4), Bd (n, 4) (one input), state weight Q
    (4 x 4), input weight r, terminal cost P_end. Returns K (n, 4) with u_k = -K_k x, and the
    cost-to-go P_k (n, 4, 4) from step k on. Compiled where Numba is installed; the same
    arithmetic either way (tests/control/test_riccati.py holds the two to 1e-12)."""
    Ad = np.ascontiguousarray(Ad, dtype=float)
    Bd = np.ascontiguousarray(np.asarray(Bd, dtype=float).reshape(len(Ad), 4))
    K, Ps = np.zeros((len(Ad), 4)), np.zeros((len(Ad), 4, 4))
    P = np.array(P_end, dtype=float)
    _kernel()(Ad, Bd, np.ascontiguousarray(Q, dtype=float), float(r), P, K, Ps)
    return K, Ps
