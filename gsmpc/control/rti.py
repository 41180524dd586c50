"""A real-time-iteration NMPC (RTI, as acados runs it): one condensed QP per control step along the
shifted predicted trajectory, solved by DAQP, then shift (docs/rti.md).

The problem is the nonlinear MPC's (gsmpc.control.nmpc, same cost, same soft bounds, |u| <= u_max
hard) on eq. 14 discretized by RK4 over Ts. Per step:

1. **Linearize** the RK4 map F at each stage of the previous prediction (x̄_k, ū_k) shifted by one
   step: A_k = ∂F/∂x, B_k = ∂F/∂u (the chain rule through the RK4 stages, with eq. 14's
   Jacobians, docs/conventions.md §3), and the defects d_k = F(x̄_k, ū_k) − x̄_{k+1}.
2. **Prestabilize** each stage by its own gain: δu_k = K_k δx_k + v_k with K_k from the
   time-varying Riccati recursion along (A_k, B_k), not one upright gain for all: along the
   40 m move's predictions the upright gain leaves the condensed Hessian 30x worse conditioned
   (docs/rti.md). The map v -> δu is unit lower-triangular, so the optimum is the same problem's;
   only the conditioning changes.
3. **Condense** over v (N unknowns), in O(N^2) on the state augmented with δu_{k-1}: δx_k affine
   in v, u_k = a_k + U_k v, the cost's second-order model at x̄ (exact Hessian of the pseudo-Huber
   position term and of the soft bounds' penalties, which are convex; the quadratic terms
   exact), the bounds |a_k + U_k v| <= u_max.
4. **Solve** the dense QP by ``daqp.solve`` (set up afresh each step: H and U change), warm-started
   by the previous step's working set shifted by one step.
5. **Shift**: the new prediction x̄ + δx, ū + δu moved by one step; its tail extended by the
   terminal LQR and one RK4 step.

The first step after ``reset`` (no prediction yet) starts from "hold the state, u = 0" and runs
``warmup_iterations`` QPs (a converged start); every later step runs one.

The per-step numerics (Jacobians, Riccati, condensing, prediction, shift) are compiled by Numba
(the ``fast`` extra); without Numba they run as Python, correct but some 150 ms a step (docs/rti.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.linearize import linearize
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .riccati import dlqr

__all__ = ["RTISettings", "RTI", "RTI_FIELDS", "RTISettingsError", "rk4_linearized", "compiled"]

try:  # the optional compiler (the ``fast`` extra)
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None


def compiled() -> bool:
    """True when Numba is installed (the per-step numerics run compiled)."""
    return numba is not None


def _jit(fn):
    return numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")(fn) if numba is not None else fn


class RTISettingsError(ValueError):
    """A setting of the RTI controller is out of its valid range."""


@dataclass(frozen=True)
class RTISettings:
    """Tuning of the RTI controller (ours; the paper has none). The cost is the nonlinear MPC's
    (``NMPCSettings``: the same names mean the same terms), at this controller's own Ts.

    Ts          control period = prediction step [s]: 0.02 s, the linear MPC's (MPCSettings.Ts)
    horizon     prediction steps N: 50 x 0.02 s = 1 s (the linear MPC's p). On the ODE plant it settles
                the 1 / 20 / 40 m steps as the NMPC's 2 s horizon does (1.74 / 4.16 / 6.94 s against
                1.75 / 4.15 / 7.00 s); 100 steps settled the 1 m step alike at twice the step's cost
    substeps    RK4 steps per prediction step: one 20 ms RK4 step of eq. 14 is within 2.5e-3 (largest
                state error, over |theta| <= 60 deg, |x_dot| <= 7.5 m/s, |theta_dot| <= 6 rad/s,
                |u| <= 100 N) of 20 steps of 1 ms, the plants' (docs/rti.md); the feedback of the
                next step corrects that, and the closed loops settle as the NMPC's
    w_x, w_theta, w_xdot, w_thetadot, w_u, x_scale, theta_max, w_theta_max, v_max, w_v_max
                as NMPCSettings (same values, same reasons: the pseudo-Huber position cost, the
                soft |theta| <= 60 deg and the soft 7 m/s cart-speed bound)
    w_du        weight on (u_k - u_{k-1})^2 [1/N^2]: the NMPC's 0.0016 at 0.05 s scaled by
                (0.05 / Ts)^2 (MPCSettings documents the scaling), 0.01 at 0.02 s, the linear MPC's
    terminal: the DARE cost-to-go of the upright LQR (as the NMPC)
    prestab_r   R of the time-varying Riccati recursion whose gains K_k prestabilize the stages
                [1/N^2] (conditioning only; MPCSettings.prestab_r's value)
    warmup_iterations  QPs of the first step after reset: from "hold the state" a single QP is
                a poor plan; 10 iterations converge it (the cold start costs one slow step)
    max_iter    DAQP's iteration cap per QP
    """

    Ts: float = 0.02  # [s]
    horizon: int = 50
    substeps: int = 1
    w_x: float = 1.0
    w_theta: float = 1.0
    w_xdot: float = 0.01
    w_thetadot: float = 0.01
    w_u: float = 0.0
    w_du: float = 0.01
    x_scale: float = 2.0  # [m]
    theta_max: float = 1.05  # [rad]
    w_theta_max: float = 1e5
    v_max: float = 7.0  # [m/s]
    w_v_max: float = 1e3
    prestab_r: float = 0.01
    warmup_iterations: int = 10
    max_iter: int = 1000

    def __post_init__(self) -> None:
        def bad(name, rule):
            raise RTISettingsError(f"RTISettings.{name} must be {rule}, got {getattr(self, name)!r}")

        def is_int(v):
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        def is_num(v):
            return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)

        for name in ("Ts", "x_scale", "theta_max", "v_max", "prestab_r"):
            v = getattr(self, name)
            if not (is_num(v) and math.isfinite(v) and v > 0):
                bad(name, "a finite number > 0")
        for name in ("w_x", "w_theta", "w_xdot", "w_thetadot", "w_u", "w_du", "w_theta_max", "w_v_max"):
            v = getattr(self, name)
            if not (is_num(v) and math.isfinite(v) and v >= 0):
                bad(name, "a finite number >= 0 (weights cannot be negative)")
        if self.w_x + self.w_theta <= 0:
            raise RTISettingsError("RTISettings.w_x and w_theta cannot both be 0: nothing would be regulated")
        if self.w_u + self.w_du <= 0:
            raise RTISettingsError("RTISettings.w_u and w_du cannot both be 0: the QP's Hessian would be "
                                   "singular in the input")
        if not (is_int(self.horizon) and 2 <= self.horizon <= 1000):
            bad("horizon", "an integer in 2..1000 (prediction steps)")
        if not (is_int(self.substeps) and 1 <= self.substeps <= 100):
            bad("substeps", "an integer in 1..100")
        if not (is_int(self.warmup_iterations) and 1 <= self.warmup_iterations <= 1000):
            bad("warmup_iterations", "an integer in 1..1000")
        if not (is_int(self.max_iter) and self.max_iter > 0):
            bad("max_iter", "a positive integer")


RTI_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("x_target", "m", "number", "the target (no governor: x_d)"),
    Field("qp_status", "", "string", "DAQP's status ('solved', 'exitflag N'), or 'fallback: ...'"),
    Field("solve_time", "s", "number", "wall time of the controller step (linearize, condense, DAQP, shift)",
          wall_clock=True),
    Field("qp_iter", "", "integer", "DAQP iterations (summed over the first step's warm-up QPs)"),
    Field("fallback", "", "boolean", "true when u is not this step's QP solution (the shifted last plan)"),
    Field("defect", "", "number", "largest |F(x̄_k, ū_k) - x̄_{k+1}| of the linearization trajectory "
          "(0 on a consistent prediction)"),
)


# ---------------------------------------------------------------------------------------------
# The per-step numerics (compiled by Numba when it is installed)


@_jit
def _f_jac(x_dot, th, thd, u, M, m, l, eta, g):  # noqa: E741
    """Eq. 14 and its nonzero Jacobian entries in one (one sine, one cosine): (x_ddot, theta_ddot,
    the row of x_ddot over [x_dot, theta, theta_dot, u], the row of theta_ddot over the same).
    Rows x_dot and theta_dot of the Jacobian are unit selectors, and nothing depends on x."""
    s = math.sin(th)
    c = math.cos(th)
    D = M + m * s * s
    N = u - eta * x_dot - m * l * thd * thd * s + m * g * s * c
    f2 = N / D
    df2_dxd = -eta / D
    df2_dth = (m * g * (c * c - s * s) - m * l * thd * thd * c) / D - N * m * 2.0 * s * c / (D * D)
    df2_dthd = -2.0 * m * l * thd * s / D
    return (f2, c / l * f2 + g * s / l, df2_dxd, df2_dth, df2_dthd, 1.0 / D, c / l * df2_dxd,
            -s / l * f2 + c / l * df2_dth + g * c / l, c / l * df2_dthd, c / (l * D))


@_jit
def _stage(z, S, u, M, m, l, eta, g, k, Dk):  # noqa: E741
    """One RK4 stage at z with sensitivity S = dz/d[x, u] (4 x 5): k = f(z, u) and
    Dk = dk/d[x, u] = J S + J_u e_u' (J's sparse rows written out)."""
    f2, f4, a1, a2, a3, au, b1, b2, b3, bu = _f_jac(z[1], z[2], z[3], u, M, m, l, eta, g)
    k[0] = z[1]
    k[1] = f2
    k[2] = z[3]
    k[3] = f4
    for j in range(5):
        Dk[0, j] = S[1, j]
        Dk[1, j] = a1 * S[1, j] + a2 * S[2, j] + a3 * S[3, j]
        Dk[2, j] = S[3, j]
        Dk[3, j] = b1 * S[1, j] + b2 * S[2, j] + b3 * S[3, j]
    Dk[1, 4] += au
    Dk[3, 4] += bu


@_jit
def rk4_linearized(x, u, h, substeps, M, m, l, eta, g, xn, AB):  # noqa: E741 - the paper's l
    """RK4 over ``substeps`` steps of h with u held: the end state into xn (4) and its Jacobian
    [∂xn/∂x | ∂xn/∂u] into AB (4 x 5), by the chain rule through the RK4 stages."""
    _rk4_lin(x, u, h, substeps, M, m, l, eta, g, xn, AB, np.empty((6, 4)), np.empty((7, 4, 5)))


@_jit
def _rk4_lin(x, u, h, substeps, M, m, l, eta, g, xn, AB, vw, mw):  # noqa: E741
    """rk4_linearized on work arrays vw (6 x 4) and mw (7 x 4 x 5): no allocation (the kernel
    calls it once per stage)."""
    z, zs, k1, k2, k3, k4 = vw[0], vw[1], vw[2], vw[3], vw[4], vw[5]
    S, Ss, D1, D2, D3, D4 = mw[0], mw[1], mw[2], mw[3], mw[4], mw[5]
    for i in range(4):
        for j in range(5):
            S[i, j] = 0.0
    for i in range(4):
        z[i] = x[i]
        S[i, i] = 1.0
    for _ in range(substeps):
        _stage(z, S, u, M, m, l, eta, g, k1, D1)
        for i in range(4):
            zs[i] = z[i] + 0.5 * h * k1[i]
            for j in range(5):
                Ss[i, j] = S[i, j] + 0.5 * h * D1[i, j]
        _stage(zs, Ss, u, M, m, l, eta, g, k2, D2)
        for i in range(4):
            zs[i] = z[i] + 0.5 * h * k2[i]
            for j in range(5):
                Ss[i, j] = S[i, j] + 0.5 * h * D2[i, j]
        _stage(zs, Ss, u, M, m, l, eta, g, k3, D3)
        for i in range(4):
            zs[i] = z[i] + h * k3[i]
            for j in range(5):
                Ss[i, j] = S[i, j] + h * D3[i, j]
        _stage(zs, Ss, u, M, m, l, eta, g, k4, D4)
        for i in range(4):
            z[i] = z[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            for j in range(5):
                S[i, j] = S[i, j] + h / 6.0 * (D1[i, j] + 2.0 * D2[i, j] + 2.0 * D3[i, j] + D4[i, j])
    for i in range(4):
        xn[i] = z[i]
        for j in range(5):
            AB[i, j] = S[i, j]


@_jit
def _condense(Xb, Ub, x0, x_d, u_prev, pm, w, P, h, substeps, R_pre, reg,
              A, B, K, s, a, U, H, g, lo, hi):
    """One QP along the trajectory (Xb (N+1, 4), Ub (N,)): fills the linearization A, B, the
    prestabilizing gains K, the prediction's affine part s (δx_k = s_k + ... v) and the inputs
    u_k = a_k + U_k v (U unit lower-triangular), the QP's Hessian H (+ reg I), gradient g and bounds lo <= U v <= hi.
    Returns the largest defect.

    pm = [M, m, l, eta, g, u_max]; w = [w_x, w_xdot, w_theta, w_thetadot, w_u, w_du, x_scale,
    theta_max, w_theta_max, v_max, w_v_max]. P: the terminal cost (4 x 4)."""
    N = Ub.shape[0]
    M_, m_, l_, eta, gr, u_max = pm[0], pm[1], pm[2], pm[3], pm[4], pm[5]
    w_x, w_xd, w_th, w_thd, w_u, w_du = w[0], w[1], w[2], w[3], w[4], w[5]
    L, th_max, w_thm, v_max, w_vm = w[6], w[7], w[8], w[9], w[10]
    xn = np.empty(4)
    AB = np.empty((4, 5))
    vw = np.empty((6, 4))
    mw = np.empty((7, 4, 5))
    d = np.empty((N, 4))
    defect = 0.0
    # 1. linearize
    for k in range(N):
        _rk4_lin(Xb[k], Ub[k], h, substeps, M_, m_, l_, eta, gr, xn, AB, vw, mw)
        for i in range(4):
            d[k, i] = xn[i] - Xb[k + 1, i]
            if abs(d[k, i]) > defect:
                defect = abs(d[k, i])
            B[k, i] = AB[i, 4]
            for j in range(4):
                A[k, i, j] = AB[i, j]
    # 2. time-varying Riccati: K_k = -(R + B'PB)^-1 B'P A, P = Q + A'P(A + B K)
    Pk = P.copy()
    Acl = np.empty((N, 4, 4))
    PB = np.empty(4)
    for k in range(N - 1, -1, -1):
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += Pk[i, j] * B[k, j]
            PB[i] = acc
        den = R_pre
        for i in range(4):
            den += B[k, i] * PB[i]
        for j in range(4):
            acc = 0.0
            for i in range(4):
                acc += PB[i] * A[k, i, j]
            K[k, j] = -acc / den
        for i in range(4):
            for j in range(4):
                Acl[k, i, j] = A[k, i, j] + B[k, i] * K[k, j]
        Pn = np.zeros((4, 4))
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for p in range(4):
                    for q in range(4):
                        acc += A[k, p, i] * Pk[p, q] * Acl[k, q, j]
                Pn[i, j] = acc
        Pn[0, 0] += w_x
        Pn[1, 1] += w_xd
        Pn[2, 2] += w_th
        Pn[3, 3] += w_thd
        for i in range(4):
            for j in range(4):
                Pk[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])
    # 3. the affine part of the prediction: δx_k = s_k + (linear in v), δu_k = K_k δx_k + v_k,
    # u_k = a_k + U_k v; U's columns by propagating B_j through the closed-loop stages
    for i in range(4):
        s[0, i] = x0[i] - Xb[0, i]
    for k in range(N):
        acc = Ub[k]
        for p in range(4):
            acc += K[k, p] * s[k, p]
        a[k] = acc
        lo[k] = -u_max - acc
        hi[k] = u_max - acc
        for i in range(4):
            acc = d[k, i]
            for p in range(4):
                acc += Acl[k, i, p] * s[k, p]
            s[k + 1, i] = acc
    gam = np.empty(4)
    tmp = np.empty(4)
    for j in range(N):
        for k in range(j):
            U[k, j] = 0.0
        U[j, j] = 1.0
        for i in range(4):
            gam[i] = B[j, i]
        for k in range(j + 1, N):
            acc = 0.0
            for p in range(4):
                acc += K[k, p] * gam[p]
            U[k, j] = acc
            for i in range(4):
                acc = 0.0
                for p in range(4):
                    acc += Acl[k, i, p] * gam[p]
                tmp[i] = acc
            for i in range(4):
                gam[i] = tmp[i]
    # 4. the cost's second-order model at x̄, condensed in O(N^2) (docs/rti.md): on the augmented
    # state z_k = [δx_k, δu_{k-1}] (z_{k+1} = At_k z_k + Bt_k v_k, At = [[Acl, 0], [K, 0]],
    # Bt = [B; 1]) the stage cost is 1/2 z'Qt z + v St z + 1/2 r v^2 + qt'z + rho v;
    # Ph_k = Qt_k + At_k' Ph_{k+1} At_k, and H's column j is Bt_i' At_{i+1}'...At_{j-1}' nu_j for
    # i < j, nu_j = At_j' Ph_{j+1} Bt_j + St_j', H_jj = r_j + Bt_j' Ph_{j+1} Bt_j.
    Qt = np.zeros((N + 1, 5, 5))
    St = np.zeros((N + 1, 5))
    qt = np.zeros((N + 1, 5))
    rr = np.zeros(N + 1)
    rho = np.zeros(N + 1)
    for k in range(1, N + 1):  # the state terms of x_1..x_N
        xb = Xb[k]
        if k < N:  # stage cost (the terminal cost replaces it at k = N, as in the NMPC)
            e = xb[0] - x_d
            z = e / L
            r1 = math.sqrt(1.0 + z * z)
            qt[k, 0] = 2.0 * w_x * e / r1  # the pseudo-Huber term's slope and (exact) curvature
            Qt[k, 0, 0] = 2.0 * w_x / (r1 * r1 * r1)
            qt[k, 1] = 2.0 * w_xd * xb[1]
            Qt[k, 1, 1] = 2.0 * w_xd
            qt[k, 2] = 2.0 * w_th * xb[2]
            Qt[k, 2, 2] = 2.0 * w_th
            qt[k, 3] = 2.0 * w_thd * xb[3]
            Qt[k, 3, 3] = 2.0 * w_thd
        else:
            for i in range(4):
                acc = 0.0
                for p in range(4):
                    Qt[k, i, p] = 2.0 * P[i, p]
                    acc += 2.0 * P[i, p] * (xb[p] - (x_d if p == 0 else 0.0))
                qt[k, i] = acc
        ov = abs(xb[2]) - th_max  # the soft bounds' penalty, where it acts at x̄
        if ov > 0.0:
            qt[k, 2] += 2.0 * w_thm * ov * (1.0 if xb[2] > 0 else -1.0)
            Qt[k, 2, 2] += 2.0 * w_thm
        ov = abs(xb[1]) - v_max
        if ov > 0.0:
            qt[k, 1] += 2.0 * w_vm * ov * (1.0 if xb[1] > 0 else -1.0)
            Qt[k, 1, 1] += 2.0 * w_vm
    psi = np.empty(5)
    for k in range(N):  # the input terms of u_0..u_{N-1}: w_du (u_k - u_{k-1})^2 + w_u u_k^2, u_{-1} = u_prev
        dub = Ub[k] - (Ub[k - 1] if k > 0 else u_prev)
        for i in range(4):
            psi[i] = K[k, i]
        psi[4] = -1.0  # u_k - u_{k-1} = dub + K_k δx_k + v_k - δu_{k-1}
        c1, c2 = 2.0 * w_du, 2.0 * w_u
        for i in range(5):
            for p in range(5):
                Qt[k, i, p] += c1 * psi[i] * psi[p]
            St[k, i] += c1 * psi[i]
            qt[k, i] += c1 * dub * psi[i]
        for i in range(4):  # u_k = ū_k + K_k δx_k + v_k
            for p in range(4):
                Qt[k, i, p] += c2 * K[k, i] * K[k, p]
            St[k, i] += c2 * K[k, i]
            qt[k, i] += c2 * Ub[k] * K[k, i]
        rr[k] = c1 + c2
        rho[k] = c1 * dub + c2 * Ub[k]
    # the affine part of z: zs_k = [s_k, K_{k-1} s_{k-1}] (zs_0 = [s_0, 0])
    zs = np.zeros((N + 1, 5))
    for k in range(N + 1):
        for i in range(4):
            zs[k, i] = s[k, i]
        if k > 0:
            acc = 0.0
            for p in range(4):
                acc += K[k - 1, p] * s[k - 1, p]
            zs[k, 4] = acc
    # backward: Ph_k, and the adjoint lam_k = c_k + At_k' lam_{k+1}, c_k = Qt_k zs_k + qt_k
    Ph = np.zeros((N + 1, 5, 5))
    lam = np.zeros((N + 1, 5))
    for i in range(5):
        acc = qt[N, i]
        for p in range(5):
            Ph[N, i, p] = Qt[N, i, p]
            acc += Qt[N, i, p] * zs[N, p]
        lam[N, i] = acc
    M1 = np.empty((5, 5))
    for k in range(N - 1, 0, -1):
        # M1 = Ph_{k+1} At_k: At_k = [[Acl_k, 0], [K_k, 0]]
        for i in range(5):
            for j in range(4):
                acc = Ph[k + 1, i, 4] * K[k, j]
                for p in range(4):
                    acc += Ph[k + 1, i, p] * Acl[k, p, j]
                M1[i, j] = acc
            M1[i, 4] = 0.0
        for i in range(5):
            for j in range(5):
                if i < 4:
                    acc = M1[4, j] * K[k, i]
                    for p in range(4):
                        acc += Acl[k, p, i] * M1[p, j]
                else:
                    acc = 0.0
                Ph[k, i, j] = Qt[k, i, j] + acc
        for i in range(5):
            acc = qt[k, i]
            for p in range(5):
                acc += Qt[k, i, p] * zs[k, p]
            if i < 4:
                acc += K[k, i] * lam[k + 1, 4]
                for p in range(4):
                    acc += Acl[k, p, i] * lam[k + 1, p]
            lam[k, i] = acc
    nu = np.empty(5)
    PB = np.empty(5)
    for j in range(N):
        # PB = Ph_{j+1} Bt_j, Bt_j = [B_j, 1]
        for i in range(5):
            acc = Ph[j + 1, i, 4]
            for p in range(4):
                acc += Ph[j + 1, i, p] * B[j, p]
            PB[i] = acc
        acc = rr[j] + PB[4] + reg
        for p in range(4):
            acc += B[j, p] * PB[p]
        H[j, j] = acc
        # gradient: g_j = rho_j + St_j zs_j + Bt_j' lam_{j+1}
        acc = rho[j] + lam[j + 1, 4]
        for p in range(5):
            acc += St[j, p] * zs[j, p]
        for p in range(4):
            acc += B[j, p] * lam[j + 1, p]
        g[j] = acc
        if j == 0:
            continue
        # nu = At_j' PB + St_j'
        for i in range(4):
            acc = K[j, i] * PB[4] + St[j, i]
            for p in range(4):
                acc += Acl[j, p, i] * PB[p]
            nu[i] = acc
        nu[4] = St[j, 4]
        for i in range(j - 1, -1, -1):
            acc = nu[4]
            for p in range(4):
                acc += B[i, p] * nu[p]
            H[i, j] = acc
            H[j, i] = acc
            if i > 0:  # nu <- At_i' nu
                for q in range(4):
                    acc = K[i, q] * nu[4]
                    for p in range(4):
                        acc += Acl[i, p, q] * nu[p]
                    tmp[q] = acc
                for q in range(4):
                    nu[q] = tmp[q]
                nu[4] = 0.0
    return defect


@_jit
def _advance(Xb, Ub, s, A, B, K, Xn, Un, v):
    """The QP's new prediction: δx_0 = s_0, δu_k = K_k δx_k + v_k, δx_{k+1} = A_k δx_k + B_k δu_k
    + d_k (d_k = s_{k+1} - (A_k + B_k K_k) s_k); Xn = x̄ + δx, Un = ū + δu."""
    N = Ub.shape[0]
    dx = np.empty(4)
    nx = np.empty(4)
    for i in range(4):
        dx[i] = s[0, i]
    for k in range(N):
        du = v[k]
        for p in range(4):
            du += K[k, p] * dx[p]
        Un[k] = Ub[k] + du
        for i in range(4):
            Xn[k, i] = Xb[k, i] + dx[i]
            # δx_{k+1} - s_{k+1} = Acl_k (δx_k - s_k) + B_k v_k
            acc = s[k + 1, i] + B[k, i] * v[k]
            for p in range(4):
                acc += (A[k, i, p] + B[k, i] * K[k, p]) * (dx[p] - s[k, p])
            nx[i] = acc
        for i in range(4):
            dx[i] = nx[i]
    for i in range(4):
        Xn[N, i] = Xb[N, i] + dx[i]


@_jit
def _working_set(lam, sense, shift):
    """DAQP's active constraints (lam != 0; lam < 0 at the lower bound) as sense flags into sense,
    moved ``shift`` steps earlier (1: the next step's QP; the tail's constraints start inactive)."""
    N = sense.shape[0]
    for k in range(N):
        j = k + shift
        f = 0
        if j < N:
            if lam[j] > 0.0:
                f = 1  # DAQP: active (daqp.solve's docstring, "sense")
            elif lam[j] < 0.0:
                f = 3  # active, at the lower bound
        sense[k] = f


@_jit
def _shift(Xn, Un, Kt, x_d, u_max, h, substeps, pm, Xb, Ub):
    """The next linearization trajectory: the prediction (Xn, Un) moved one step, its last input
    the terminal LQR u = -Kt (x_N - [x_d, 0, 0, 0]) clipped, its last state one RK4 step on."""
    N = Un.shape[0]
    for k in range(N):
        for i in range(4):
            Xb[k, i] = Xn[k + 1, i]
    for k in range(N - 1):
        Ub[k] = Un[k + 1]
    u = 0.0
    for i in range(4):
        u -= Kt[i] * (Xn[N, i] - (x_d if i == 0 else 0.0))
    u = min(u_max, max(-u_max, u))
    Ub[N - 1] = u
    xn = np.empty(4)
    AB = np.empty((4, 5))
    _rk4_lin(Xn[N], u, h, substeps, pm[0], pm[1], pm[2], pm[3], pm[4], xn, AB, np.empty((6, 4)),
             np.empty((7, 4, 5)))
    for i in range(4):
        Xb[N, i] = xn[i]


# ---------------------------------------------------------------------------------------------


class RTI(Controller):
    """Real-time iteration on the NMPC's problem: one DAQP QP per step (module docstring).
    When DAQP fails, the previous plan's next input is applied (``fallback``)."""

    FIELDS = RTI_FIELDS
    SETTINGS = RTISettings
    CONFIG_KEYS = ("mpc.u_max",)  # its own period, horizon and weights; no governor

    def __new__(cls, config: ControllerConfig | None = None, p: Params = PARAMS, **settings):
        return super().__new__(cls, config, p)  # the settings keywords are __init__'s

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS,
                 settings: RTISettings | None = None):
        super().__init__(config, p)
        if settings is not None:  # given apart: it becomes the config's, as the logs record it
            self.config = replace(self.config, settings=settings)
        s = self.config.settings
        try:
            import daqp
        except ImportError:
            raise ImportError("the rti controller needs DAQP: pip install 'gsmpc[daqp]'") from None
        self._daqp_solve = daqp.solve
        self._iter_limit = int(s.max_iter)
        self.settings = s
        self.Ts = s.Ts
        self.u_max = float(self.config.mpc.u_max)
        N = s.horizon
        p = self.params
        self._pm = np.array([p.M, p.m, p.l, p.eta, p.g, self.u_max])
        self._w = np.array([s.w_x, s.w_xdot, s.w_theta, s.w_thetadot, s.w_u, s.w_du, s.x_scale,
                            s.theta_max, s.w_theta_max, s.v_max, s.w_v_max])
        Q = np.diag([s.w_x, s.w_xdot, s.w_theta, s.w_thetadot])
        m0 = linearize(0.0, s.Ts, "affine", p)
        K_term, self.P = dlqr(m0.Ad, m0.Bu, Q, max(s.w_u + s.w_du, 1e-6))  # the NMPC's terminal cost
        self._Kt = np.ascontiguousarray(K_term[0])  # and its gain, which extends the shifted tail
        self.P = 0.5 * (self.P + self.P.T)
        self._h = s.Ts / s.substeps
        # work arrays of the kernel
        self._A = np.empty((N, 4, 4))
        self._B = np.empty((N, 4))
        self._K = np.empty((N, 4))
        self._s = np.empty((N + 1, 4))
        self._a = np.empty(N)
        self._U = np.empty((N, N))
        self._H = np.empty((N, N))
        self._g = np.empty(N)
        self._lo = np.empty(N)
        self._hi = np.empty(N)
        self._Xn = np.empty((N + 1, 4))
        self._Un = np.empty(N)
        #: a tiny multiple of the identity on H: DAQP needs it positive definite, and the Δu rows
        #: alone make it so only up to rounding when w_du is small
        self._reg = 1e-9
        self.reset()

    def reset(self) -> None:
        N = self.settings.horizon
        self._cold = True  # no prediction yet: the next step starts from "hold the state"
        self._Xb = np.zeros((N + 1, 4))  # the linearization trajectory
        self._Ub = np.zeros(N)
        self.u_prev = 0.0
        self._sense = np.zeros(N, dtype=np.int32)  # DAQP's working set for the next QP
        self._plan = np.zeros(N)  # the last solved inputs (the fallback's)
        self._has_plan = False
        self._age = 0

    # -- one QP -------------------------------------------------------------------------------
    def _qp(self, X, x_d, shift):
        """Condense along (self._Xb, self._Ub) and solve: (ok, status, iterations, defect); on
        success self._Xn, self._Un hold the new prediction and self._sense the working set for
        the next QP (moved ``shift`` steps)."""
        s = self.settings
        defect = _condense(self._Xb, self._Ub, X, x_d, self.u_prev, self._pm, self._w, self.P,
                           self._h, s.substeps, s.prestab_r, self._reg, self._A, self._B, self._K, self._s,
                           self._a, self._U, self._H, self._g, self._lo, self._hi)
        # A fresh DAQP solve (set-up included) warm-started by the shifted working set: with H and
        # A new every step, daqp.Model.update cost 3-4x a fresh solve (docs/rti.md)
        v, _, flag, info = self._daqp_solve(self._H, self._g, self._U, self._hi, self._lo, self._sense,
                                            iter_limit=self._iter_limit)
        iters = info["iterations"]
        if not (flag >= 1 and math.isfinite(v.dot(v))):
            return False, f"exitflag {flag}", iters, defect
        _advance(self._Xb, self._Ub, self._s, self._A, self._B, self._K, self._Xn, self._Un, v)
        _working_set(info["lam"], self._sense, shift)
        return True, "solved", iters, defect

    def step(self, X, x_d: float) -> Decision:
        t0 = time.perf_counter()
        X = np.asarray(X, dtype=float)
        x_d = float(x_d)
        s = self.settings
        iterations = 1
        if self._cold:  # cold start: hold the state, u = 0, and iterate to convergence
            self._Xb[:] = X
            self._Ub[:] = 0.0
            self._sense[:] = 0
            iterations = s.warmup_iterations
        total_iter = 0
        for it in range(iterations):
            last = it + 1 == iterations
            ok, status, n_it, d = self._qp(X, x_d, 1 if last else 0)
            total_iter += n_it
            defect = d if it == 0 else defect
            if not ok:
                break
            if not last:  # iterate on the same step: the new prediction is the next linearization
                self._Xb[:] = self._Xn
                self._Ub[:] = self._Un
        if ok:
            u = float(self._Un[0])
            self._plan[:] = self._Un
            self._age, self._cold, fb = 0, False, False
            _shift(self._Xn, self._Un, self._Kt, x_d, self.u_max, self._h, s.substeps, self._pm, self._Xb, self._Ub)
        else:
            self._age += 1
            u = float(self._plan[self._age]) if self._has_plan and self._age < len(self._plan) else 0.0
            status, fb = f"fallback: {status}", True
            self._cold = True  # start afresh next step
        self._has_plan = self._has_plan or ok
        u = max(-self.u_max, min(self.u_max, u))
        self.u_prev = u
        return Decision(u, {"controller": 0, "x_target": x_d, "qp_status": status,
                            "solve_time": time.perf_counter() - t0, "qp_iter": total_iter, "fallback": fb,
                            "defect": defect})

    def info(self) -> dict:
        s = self.settings
        return {"Ts": s.Ts, "horizon": s.horizon, "compiled": compiled(),
                "weights": {"w_x": s.w_x, "w_theta": s.w_theta, "w_xdot": s.w_xdot, "w_thetadot": s.w_thetadot,
                            "w_u": s.w_u, "w_du": s.w_du}}
