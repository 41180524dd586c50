"""The compiled numerics of the RTI controller (gsmpc/control/rti.py, docs/rti.md): the RK4 step of
eq. 14 with its Jacobians, the stage-prestabilized condensing of the QP, the advance and shift of
the prediction, DAQP's working set shifted by a step. Numba compiles them when it is installed
(the ``fast`` extra); without it they run as Python (slow: about 150 ms a step).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["compiled", "jit", "f_jac", "stage", "rk4_linearized", "rk4_lin", "condense", "advance", "working_set",
           "shift"]

try:  # the optional compiler (the ``fast`` extra)
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None


def compiled() -> bool:
    """True when Numba is installed (the per-step numerics run compiled)."""
    return numba is not None


def jit(fn):
    """Compiled by Numba where it is installed, else the function itself."""
    return numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")(fn) if numba is not None else fn



@jit
def f_jac(x_dot, th, thd, u, M, m, l, eta, g):  # noqa: E741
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


@jit
def stage(z, S, u, M, m, l, eta, g, k, Dk):  # noqa: E741
    """One RK4 stage at z with sensitivity S = dz/d[x, u] (4 x 5): k = f(z, u) and
    Dk = dk/d[x, u] = J S + J_u e_u' (J's sparse rows written out)."""
    f2, f4, a1, a2, a3, au, b1, b2, b3, bu = f_jac(z[1], z[2], z[3], u, M, m, l, eta, g)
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


@jit
def rk4_linearized(x, u, h, substeps, M, m, l, eta, g, xn, AB):  # noqa: E741 - the paper's l
    """RK4 over ``substeps`` steps of h with u held: the end state into xn (4) and its Jacobian
    [∂xn/∂x | ∂xn/∂u] into AB (4 x 5), by the chain rule through the RK4 stages."""
    rk4_lin(x, u, h, substeps, M, m, l, eta, g, xn, AB, np.empty((6, 4)), np.empty((7, 4, 5)))


@jit
def rk4_lin(x, u, h, substeps, M, m, l, eta, g, xn, AB, vw, mw):  # noqa: E741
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
        stage(z, S, u, M, m, l, eta, g, k1, D1)
        for i in range(4):
            zs[i] = z[i] + 0.5 * h * k1[i]
            for j in range(5):
                Ss[i, j] = S[i, j] + 0.5 * h * D1[i, j]
        stage(zs, Ss, u, M, m, l, eta, g, k2, D2)
        for i in range(4):
            zs[i] = z[i] + 0.5 * h * k2[i]
            for j in range(5):
                Ss[i, j] = S[i, j] + 0.5 * h * D2[i, j]
        stage(zs, Ss, u, M, m, l, eta, g, k3, D3)
        for i in range(4):
            zs[i] = z[i] + h * k3[i]
            for j in range(5):
                Ss[i, j] = S[i, j] + h * D3[i, j]
        stage(zs, Ss, u, M, m, l, eta, g, k4, D4)
        for i in range(4):
            z[i] = z[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            for j in range(5):
                S[i, j] = S[i, j] + h / 6.0 * (D1[i, j] + 2.0 * D2[i, j] + 2.0 * D3[i, j] + D4[i, j])
    for i in range(4):
        xn[i] = z[i]
        for j in range(5):
            AB[i, j] = S[i, j]


@jit
def condense(Xb, Ub, x0, x_d, u_prev, pm, w, P, h, substeps, R_pre, reg,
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
        rk4_lin(Xb[k], Ub[k], h, substeps, M_, m_, l_, eta, gr, xn, AB, vw, mw)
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


@jit
def advance(Xb, Ub, s, A, B, K, Xn, Un, v):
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


@jit
def working_set(lam, sense, shift):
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


@jit
def shift(Xn, Un, Kt, x_d, u_max, h, substeps, pm, Xb, Ub):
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
    rk4_lin(Xn[N], u, h, substeps, pm[0], pm[1], pm[2], pm[3], pm[4], xn, AB, np.empty((6, 4)),
             np.empty((7, 4, 5)))
    for i in range(4):
        Xb[N, i] = xn[i]


# ---------------------------------------------------------------------------------------------
