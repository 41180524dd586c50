"""A planned-move controller: a near-time-optimal plan per step target, tracked by a time-varying
LQR, handed over to the paper's GSMPC when the plan is spent or the state is far from it."""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.dynamics import jacobians, jacobians_along
from ..model.linearize import zoh_series
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .gsmpc import GSMPC
from .plan_worker import PLANNING_MODES, Pending
from .riccati import dlqr, tv_riccati
from .trajectory import Plan, PlanCache, PlanSettings

__all__ = ["TrackingSettings", "Tracking", "TRACKING_FIELDS", "TrackingGains", "tracking_gains", "upright_cost_to_go",
           "TRACKER"]

#: The ``controller`` index while the plan is tracked; GSMPC's MPC i is reported as 1 + i.
TRACKER = 0


@dataclass(frozen=True)
class TrackingSettings:
    """Tuning of the plan tracker (none of it is the paper's).

    plan            PlanSettings of the planner (its Ts is replaced by the controller's)
    q               TV-LQR state weights on the plan error [x, x_dot, theta, theta_dot]
                    [1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2]
    r               TV-LQR input weight [1/N^2]
    max_x_error     hand over to GSMPC when |x - x_ref| exceeds this [m] ...
    max_theta_error ... or |theta - theta_ref| exceeds this [rad]
    rest_speed      a new step target is planned only from near rest: |x_dot| below this [m/s] ...
    rest_theta      ... and |theta| below this [rad]; otherwise GSMPC takes the step
    planning        how a plan that is neither in memory nor on disk is made: "inline" (the step
                    that needs it waits for IPOPT: a run's result does not depend on the machine,
                    the study's default) or "background" (it is computed beside the loop while
                    GSMPC holds the cart where the step target came; the tracker takes over from
                    there when it is ready: ``gsmpc.control.plan_worker``)
    plan_latency    with "background": the simulated time [s] a cold plan is taken to need (a
                    reproducible run; the loop stalls only if the plan is slower); None: its own
                    wall time, as on a real-time loop

    Why these values: q and r are a first choice, not tuned further because they met every goal:
    heavy weights on position and angle, light ones on the rates, r = 1e-3 as the LQR baseline's.
    With +-10 % on M, m and eta (the study's robustness goal) they keep the 20 m move within
    0.09 m and 1.4 deg of the plan with the 10 N force reserve. The hand-over thresholds are far above the largest tracking
    error of the 24 cases and of +-10 % on M, m, eta (1.4 deg, 0.09 m), so they fire only on a
    real departure. They are wide because GSMPC is the worse catcher mid-move: a 40 N, 0.2 s shove
    on the cart 0.1 s into the 1 m move left the plan by 15 deg, and GSMPC, handed a cart at 6 m/s
    and a pole at -26 deg, dropped it; with 60 deg the TV-LQR kept it and absorbed a 60 N shove
    too. The same shoves at speed on the 20 m move (90 N of 100 N in use) drop the pole either way.
    """

    plan: PlanSettings = field(default_factory=PlanSettings)
    q: tuple[float, float, float, float] = (100.0, 1.0, 100.0, 1.0)
    r: float = 1e-3  # [1/N^2]
    max_x_error: float = 1.0  # [m]
    max_theta_error: float = math.radians(60.0)  # [rad]
    rest_speed: float = 0.05  # [m/s]
    rest_theta: float = math.radians(1.0)  # [rad]
    planning: str = "inline"
    plan_latency: float | None = None  # [s]

    def __post_init__(self):
        if self.planning not in PLANNING_MODES:
            raise ValueError(f"TrackingSettings.planning must be one of {', '.join(map(repr, PLANNING_MODES))}, "
                             f"got {self.planning!r}")
        if self.plan_latency is not None and not (isinstance(self.plan_latency, (int, float))
                                                  and math.isfinite(self.plan_latency) and self.plan_latency >= 0):
            raise ValueError(f"TrackingSettings.plan_latency must be None (the plan's wall time) or >= 0 [s], "
                             f"got {self.plan_latency!r}")


@dataclass(frozen=True)
class TrackingGains:
    """The plan with its time-varying LQR: u_k = u_ff_k - K_k (X - X_ref_k) for k < n, and the
    LQR's cost-to-go e' P_k e of an error e at step k (the funnel of ``gsmpc.control.robust``)."""

    plan: Plan
    K: np.ndarray  # (n, 4)
    P: np.ndarray | None = None  # (n, 4, 4)


@functools.lru_cache(maxsize=64)
def upright_cost_to_go(p: Params, Ts: float, q: tuple, r: float) -> np.ndarray:
    """The upright LQR's DARE cost-to-go P for (p, Ts, q, r): the TV-LQR's terminal cost, solved
    once per process and model (a DARE costs milliseconds; a plan's recursion reuses it). Read-only."""
    A0, B0 = jacobians(np.zeros(4), np.zeros(3), p)
    Ad, Bd = zoh_series(A0, B0[:, :1], Ts)
    _, P = dlqr(Ad, Bd, np.diag(q), np.array([[r]]))
    P.setflags(write=False)
    return P


def tracking_gains(plan: Plan, s: TrackingSettings = TrackingSettings(), p: Params = PARAMS) -> TrackingGains:
    """TV-LQR along the plan: the ZOH of eq. 14's Jacobians at each planned (X_k, u_k), and the
    backward Riccati recursion from the upright LQR's P at the target. Every gain is the LQR of its
    own model along the move: no single prestabilizing gain is used anywhere on it."""
    Q = np.diag(s.q)
    P = upright_cost_to_go(p, plan.Ts, tuple(s.q), float(s.r))
    U = np.zeros((plan.n, 3))
    U[:, 0] = plan.u
    A, B = jacobians_along(plan.X[:plan.n], U, p)  # every step's model at once
    Ads, Bds = zoh_series(A, B[:, :, :1], plan.Ts)
    K, Ps = tv_riccati(Ads, Bds[:, :, 0], Q, float(s.r), P)
    return TrackingGains(plan, K, Ps)


TRACKING_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("mode", "", "string", "'plan' while the plan is tracked, 'gsmpc' after the hand-over, 'wait' while "
                                "GSMPC holds the start for a plan computed beside the loop"),
    Field("plan_step", "", "integer", "step k of the plan being tracked (-1 after the hand-over)"),
    Field("x_target", "m", "number", "the plan's x_ref(t), or GSMPC's governed target"),
    Field("theta_ref", "rad", "number", "the plan's theta_ref(t) (0 after the hand-over)"),
    Field("u_ff", "N", "number", "the plan's feedforward input (0 after the hand-over)"),
    Field("theta_i", "rad", "number", "operating angle of GSMPC's active MPC (nan while tracking)"),
    Field("qp_status", "", "string", "GSMPC's QP status, or 'plan' while tracking"),
    Field("solve_time", "s", "number", "wall time of the controller step (planning excluded)", wall_clock=True),
    Field("qp_iter", "", "integer", "GSMPC's QP iterations (0 while tracking)"),
    Field("fallback", "", "boolean", "true when u is not this step's QP solution (GSMPC)"),
    Field("plan_time", "s", "number", "wall time spent planning in this step (cache lookup included)",
          wall_clock=True),
)


class Tracking(Controller):
    """Plan (through the on-disk cache) at each new step target, track with the TV-LQR, and hand
    over to GSMPC (the same config's bank) when the plan is spent or the error passes the
    TrackingSettings thresholds. The hand-over is bumpless: GSMPC's Δu cost starts from the last
    applied input. Plans and gains are also kept in memory per distance. The estimated input
    disturbances d go to GSMPC, which predicts with them (offset-free at rest); the plan's TV-LQR
    meets a push as it meets any other error. Its default estimator is the EKF (``ESTIMATOR``)."""

    FIELDS = TRACKING_FIELDS
    USES_DISTURBANCE = True
    # The plan swings the pole to 55 deg at 4 m/s, where the scheduled linear models predict
    # badly: with encoders the scheduled Kalman filter lost every 20 m and 40 m move (the pole
    # fell), the EKF on eq. 14 kept them all (docs/estimation.md).
    ESTIMATOR = "ekf"
    SETTINGS = TrackingSettings

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS,
                 settings: TrackingSettings | None = None, cache: PlanCache | None = None):
        super().__init__(config, p, settings)
        settings = self.config.settings
        self.Ts = self.config.mpc.Ts
        plan = settings.plan if settings.plan.Ts == self.Ts else \
            PlanSettings(**{**settings.plan.__dict__, "Ts": self.Ts})
        self.settings = TrackingSettings(**{**settings.__dict__, "plan": plan})
        if self.settings != self.config.settings:  # the logs record the plan's Ts as it runs: the controller's
            self.config = replace(self.config, settings=self.settings)
        self.cache = cache if cache is not None else PlanCache()
        self.gsmpc = GSMPC(self.config, p)
        self.u_max = self.config.mpc.u_max
        self._gains: dict[float, TrackingGains] = {}
        self.plan_times: list[tuple[float, float, bool]] = []  # (distance, wall time [s], from disk)
        self.reset()

    def reset(self) -> None:
        self.gsmpc.reset()
        self._pending: Pending | None = None  # a plan being computed beside the loop (left to finish)
        self._target: float | None = None
        self._track: TrackingGains | None = None
        self._x0 = 0.0
        self._k = 0
        self.u_prev = 0.0
        self._u_fb = 0.0  # the feedback part of the last tracked input [N]

    def gains_for(self, distance: float) -> TrackingGains:
        """The plan and gains of a move (memory, then the disk cache, then the planner)."""
        g = self._gains.get(distance)
        if g is None:
            t0 = time.perf_counter()
            plan = self.cache.get(distance, self.params, self.settings.plan)
            g = self._gains[distance] = tracking_gains(plan, self.settings, self.params)
            self.plan_times.append((distance, time.perf_counter() - t0, plan.cached))
        return g

    def _known(self, distance: float) -> bool:
        """The move's plan is in memory or on disk (no planner needed)."""
        return distance in self._gains or self.cache.holds(distance, self.params, self.settings.plan)

    def _new_target(self, X, x_d: float) -> float:
        """A new step target: plan it if the plant is near rest (beside the loop when asked and the
        plan is not known). Returns the planning time of this step [s]."""
        self._target = x_d
        self._track = None
        self._pending = None
        s = self.settings
        if abs(X[1]) > s.rest_speed or abs(X[2]) > s.rest_theta:
            return 0.0
        t0 = time.perf_counter()
        distance = round(float(x_d - X[0]), 9)
        self._x0, self._k = float(X[0]), 0
        if s.planning == "background" and not self._known(distance):
            self._pending = Pending(lambda: self.gains_for(distance), self.Ts, s.plan_latency)
        else:
            self._track = self.gains_for(distance)
        return time.perf_counter() - t0

    def _plan_ready(self) -> str | None:
        """One more period of the pending plan; when it may be used, track it from the start it
        was asked at (the tracker's first error is where GSMPC held the cart). Returns the
        event, or None while it is pending."""
        pend = self._pending
        pend.tick()
        if not pend.ready():
            return None
        self._pending = None
        self._track, self._k = pend.result(), 0
        return f"plan ready after {pend.steps * self.Ts:.2f} s (computed beside the loop in {pend.wall:.2f} s)"

    def step(self, X, x_d: float, d=None) -> Decision:
        new = x_d != self._target
        plan_time = self._new_target(X, x_d) if new else 0.0
        event = None
        pend = self._pending
        if pend is not None and not new:  # before the step's clock: the simulated clock's pace is not its time
            event = self._plan_ready()
            plan_time += pend.stall  # past a fixed latency the loop waited (0 until then): planning time
        t0 = time.perf_counter()
        if self._pending is not None:  # a plan computed beside the loop: GSMPC holds the start until it may be used
            why = f"planning the {self._target - self._x0:g} m move beside the loop" if new else None
            return self._gsmpc(X, self._x0, d, t0, plan_time, "wait", why)
        tr, k = self._track, self._k
        if tr is not None and k < tr.plan.n:
            Xr = tr.plan.X[k]
            e0, e1, e2, e3 = X[0] - self._x0 - Xr[0], X[1] - Xr[1], X[2] - Xr[2], X[3] - Xr[3]
            s = self.settings
            if abs(e0) <= s.max_x_error and abs(e2) <= s.max_theta_error:
                K = tr.K[k]
                u_ff = float(tr.plan.u[k])
                u = u_ff - (K[0] * e0 + K[1] * e1 + K[2] * e2 + K[3] * e3)
                u = max(-self.u_max, min(self.u_max, u))
                self._k = k + 1
                self.u_prev = u
                self._u_fb = u - u_ff
                return Decision(u, {"controller": TRACKER, "mode": "plan", "plan_step": k,
                                    "x_target": self._x0 + float(Xr[0]), "theta_ref": float(Xr[2]),
                                    "u_ff": u_ff, "theta_i": math.nan, "qp_status": "plan",
                                    "solve_time": time.perf_counter() - t0, "qp_iter": 0, "fallback": False,
                                    "plan_time": plan_time}, event)
        if tr is not None:  # hand over
            why = "the plan is spent" if k >= tr.plan.n else f"the state left the plan at step {k}"
            event = "; ".join(e for e in (event, f"tracking -> GSMPC ({why})") if e)  # a plan ready too late
            self._track = None
            # Bumpless: GSMPC's Δu cost starts from the input the tracker would apply now. Mid-
            # plan that is the last applied u; at the plan's end the feedforward has ended (the
            # planned input after the move is 0), so it is the last feedback part.
            self.gsmpc.u_prev = self._u_fb if k >= tr.plan.n else self.u_prev
        return self._gsmpc(X, x_d, d, t0, plan_time, "gsmpc", event)

    def _gsmpc(self, X, target: float, d, t0: float, plan_time: float, mode: str, event: str | None = None) -> Decision:
        """GSMPC's step toward ``target``, reported in this controller's fields."""
        dec = self.gsmpc.step(X, target, d)
        self.u_prev = dec.u
        g = dec.diagnostics
        diag = {"controller": 1 + g["controller"], "mode": mode, "plan_step": -1, "x_target": g["x_target"],
                "theta_ref": 0.0, "u_ff": 0.0, "theta_i": g["theta_i"], "qp_status": g["qp_status"],
                "solve_time": time.perf_counter() - t0, "qp_iter": g["qp_iter"], "fallback": g["fallback"],
                "plan_time": plan_time}
        return Decision(dec.u, diag, event or dec.event)

    def info(self) -> dict:
        s = self.settings
        return {"operating_angles": self.gsmpc.info()["operating_angles"], "tracker_index": TRACKER,
                "force_reserve": s.plan.force_reserve, "theta_limit": s.plan.theta_limit, "q": list(s.q), "r": s.r,
                "max_x_error": s.max_x_error, "max_theta_error": s.max_theta_error}
