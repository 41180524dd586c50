"""A linear MPC on one LinearModel: condensed, prestabilized QP (OSQP by default), built once.

Problem (for one model X+ = Ad X + Bu u + cd and a target x_t with theta_d = 0)::

    min  sum_{j=1..p} ||C X_j - Z_d||^2_W  +  w_u sum_{j=0..p-1} u_j^2  +  w_du sum_{j=0..p-1} (u_j - u_{j-1})^2
         + terminal(X_p)
    s.t. |u_j| <= u_max  (hard),  u_j = u_{m-1} for j >= m  (control horizon m, MATLAB's blocking)

with W = diag(w_x, w_theta) and u_{-1} the previously applied input.

Formulation. Condensing with the open-loop unstable Ad makes the Hessian grow like
|lambda_max(Ad)|^(2p) (cond(H) ~ 1e17 at p = 80, Ts = 0.05). We *prestabilize*: u_j = -K e_j + v_j,
with e = X - X_ref and K an LQR gain of the same model, and optimise over v. The set of input
sequences is the same (the map v -> u is triangular with unit diagonal), so the optimum is the
same problem's optimum, but the predictions now use the stable Ad - Bu K and H stays well
conditioned. The input bounds become p general constraints on v.

Every data vector of the QP is affine in w = [e_0 (4), u_prev, x_t, 1, d (2)]: q = F w and
l, u = +-u_max - G w. They are precomputed at construction; a step is two mat-vecs, one OSQP
update, a warm-started solve.

Offset-free prediction. d = [d_cart, d_pole] [N] are constant input disturbances (signed like
f_M and f_m) estimated by ``gsmpc.control.estimator``: the model becomes
X+ = Ad X + Bu u + Bd d + cd with d constant over the horizon, and the reference state moves to
the model's equilibrium at x_t under d, X_ref = [x_t, 0, theta_s(d), 0] (a pole pushed by f_m
can only rest leaning, tan theta = -f_m / (m g)). Both are linear in d, so d is two more entries
of w. Without d (``solve(..., d=None)``) a step computes exactly what it did before d existed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from ..model.linearize import LinearModel
from ..model.params import PARAMS
from .qp import QP_SOLVERS, make_qp_solver
from .riccati import dlqr

_perf_counter = time.perf_counter

__all__ = ["Terminal", "MPCSettings", "MPCResult", "LinearMPC", "MPCSettingsError", "dlqr", "DISTURBANCE_COLUMNS"]


class MPCSettingsError(ValueError):
    """A setting of the MPC is out of its valid range (raised when the MPC is built)."""


class Terminal(str, Enum):
    """Terminal treatment of the horizon.

    ``none``: no terminal term (MATLAB's default).
    ``dare``: cost X_p' P X_p with P from the discrete algebraic Riccati equation of the stage cost.
    ``soft``: the paper's terminal equality Z_{k+p} = Z_d (eq. 30), softened to the penalty
              terminal_weight * ||C X_p - Z_d||^2 (the equality is infeasible when x_d is farther
              than the cart can travel in one horizon).
    """

    NONE = "none"
    DARE = "dare"
    SOFT = "soft"


@dataclass(frozen=True)
class MPCSettings:
    """Tuning of one linear MPC. The paper gives none of these values (the authors used MATLAB's
    MPC Toolbox); each default below is ours, with the paper's or MATLAB's value beside it.

    ================  ==========  =========================  =========================================
    setting           default     paper / MATLAB             meaning
    ================  ==========  =========================  =========================================
    Ts                0.02 s      not given / -              sample time of the controller [s]
    horizon           50          not given / 10             prediction horizon p [steps]
    control_horizon   None (= p)  not given / 2              free moves m; u_j = u_{m-1} for j >= m
    w_x               1.0         1 (eq. 28) / OV 1          weight on (x - x_d)^2 [1/m^2]
    w_theta           1.0         1 (eq. 28) / OV 1          weight on theta^2 [1/rad^2]
    w_u               0.0         1 (eq. 28) / MV 0          weight on u^2 [1/N^2]
    w_du              0.01        - / MV-rate 0.1            weight on (u_j - u_{j-1})^2 [1/N^2]
    terminal          none        equality (eq. 30) / none   see Terminal
    terminal_weight   100.0       - / -                      weight of the soft terminal [1/m^2]
    prestab_r         0.01        - / -                      R of the LQR gain K used to prestabilize
    eps_abs, eps_rel  1e-8        - / -                      OSQP tolerances
    polish            False       - / -                      OSQP's solution polishing
    max_iter          4000        - / -                      QP solver iteration cap
    solver            "osqp"      - / (MATLAB: KWIK)         QP backend: "osqp" or "daqp" (gsmpc.control.qp)
    u_max             100 N       100 N                      hard bound |u| <= u_max [N]
    ================  ==========  =========================  =========================================

    Why: Ts, horizon, w_du are the values of the tuning study (tools/tune.py, docs/tuning.md);
    the weights on outputs are the paper's. OSQP at eps 1e-5 was off by 9e-4 N in u on a closed
    loop with the bound active (by 1e-2 N elsewhere); at eps 1e-8 without polishing u matches
    DAQP and a dense KKT solve to < 1e-6 N (tests/control/test_mpc.py). Polishing is off by default:
    OSQP 1.1 prints an unguarded line on every solve it skips polishing for (osqp/osqp#785) and
    its acceptance test can take a worse point (osqp/osqp#790); the tight eps makes it unneeded.
    prestab_r only conditions the QP: with control_horizon = p it leaves the optimum unchanged.
    The costs are sums over steps, so their meaning moves with Ts: the same w_du penalises the
    rate du/dt = Δu/Ts by w_du·Ts². If Ts changes, rescale w_du ∝ 1/Ts² (the tuning study found
    w_du = 0.01·(0.02/Ts)² reproduces the default's settling at Ts = 0.01 and 0.05).
    """

    Ts: float = 0.02  # [s]
    horizon: int = 50  # [steps]
    control_horizon: int | None = None  # [steps]; None means = horizon
    w_x: float = 1.0  # [1/m^2]
    w_theta: float = 1.0  # [1/rad^2]
    w_u: float = 0.0  # [1/N^2]
    w_du: float = 0.01  # [1/N^2]
    terminal: Terminal | str = Terminal.NONE
    terminal_weight: float = 100.0
    prestab_r: float = 0.01
    eps_abs: float = 1e-8
    eps_rel: float = 1e-8
    polish: bool = False
    max_iter: int = 4000
    solver: str = "osqp"
    u_max: float = PARAMS.u_max  # [N]

    def __post_init__(self) -> None:
        def bad(name, rule):
            raise MPCSettingsError(f"MPCSettings.{name} must be {rule}, got {getattr(self, name)!r}")

        if not (isinstance(self.horizon, (int, np.integer)) and self.horizon > 0):
            bad("horizon", "a positive integer (the prediction horizon p)")
        if self.control_horizon is not None and not (
            isinstance(self.control_horizon, (int, np.integer)) and 0 < self.control_horizon <= self.horizon
        ):
            bad("control_horizon", f"None or an integer in 1..horizon={self.horizon}")
        if not (np.isfinite(self.Ts) and self.Ts > 0):
            bad("Ts", "> 0 [s]")
        for name in ("w_x", "w_theta", "w_u", "w_du", "terminal_weight"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                bad(name, ">= 0 (weights cannot be negative)")
        if self.w_x + self.w_theta <= 0:
            raise MPCSettingsError("MPCSettings.w_x and w_theta cannot both be 0: nothing would be regulated")
        if not (np.isfinite(self.prestab_r) and self.prestab_r > 0):
            bad("prestab_r", "> 0")
        for name in ("eps_abs", "eps_rel"):
            if not (getattr(self, name) > 0):
                bad(name, "> 0")
        if not (isinstance(self.max_iter, (int, np.integer)) and self.max_iter > 0):
            bad("max_iter", "a positive integer")
        if not (np.isfinite(self.u_max) and self.u_max > 0):
            bad("u_max", "> 0 [N]")
        if self.solver not in QP_SOLVERS:
            raise MPCSettingsError(f"MPCSettings.solver must be one of {list(QP_SOLVERS)}, got {self.solver!r}")
        try:
            object.__setattr__(self, "terminal", Terminal(self.terminal))
        except ValueError:
            raise MPCSettingsError(
                f"MPCSettings.terminal must be one of {[t.value for t in Terminal]}, got {self.terminal!r}"
            ) from None

    @property
    def m(self) -> int:
        """Number of free moves (control horizon)."""
        return self.horizon if self.control_horizon is None else int(self.control_horizon)

    def with_(self, **changes) -> "MPCSettings":
        """A copy with some settings changed (validated again)."""
        return replace(self, **changes)


class MPCResult:
    """What one MPC step returns.

    u           the input to apply [N], always within |u| <= u_max
    status      the QP solver's status string ("solved", ...), or "fallback: <reason>"
    solve_time  wall time of the whole step [s]
    iterations  QP solver iterations
    fallback    True when u is not this step's QP solution (see LinearMPC.solve)
    plan        the planned inputs u_0..u_{p-1} [N] (computed on first access)
    """

    __slots__ = ("u", "status", "solve_time", "iterations", "fallback", "_plan", "_make_plan")

    def __init__(self, u, status, solve_time, iterations, fallback, plan=None, make_plan=None):
        self.u, self.status, self.solve_time = u, status, solve_time
        self.iterations, self.fallback = iterations, fallback
        self._plan, self._make_plan = plan, make_plan

    @property
    def plan(self) -> np.ndarray:
        if self._plan is None:
            self._plan = self._make_plan()
        return self._plan

    def __repr__(self) -> str:
        return (f"MPCResult(u={self.u!r}, status={self.status!r}, solve_time={self.solve_time!r}, "
                f"iterations={self.iterations!r}, fallback={self.fallback!r})")


# Layout of w, the vector every QP datum is affine in.
_W_E = slice(0, 4)  # e_0 = X - X_ref
_W_UPREV = 4  # previously applied input
_W_XT = 5  # target position x_t seen by the MPC
_W_ONE = 6  # constant 1 (model drift)
_W_D = slice(7, 9)  # estimated input disturbances d = [d_cart, d_pole] [N], constant over the horizon
_NX = 7  # the entries a step without d uses
_NW = 9
#: Columns of LinearModel.Bd that d enters through: d_cart like f_M (column 2), d_pole like f_m (1).
DISTURBANCE_COLUMNS = (2, 1)


class LinearMPC:
    """One linear MPC (problem + OSQP workspace), built once and re-solved each step."""

    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # outputs Z = [x, theta]

    def __init__(self, model: LinearModel, settings: MPCSettings = MPCSettings()):
        if not isinstance(settings, MPCSettings):
            raise MPCSettingsError(f"settings must be an MPCSettings, got {type(settings).__name__}")
        if abs(model.Ts - settings.Ts) > 1e-12:
            raise MPCSettingsError(f"model Ts={model.Ts} differs from MPCSettings.Ts={settings.Ts}")
        self.model = model
        self.settings = settings
        self.theta_o = model.theta_o
        self._build()
        nq, nc = self._nq, self._nc  # the step's fast path: where q, l, u sit in M w
        self._slices = (slice(0, nq), slice(nq, nq + nc), slice(nq + nc, None))
        # M w is written into one buffer whose three views are handed to the backend every step
        # (both copy them into their workspace): no allocation, and the backend sees the same
        # arrays each time (DAQP's update is cheaper then).
        self._r = np.empty(self._M.shape[0])
        self._qlu = tuple(self._r[sl] for sl in self._slices)
        self._u_max = float(settings.u_max)
        self._setup_solver()
        self._last_plan: np.ndarray | None = None  # the last good plan, built when a fallback needs it
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # its (w, v)
        self._plan_age = 0
        self.last_solution: tuple[np.ndarray, np.ndarray] | None = None  # OSQP (x, y)

    # -- construction -------------------------------------------------------------------------
    def _build(self) -> None:
        s, mdl = self.settings, self.model
        p, m = s.horizon, s.m
        Ad, Bu, cd = mdl.Ad, mdl.Bu, mdl.cd
        Wy = np.diag([s.w_x, s.w_theta])
        Q = self.C.T @ Wy @ self.C

        self.K, _ = dlqr(Ad, Bu, Q + 1e-9 * np.eye(4), s.prestab_r)
        K = self.K[0]
        Acl = Ad - np.outer(Bu, K)

        # e_{j+1} = Acl e_j + Bu v_j + d(w),  d = (Ad - I) X_ref + cd,  X_ref = [x_t, 0, 0, 0].
        # With d: X_ref = [x_t, 0, 0, 0] + T d, so e_0 = X - [x_t, 0, 0, 0] - T d.
        Bdist = mdl.Bd[:, DISTURBANCE_COLUMNS]
        T = self._target_shift(Ad, Bu, Bdist)
        Dw = np.zeros((4, _NW))
        Dw[:, _W_XT] = (Ad - np.eye(4))[:, 0]
        Dw[:, _W_ONE] = cd
        Dw[:, _W_D] = Bdist + (Ad - np.eye(4)) @ T
        Phi = np.zeros((p + 1, 4, _NW))  # e_j = Phi_j w + Gam_j v
        Gam = np.zeros((p + 1, 4, p))
        Phi[0][:, _W_E] = np.eye(4)
        Phi[0][:, _W_D] = -T
        for j in range(p):
            Phi[j + 1] = Acl @ Phi[j] + Dw
            Gam[j + 1] = Acl @ Gam[j]
            Gam[j + 1][:, j] += Bu
        Uw = -np.einsum("k,jkw->jw", K, Phi[:p])  # u_j = Uw_j w + Uv_j v
        Uv = -np.einsum("k,jkv->jv", K, Gam[:p]) + np.eye(p)
        dUw = Uw - np.vstack([np.eye(_NW)[_W_UPREV], Uw[:-1]])  # du_j = u_j - u_{j-1}
        dUv = Uv - np.vstack([np.zeros(p), Uv[:-1]])

        # Least-squares stacking: cost = ||Rw w + Rv v||^2.
        Ly = np.sqrt(Wy)
        rows_w = [np.einsum("yk,jkw->jyw", Ly @ self.C, Phi[1:]).reshape(-1, _NW)]
        rows_v = [np.einsum("yk,jkv->jyv", Ly @ self.C, Gam[1:]).reshape(-1, p)]
        if s.w_u > 0:
            rows_w.append(np.sqrt(s.w_u) * Uw)
            rows_v.append(np.sqrt(s.w_u) * Uv)
        if s.w_du > 0:
            rows_w.append(np.sqrt(s.w_du) * dUw)
            rows_v.append(np.sqrt(s.w_du) * dUv)
        if s.terminal is Terminal.DARE:
            _, P = dlqr(Ad, Bu, Q + 1e-9 * np.eye(4), max(s.w_u + s.w_du, 1e-9))
            L = np.linalg.cholesky(P).T
            rows_w.append(L @ Phi[p])
            rows_v.append(L @ Gam[p])
        elif s.terminal is Terminal.SOFT:
            Lt = np.sqrt(s.terminal_weight) * self.C
            rows_w.append(Lt @ Phi[p])
            rows_v.append(Lt @ Gam[p])
        Rw, Rv = np.vstack(rows_w), np.vstack(rows_v)

        self.H = 2.0 * Rv.T @ Rv  # Hessian (constant)
        self.F = 2.0 * Rv.T @ Rw  # q = F w
        # Constraints: the input bounds on all p inputs, then the control-horizon equalities.
        Aeq = Uv[m:] - Uv[m - 1]
        Geq = Uw[m:] - Uw[m - 1]
        self.Acon = np.vstack([Uv, Aeq])
        self.G = np.vstack([Uw, Geq])  # row offsets: l = lo - G w, u = hi - G w
        self._lo = np.concatenate([-s.u_max * np.ones(p), np.zeros(p - m)])
        self._hi = np.concatenate([s.u_max * np.ones(p), np.zeros(p - m)])
        self.Uw, self.Uv = Uw, Uv
        # The step's three QP vectors in one mat-vec: [q; l; u] = M w, with lo and hi folded
        # into the column of the constant 1.
        Ml, Mu = -self.G.copy(), -self.G.copy()
        Ml[:, _W_ONE] += self._lo
        Mu[:, _W_ONE] += self._hi
        M = np.vstack([self.F, Ml, Mu])
        self._M = np.ascontiguousarray(M[:, :_NX])  # a step without d uses these columns only
        self._Md = np.ascontiguousarray(M[:, _W_D])  # ... and these when d is given
        self._Mall = np.ascontiguousarray(M)  # a step with d: every column in one mat-vec
        self._nq, self._nc = p, len(self._lo)
        self._Uw0 = np.ascontiguousarray(Uw[0, :_NX])  # u_0 = Uw_0 w + v_0 (Uv_0 = e_0)
        self._Uw0d = np.ascontiguousarray(Uw[0, _W_D])
        self._Uw0all = np.ascontiguousarray(Uw[0])
        self.T = T

    @staticmethod
    def _target_shift(Ad, Bu, Bdist) -> np.ndarray:
        """T (4 x 2): the model's equilibrium at x_t moves by T d under d. It solves
        (Ad - I) T_theta + Bu u_s = -Bdist for the lean theta_s and the input u_s per unit d
        (consistent: the equilibrium exists), and only theta moves (x_dot = theta_dot = 0)."""
        lhs = np.column_stack([(Ad - np.eye(4))[:, 2], Bu])
        sol = np.linalg.lstsq(lhs, -Bdist, rcond=None)[0]  # rows: theta_s, u_s per unit d
        T = np.zeros((4, 2))
        T[2] = sol[0]
        return T

    def _setup_solver(self) -> None:
        s = self.settings
        w0 = np.zeros(_NW)
        w0[_W_ONE] = 1.0
        self.qp = make_qp_solver(s.solver, self.H, self.F @ w0, self.Acon, self._lo - self.G @ w0,
                                 self._hi - self.G @ w0, eps_abs=s.eps_abs, eps_rel=s.eps_rel,
                                 max_iter=s.max_iter, polish=s.polish)

    # -- per step -----------------------------------------------------------------------------
    def qp_vectors(self, X, x_target: float, u_prev: float, d=None):
        """The step's QP data (q, l, u) for state X, target x_t, previous input u_prev and
        estimated disturbances d = [d_cart, d_pole] [N] (None: zero)."""
        w = self._w(X, x_target, u_prev, d)
        Gw = self.G @ w
        return self.F @ w, self._lo - Gw, self._hi - Gw, w

    @staticmethod
    def _w(X, x_target, u_prev, d=None) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape != (4,) or not np.all(np.isfinite(X)):
            raise ValueError(f"MPC state X must be 4 finite numbers [x, x_dot, theta, theta_dot], got {X!r}")
        if not (np.isfinite(x_target) and np.isfinite(u_prev)):
            raise ValueError(f"MPC x_target and u_prev must be finite, got {x_target!r}, {u_prev!r}")
        dv = np.zeros(2) if d is None else np.asarray(d, dtype=float)
        if dv.shape != (2,) or not np.all(np.isfinite(dv)):
            raise ValueError(f"MPC disturbance d must be 2 finite numbers [d_cart, d_pole] [N], got {d!r}")
        w = np.empty(_NW)
        w[_W_E] = X
        w[0] -= x_target
        w[_W_UPREV] = u_prev
        w[_W_XT] = x_target
        w[_W_ONE] = 1.0
        w[_W_D] = dv
        return w

    def solve(self, X, x_target: float, u_prev: float = 0.0, d=None) -> MPCResult:
        """One MPC step at measured state X with target x_t; u_prev enters the Δu cost; d =
        [d_cart, d_pole] [N] are the estimated constant input disturbances (None: none, the
        step of a model without d, bit for bit; d = 0 gives the same step to rounding, its
        columns entering the same mat-vec).

        If the QP solver does not report "solved" the result is a *fallback*: the previous plan
        shifted by the steps since it was made (clipped to ±u_max) while it lasts, then the
        prestabilizing LQR law -K e clipped. ``fallback`` and ``status`` say so.
        """
        t0 = _perf_counter()
        # Python floats: cheaper arithmetic than numpy scalars, the same IEEE results
        try:
            x, xd, th, thd = X.tolist() if type(X) is np.ndarray else X
        except (TypeError, ValueError):
            self._w(X, x_target, u_prev)  # raises, naming the bad input
            raise
        if not math.isfinite(x + xd + th + thd + x_target + u_prev):  # NaN and inf propagate
            self._w(X, x_target, u_prev)  # raises, naming the bad input
        if d is None:
            w = wd = np.array((x - x_target, xd, th, thd, u_prev, x_target, 1.0))
            np.dot(self._M, w, out=self._r)  # [q; l; u] in one mat-vec
            u0 = self._Uw0
        else:  # d's columns in the same mat-vec: wd = [e, u_prev, x_t, 1, d]
            try:
                d_cart, d_pole = d.tolist() if type(d) is np.ndarray else d
                wd = np.array((x - x_target, xd, th, thd, u_prev, x_target, 1.0, d_cart, d_pole))
                bad = not math.isfinite(d_cart + d_pole)
            except (TypeError, ValueError):
                bad = True
            if bad:
                self._w(X, x_target, u_prev, np.asarray(d, dtype=float))  # raises, naming the bad input
            np.dot(self._Mall, wd, out=self._r)
            w, d, u0 = wd[:_NX], wd[_W_D], self._Uw0all
        q, l, u = self._qlu
        v, y, ok, status, iters = self.qp.solve(q, l, u)
        if ok:
            u = float(u0.dot(wd) + v[0])
            u_max = self._u_max
            u = u_max if u > u_max else (-u_max if u < -u_max else u)  # only the solver's residual
            self._last, self._plan_age, self._last_plan = (w, v, d), 0, None
            self.last_solution = (v, y)
            return MPCResult(u, status, _perf_counter() - t0, iters, False,
                             make_plan=lambda: self._plan_of(w, v, d))
        plan = self._fallback_plan(w, d)
        return MPCResult(float(plan[0]), f"fallback: {self.qp.name} {status}", _perf_counter() - t0, iters,
                         True, plan)

    # -- the QP's data, for tools that solve it by other means -----------------------------------
    @property
    def qp_data_matrix(self) -> np.ndarray:
        """M with [q; l; u] = M w for w = ``state_vector(X, x_t, u_prev)`` (read-only view)."""
        view = self._M.view()
        view.flags.writeable = False
        return view

    def state_vector(self, X, x_target: float, u_prev: float) -> np.ndarray:
        """w = [X - X_ref (4), u_prev, x_t, 1], the vector every QP datum is affine in (validated)."""
        return self._w(X, x_target, u_prev)

    def split_qp_data(self, r):
        """(q, l, u) of r = M w (views)."""
        sq, sl, su = self._slices
        return r[sq], r[sl], r[su]

    @property
    def equality_rows(self) -> np.ndarray:
        """Rows of the constraint matrix ``Acon`` that are equalities (l = u): the control horizon's."""
        return self._lo == self._hi

    def first_move(self, w, v) -> float:
        """u_0 [N] of the QP solution v at w (``state_vector``'s, or ``qp_vectors``'), clipped to
        +-u_max (what ``solve`` applies)."""
        u = float(self._Uw0.dot(w[:_NX]) + v[0])
        if len(w) > _NX:  # the disturbance entries of w
            u += float(self._Uw0d @ w[_W_D])
        return min(self._u_max, max(-self._u_max, u))

    def _plan_of(self, w, v, d=None) -> np.ndarray:
        plan = self.Uw[:, :_NX] @ w + self.Uv @ v
        if d is not None:
            plan += self.Uw[:, _W_D] @ d
        return np.clip(plan, -self.settings.u_max, self.settings.u_max, out=plan)

    def _fallback_plan(self, w, d=None) -> np.ndarray:
        u_max, p = self.settings.u_max, self.settings.horizon
        if self._last_plan is None and self._last is not None:
            self._last_plan = self._plan_of(*self._last)
        if self._last_plan is not None and self._plan_age + 1 < p:
            self._plan_age += 1
            # already within +-u_max: the plan was clipped when it was made (_plan_of)
            return np.concatenate([self._last_plan[self._plan_age:], np.zeros(self._plan_age)])
        e0 = w[_W_E] if d is None else w[_W_E] - self.T @ d
        u = float(np.clip(-self.K[0] @ e0, -u_max, u_max))
        return np.full(p, u)

    def warm_start(self, x, y) -> None:
        """Start the next solve from primal x (the v sequence) and dual y."""
        self.qp.warm_start(x, y)

    def reset(self) -> None:
        """Forget the last plan and the solver's warm start (a new run)."""
        self._last_plan, self._last, self._plan_age = None, None, 0
        self.last_solution = None
        self._setup_solver()
