"""Linear models of eq. 14 at the operating angles, and their zero-order-hold discretization."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from .dynamics import f, jacobians
from .params import PARAMS, Params

__all__ = [
    "ModelKind",
    "OPERATING_ANGLES",
    "LinearModel",
    "zoh",
    "zoh_series",
    "ZOH_TERMS",
    "linearize",
    "model_bank",
]

#: The paper's seven operating angles theta_o [rad] (section 3.2).
OPERATING_ANGLES = np.array(
    [-4 * np.pi / 9, -np.pi / 3, -np.pi / 6, 0.0, np.pi / 6, np.pi / 3, 4 * np.pi / 9]
)  # [rad]


class ModelKind(str, Enum):
    """Which linear model the MPC predicts with (A, B from eqs. 22-25 at X_o = [0, 0, theta_o, 0]).

    ``affine``: dX/dt = f(X_o, 0) + A (X - X_o) + B U, the first-order Taylor model: the drift
                f(X_o, 0) is kept, so the model is right at its own operating point.
    ``paper``:  dX/dt = A X + B U, the model of the paper's MPC (eqs. 27 and 30 predict
                X_{k+1} = A X_k + B u_k from X_{k|k} = X_k), which is also what MATLAB's MPC
                Toolbox gets from ss(A_i, B_i, C, D) with its default zero nominal values.
    ``delta``:  dX/dt = A (X - X_o) + B U, eq. 21's delta model about X_o with the drift dropped:
                it takes the operating point for an equilibrium, which it is not at theta_o != 0.
    At theta_o = 0 the three coincide (X_o = 0 and f(X_o, 0) = 0).
    """

    AFFINE = "affine"
    PAPER = "paper"
    DELTA = "delta"


def zoh(A, B, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization: Ad = e^{A Ts}, Bd = int_0^Ts e^{A s} ds B.

    Computed with the block-matrix exponential expm([[A, B], [0, 0]] Ts) (Van Loan).
    """
    if not Ts > 0:
        raise ValueError(f"sample time Ts must be > 0 [s], got {Ts!r}")
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, k = B.shape
    blk = np.zeros((n + k, n + k))
    blk[:n, :n] = A
    blk[:n, n:] = B
    from scipy.linalg import expm  # here, not at the top: only a build needs it (import cost)

    E = expm(blk * Ts)
    return E[:n, :n], E[:n, n:]


#: Terms of the series in ``zoh_series``: at Ts = 0.02 s, 12 terms already reach the rounding
#: floor (within 3e-16 of ``zoh``) at the plans' and the EKF's states, where ||A Ts|| is up to
#: 1.34 (tests/model/test_linearize.py); 14 keeps two in reserve.
ZOH_TERMS = 14


def zoh_series(A, B, Ts: float, terms: int = ZOH_TERMS) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold by the power series Ad = sum (A Ts)^k / k!, Bd = sum A^k Ts^(k+1) / (k+1)! B.
    The same result as ``zoh`` (tests compare them) without scipy's expm,
    whose LAPACK calls took ~20 ms on a 5 x 5 matrix with multithreaded BLAS on a busy machine
    (against 0.1 ms here); the tracking TV-LQR needs one per plan step and the EKF one per period."""
    n = A.shape[-1]  # A (n, n), or a stack (k, n, n) of them: each step is a matrix product
    Ad, P, G = np.eye(n), np.eye(n), np.eye(n) * Ts
    for k in range(1, terms):
        P = P @ A * (Ts / k)
        Ad = Ad + P
        G = G + P * (Ts / (k + 1))
    return Ad, G @ B


@dataclass(frozen=True)
class LinearModel:
    """A discrete affine model X+ = Ad X + Bd U + cd, obtained at the operating angle theta_o.

    ``A, B, c`` are the continuous model dX/dt = A X + B U + c in absolute coordinates:
    c = f(X_o) - A X_o (affine), 0 (paper), - A X_o (delta). U = [u, f_m, f_M]; the MPC uses the
    u column.
    """

    theta_o: float  # [rad]
    kind: ModelKind
    Ts: float  # [s]
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    cd: np.ndarray

    @property
    def Bu(self) -> np.ndarray:
        """Discrete input column for the control force u, shape (4,)."""
        return self.Bd[:, 0]


def linearize(theta_o: float, Ts: float, kind: ModelKind | str = ModelKind.AFFINE,
              p: Params = PARAMS) -> LinearModel:
    """Eqs. 22-25 at X_o = [0, 0, theta_o, 0], U_o = 0, discretized by zero-order hold at Ts."""
    kind = ModelKind(kind)
    Xo = np.array([0.0, 0.0, float(theta_o), 0.0])
    Uo = np.zeros(3)
    A, B = jacobians(Xo, Uo, p)
    if kind is ModelKind.AFFINE:
        c = f(Xo, Uo, p) - A @ Xo
    elif kind is ModelKind.PAPER:
        c = np.zeros(4)
    else:
        c = -A @ Xo
    # Discretize the affine term with the inputs: augment B with the constant column c.
    Ad, Bc = zoh(A, np.column_stack([B, c]), Ts)
    return LinearModel(float(theta_o), kind, float(Ts), A, B, c, Ad, Bc[:, :3], Bc[:, 3])


def model_bank(Ts: float, kind: ModelKind | str = ModelKind.AFFINE,
               angles=OPERATING_ANGLES, p: Params = PARAMS) -> list[LinearModel]:
    """One LinearModel per operating angle, in the order of ``angles``."""
    return [linearize(th, Ts, kind, p) for th in angles]
