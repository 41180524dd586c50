"""Baseline: a nonlinear MPC on eq. 14 (CasADi + IPOPT, direct multiple shooting), no governor."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.linearize import linearize
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .riccati import dlqr
from .trajectory import casadi_dynamics

__all__ = ["NMPCSettings", "NMPC", "NMPC_FIELDS"]


@dataclass(frozen=True)
class NMPCSettings:
    """Tuning of the nonlinear MPC (ours; the paper has none).

    Ts          control period and prediction step [s]: 0.05 s keeps a 2 s horizon at 40 steps
    horizon     prediction steps N: 2 s covers the swing-back and the braking of a 20-40 m move
    substeps    RK4 steps per prediction step (2 x 25 ms)
    w_x, w_theta  stage weights on (x - x_d)^2 [1/m^2] and theta^2 [1/rad^2] (the MPC's, eq. 28)
    w_xdot, w_thetadot  small weights on the rates [s^2/m^2, s^2/rad^2]: damp the arrival
    w_u         weight on u^2 [1/N^2]
    w_du        weight on (u_k - u_{k-1})^2 [1/N^2] (the linear MPC's 0.01 at 0.02 s, scaled by
                (0.02 / Ts)^2 as MPCSettings documents)
    terminal: the DARE cost-to-go of the upright LQR of the same weights (stability at the end)
    x_scale     the position cost is pseudo-Huber: w_x 2 L^2 (sqrt(1 + (e/L)^2) - 1), quadratic within
                L = x_scale [m] of the target and linear beyond: a 20-40 m error then pulls with a
                bounded force instead of one that swamps the pole's cost (with a plain quadratic
                the 20 m step swung the pole over the top, 191 deg, and caught it again)
    theta_max, w_theta_max  a soft bound: w_theta_max (|theta| - theta_max)^2 beyond 60 deg (a hard
                bound made the NLP infeasible after a disturbance and the fallbacks dropped the pole)
    v_max, w_v_max  a soft bound on the cart speed [m/s]: at 9.6 m/s friction takes all of the
                100 N, and a pole leaning forward can no longer be caught (the 2 s horizon saw it
                too late and the pole went over the top at 10 m/s); 7 m/s leaves 30 N
    max_iter, tol   IPOPT's caps; warm-started from the shifted previous solution
    """

    Ts: float = 0.05  # [s]
    horizon: int = 40
    substeps: int = 2
    w_x: float = 1.0
    w_theta: float = 1.0
    w_xdot: float = 0.01
    w_thetadot: float = 0.01
    w_u: float = 0.0
    w_du: float = 0.0016
    x_scale: float = 2.0  # [m]
    theta_max: float = 1.05  # [rad]
    w_theta_max: float = 1e5
    v_max: float = 7.0  # [m/s]
    w_v_max: float = 1e3
    max_iter: int = 100
    tol: float = 1e-6


NMPC_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("x_target", "m", "number", "the target (no governor: x_d)"),
    Field("nlp_status", "", "string", "IPOPT's return status, or 'fallback: ...'"),
    Field("solve_time", "s", "number", "wall time of the controller step (IPOPT solve)", wall_clock=True),
    Field("nlp_iter", "", "integer", "IPOPT iterations"),
    Field("fallback", "", "boolean", "true when u is not this step's NLP solution (the shifted last plan)"),
)


class NMPC(Controller):
    """min sum_k w_x (x_k - x_d)^2 + w_theta theta_k^2 + rates + w_u u_k^2 + w_du (u_k - u_{k-1})^2
    + X_N' P X_N  s.t. X_{k+1} = RK4(X_k, u_k), |u_k| <= u_max; u_{-1} the applied input.
    When IPOPT fails, the previous solution's next input is applied (``fallback``)."""

    FIELDS = NMPC_FIELDS
    SETTINGS = NMPCSettings
    CONFIG_KEYS = ("mpc.u_max",)  # its own period, horizon and weights; no governor

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS,
                 settings: NMPCSettings | None = None):
        super().__init__(config, p, settings)
        settings = self.config.settings
        try:
            import casadi  # noqa: F401
        except ImportError:
            raise ImportError("the nmpc controller needs CasADi: pip install 'gsmpc[plan]'") from None
        self.settings = settings
        self.Ts = settings.Ts
        self.u_max = self.config.mpc.u_max
        self._build()
        self.reset()

    def _build(self) -> None:
        import casadi as ca

        s, N = self.settings, self.settings.horizon
        f = casadi_dynamics(self.params)
        X = ca.SX.sym("X", 4)
        u = ca.SX.sym("u")
        Xk, h = X, s.Ts / s.substeps
        for _ in range(s.substeps):
            k1 = f(Xk, u)
            k2 = f(Xk + h / 2 * k1, u)
            k3 = f(Xk + h / 2 * k2, u)
            k4 = f(Xk + h * k3, u)
            Xk = Xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.Function("F", [X, u], [Xk])
        Q = np.diag([s.w_x, s.w_xdot, s.w_theta, s.w_thetadot])
        m0 = linearize(0.0, s.Ts, "affine", self.params)
        _, P = dlqr(m0.Ad, m0.Bu, Q, max(s.w_u + s.w_du, 1e-6))

        Xs = ca.SX.sym("Xs", 4, N + 1)
        Us = ca.SX.sym("Us", N)
        par = ca.SX.sym("par", 6)  # X0 (4), x_d, u_prev
        g, J = [Xs[:, 0] - par[:4]], 0
        ref = ca.vertcat(par[4], 0, 0, 0)
        u_last = par[5]
        for k in range(N):
            g.append(Xs[:, k + 1] - F(Xs[:, k], Us[k]))
            e = Xs[:, k + 1] - ref
            if k < N - 1:
                L = s.x_scale
                J += s.w_x * 2 * L * L * (ca.sqrt(1 + (e[0] / L) ** 2) - 1) + ca.bilin(Q[1:, 1:], e[1:], e[1:])
            else:
                J += ca.bilin(P, e, e)
            J += s.w_theta_max * ca.fmax(0, ca.fabs(Xs[2, k + 1]) - s.theta_max) ** 2
            J += s.w_v_max * ca.fmax(0, ca.fabs(Xs[1, k + 1]) - s.v_max) ** 2
            J += s.w_u * Us[k] ** 2 + s.w_du * (Us[k] - u_last) ** 2
            u_last = Us[k]
        w = ca.vertcat(ca.vec(Xs), Us)
        nlp = {"x": w, "p": par, "f": J, "g": ca.vertcat(*g)}
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": s.max_iter,
                "ipopt.tol": s.tol, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3}
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        self._nX = 4 * (N + 1)
        self._lbw = np.concatenate([np.full(self._nX, -np.inf), np.full(N, -self.u_max)])
        self._ubw = np.concatenate([np.full(self._nX, np.inf), np.full(N, self.u_max)])
        self._ng = 4 * (N + 1)

    def reset(self) -> None:
        self._w0: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None
        self.u_prev = 0.0
        self._plan: np.ndarray | None = None
        self._age = 0

    def _guess(self, X, x_d) -> np.ndarray:
        N = self.settings.horizon
        if self._w0 is None:  # cold: hold the state, zero input
            return np.concatenate([np.tile(np.asarray(X, float), N + 1), np.zeros(N)])
        Xs = self._w0[: self._nX].reshape(N + 1, 4)
        Us = self._w0[self._nX:]
        Xs = np.vstack([Xs[1:], Xs[-1:]])  # shift by one step
        Us = np.concatenate([Us[1:], Us[-1:]])
        Xs[0] = X
        return np.concatenate([Xs.ravel(), Us])

    def step(self, X, x_d: float) -> Decision:
        t0 = time.perf_counter()
        X = np.asarray(X, dtype=float)
        par = np.concatenate([X, [x_d, self.u_prev]])
        kw = {}
        if self._lam_g is not None:
            kw = {"lam_g0": self._lam_g, "lam_x0": self._lam_x}
        sol = self.solver(x0=self._guess(X, x_d), p=par, lbx=self._lbw, ubx=self._ubw, lbg=0, ubg=0, **kw)
        st = self.solver.stats()
        ok = bool(st["success"])
        w = np.asarray(sol["x"]).ravel()
        if ok and np.all(np.isfinite(w)):
            self._w0, self._lam_g, self._lam_x = w, np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel()
            self._plan, self._age = w[self._nX:], 0
            u, status, fb = float(w[self._nX]), st["return_status"], False
        else:
            self._age += 1
            plan = self._plan
            u = float(plan[self._age]) if plan is not None and self._age < len(plan) else 0.0
            status, fb = f"fallback: {st['return_status']}", True
            self._w0 = self._lam_g = self._lam_x = None
        u = max(-self.u_max, min(self.u_max, u))
        self.u_prev = u
        return Decision(u, {"controller": 0, "x_target": float(x_d), "nlp_status": status,
                            "solve_time": time.perf_counter() - t0, "nlp_iter": int(st.get("iter_count", 0)),
                            "fallback": fb})

    def info(self) -> dict:
        s = self.settings
        return {"Ts": s.Ts, "horizon": s.horizon, "weights": {"w_x": s.w_x, "w_theta": s.w_theta, "w_xdot": s.w_xdot,
                "w_thetadot": s.w_thetadot, "w_u": s.w_u, "w_du": s.w_du}}
