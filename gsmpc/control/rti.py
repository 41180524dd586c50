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
from dataclasses import dataclass

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.linearize import linearize
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .riccati import dlqr
from .rti_kernel import advance, compiled, condense, rk4_linearized, shift, working_set

__all__ = ["RTISettings", "RTI", "RTI_FIELDS", "RTISettingsError", "rk4_linearized", "compiled"]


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


class RTI(Controller):
    """Real-time iteration on the NMPC's problem: one DAQP QP per step (module docstring).
    When DAQP fails, the previous plan's next input is applied (``fallback``)."""

    FIELDS = RTI_FIELDS
    SETTINGS = RTISettings
    CONFIG_KEYS = ("mpc.u_max",)  # its own period, horizon and weights; no governor

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS,
                 settings: RTISettings | None = None):
        super().__init__(config, p, settings)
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
        defect = condense(self._Xb, self._Ub, X, x_d, self.u_prev, self._pm, self._w, self.P,
                           self._h, s.substeps, s.prestab_r, self._reg, self._A, self._B, self._K, self._s,
                           self._a, self._U, self._H, self._g, self._lo, self._hi)
        # A fresh DAQP solve (set-up included) warm-started by the shifted working set: with H and
        # A new every step, daqp.Model.update cost 3-4x a fresh solve (docs/rti.md)
        v, _, flag, info = self._daqp_solve(self._H, self._g, self._U, self._hi, self._lo, self._sense,
                                            iter_limit=self._iter_limit)
        iters = info["iterations"]
        if not (flag >= 1 and math.isfinite(v.dot(v))):
            return False, f"exitflag {flag}", iters, defect
        advance(self._Xb, self._Ub, self._s, self._A, self._B, self._K, self._Xn, self._Un, v)
        working_set(info["lam"], self._sense, shift)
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
            if it == 0:  # the defect of the trajectory this step was linearized along
                defect = d
            if not ok:
                break
            if not last:  # iterate on the same step: the new prediction is the next linearization
                self._Xb[:] = self._Xn
                self._Ub[:] = self._Un
        if ok:
            u = float(self._Un[0])
            self._plan[:] = self._Un
            self._age, self._cold, fb = 0, False, False
            shift(self._Xn, self._Un, self._Kt, x_d, self.u_max, self._h, s.substeps, self._pm, self._Xb, self._Ub)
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
