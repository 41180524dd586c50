"""Fast and robust at once: the planned moves of ``tracking`` for the plant as it is estimated in
the loop, left through the TV-LQR's funnel, and caught by a swing-up controller built for the same
estimate (its GSMPC bank balances; its pump recovers a fallen pole).

Per control step (docs/robustness.md, "The robust controller"):

1. **Adapt.** The momentum balance of the last period updates the estimate of M, eta and the
   disturbance bias (``gsmpc.control.adaptation.ParameterRLS``). Once it is trusted and off the
   catcher's model by more than one grid step, the catcher is rebuilt for it (cached per grid point).
2. **Plan.** A new step target from near rest is planned rest-to-rest for the current model (the
   on-disk plan cache, by parameters) and tracked by its TV-LQR. ``replan_step`` periods into the
   move (0.06 s at Ts = 0.02 s) the estimate already knows M and eta within a few per cent; if it
   differs from the plan's model by more than ``replan_tolerance``, the rest of the move is
   planned again from the state reached, for the estimate (``plan_move`` from a moving start,
   warm-started from the rest of the old plan).
3. **Funnel.** While tracking, V = e' P_k e is the TV-LQR's own cost-to-go of the plan error e at
   step k. When V exceeds ``funnel_level`` the plan is left, and the catcher takes over in its
   catch mode (bumpless); it pumps if the pole falls. A plan that ends hands over the same way.

The catcher is ``SwingUp`` with this controller's GSMPC settings (``mpc``, governor, model) for
the estimated parameters: from a start far from upright (the region of attraction over the whole
circle) it is the swing-up controller from the first step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.params import PARAMS, Params
from .adaptation import AdaptationSettings, ParameterRLS
from .base import Controller, ControllerConfig, Decision
from .plan_worker import Pending
from .swingup import SwingUp, SwingUpSettings
from .tracking import TrackingGains, TrackingSettings, tracking_gains
from .trajectory import PlanCache, PlanError, PlanSettings, plan_move

__all__ = ["RobustSettings", "Robust", "ROBUST_FIELDS", "PLAN_INDEX"]

#: The ``controller`` index while a plan is tracked; the catcher's (SwingUp's) index i is 1 + i.
PLAN_INDEX = 0


@dataclass(frozen=True)
class RobustSettings:
    """Tuning of the robust controller (none of it is the paper's). Units in brackets.

    plan            PlanSettings of the moves (as ``tracking``'s; its Ts is replaced by the controller's)
    q, r            TV-LQR weights on the plan error and on u (``tracking``'s)
    funnel_level    leave the plan when the TV-LQR's cost-to-go of the error exceeds this
    replan_step     the period of a move at which the estimate decides a re-plan
    replan_tolerance  re-plan when the estimated M or eta differs from the plan's by more than this
                    (relative)
    replan_iterations IPOPT's cap on each solve of a re-plan: a feasible re-plan converges in
                    tens of iterations from the old plan; an infeasible one is given up quickly
    replan_theta_limit  when the re-plan within plan.theta_limit is infeasible (a plant that swung
                    the pole farther in the first periods than the model would), it is tried again
                    with |theta| <= this [rad]: 80 deg, 10 below the study's fall line
    rest_speed, rest_theta  a new target is planned only from near rest (``tracking``'s gates)
    planning, plan_latency  how a cold plan for a new target is made (``tracking``'s): "inline" (the
                    step waits for IPOPT, the default) or "background" (beside the loop, while the
                    catcher holds the start). A re-plan is always inline: joined even 0.06 s later
                    than it was asked for, from where the old plan takes the cart by then, it was
                    infeasible on the 20 m move at M x 1.19 and the pole fell (docs/realtime.md)
    adaptation      AdaptationSettings of the estimate of M and eta
    catcher         SwingUpSettings of the catcher (its GSMPC bank; the pump for a fallen pole)

    Why these values: docs/robustness.md ("The robust controller") has the measurements.
    """

    plan: PlanSettings = field(default_factory=PlanSettings)
    q: tuple[float, float, float, float] = (100.0, 1.0, 100.0, 1.0)
    r: float = 1e-3  # [1/N^2]
    funnel_level: float = 1000.0
    replan_step: int = 3
    replan_tolerance: float = 0.03
    replan_iterations: int = 200
    replan_theta_limit: float = math.radians(80.0)  # [rad]
    rest_speed: float = 0.05  # [m/s]
    rest_theta: float = math.radians(1.0)  # [rad]
    adaptation: AdaptationSettings = field(default_factory=AdaptationSettings)
    catcher: SwingUpSettings = field(default_factory=SwingUpSettings)
    planning: str = "inline"
    plan_latency: float | None = None  # [s]

    def __post_init__(self) -> None:
        TrackingSettings(planning=self.planning, plan_latency=self.plan_latency)  # the same checks
        for name in ("funnel_level", "replan_tolerance", "r", "rest_speed", "rest_theta"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"RobustSettings.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.replan_theta_limit, (int, float)) and 0 < self.replan_theta_limit < math.pi / 2):
            raise ValueError(f"RobustSettings.replan_theta_limit must be in (0, pi/2) [rad], got {self.replan_theta_limit!r}")
        for name in ("replan_step", "replan_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"RobustSettings.{name} must be an integer >= 1, got {v!r}")
        if len(self.q) != 4 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in self.q):
            raise ValueError(f"RobustSettings.q must be four finite numbers >= 0, got {self.q!r}")


ROBUST_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("mode", "", "string", "'plan' while a plan is tracked, 'wait' while the catcher holds the start for a "
                                "plan computed beside the loop, else the catcher's mode ('catch', 'pump', 'plan')"),
    Field("plan_step", "", "integer", "step k of the plan being tracked (-1 otherwise)"),
    Field("x_target", "m", "number", "the plan's x_ref(t), or the catcher's target"),
    Field("funnel", "", "number", "V = e' P_k e along the plan, or the catcher's upright funnel"),
    Field("M_hat", "kg", "number", "the estimated cart mass"),
    Field("eta_hat", "kg/s", "number", "the estimated friction"),
    Field("d_hat", "N", "number", "the estimated disturbance bias f_m + f_M"),
    Field("M_model", "kg", "number", "the cart mass the plan and the catcher are built for"),
    Field("eta_model", "kg/s", "number", "the friction the plan and the catcher are built for"),
    Field("theta_i", "rad", "number", "operating angle of the catcher's active MPC (nan otherwise)"),
    Field("qp_status", "", "string", "the catcher's QP status, or the mode"),
    Field("solve_time", "s", "number", "wall time of the controller step (planning excluded)", wall_clock=True),
    Field("qp_iter", "", "integer", "the catcher's QP iterations (0 otherwise)"),
    Field("fallback", "", "boolean", "true when u is not this step's QP solution (GSMPC)"),
    Field("plan_time", "s", "number", "wall time spent planning and building in this step", wall_clock=True),
)


#: The catcher's own step, behind no second argument check (``Robust.step`` checked them).
_CATCH_STEP = getattr(SwingUp.step, "__wrapped__", SwingUp.step)


def _differs(a: Params, b: Params, tol: float) -> bool:
    return abs(a.M / b.M - 1.0) > tol or abs(a.eta / b.eta - 1.0) > tol


class Robust(Controller):
    """Adapt, plan, leave through the funnel, catch (module docstring). The estimated input
    disturbances d go to the catcher's GSMPC."""

    FIELDS = ROBUST_FIELDS
    USES_DISTURBANCE = True
    ESTIMATOR = "ekf"  # as tracking's: the plan swings the pole to 55 deg (docs/estimation.md)
    SETTINGS = RobustSettings

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS, cache: PlanCache | None = None):
        super().__init__(config, p)
        s = self.config.settings
        self.Ts = self.config.mpc.Ts
        if s.plan.Ts != self.Ts or s.catcher.plan.Ts != self.Ts:  # the logs record the Ts each part runs at
            s = replace(s, plan=replace(s.plan, Ts=self.Ts), catcher=replace(s.catcher, plan=replace(s.catcher.plan, Ts=self.Ts)))
            self.config = replace(self.config, settings=s)
        self.settings = s
        self.u_max = self.config.mpc.u_max
        self.cache = cache if cache is not None else PlanCache()
        self.rls = ParameterRLS(self.Ts, p, s.adaptation)
        self._positions = s.adaptation.signal == "positions"
        self._tracking = TrackingSettings(plan=s.plan, q=s.q, r=s.r)
        self._catchers: dict[Params, SwingUp] = {}
        self._gains: dict[tuple[float, Params], TrackingGains] = {}
        self.plan_times: list[tuple[str, float]] = []  # (what, wall time [s]) of each plan or bank built
        self.reset()

    # -- the parts ------------------------------------------------------------------------------

    def catcher_for(self, p: Params) -> SwingUp:
        c = self._catchers.get(p)
        if c is None:
            t0 = time.perf_counter()
            cfg = replace(self.config, kind="swingup", settings=self.settings.catcher)
            c = self._catchers[p] = SwingUp(cfg, p)
            self._built(f"catcher M={p.M:.3f} eta={p.eta:.3f}", t0)
        return c

    def gains_for(self, distance: float, p: Params, book: bool = True) -> TrackingGains:
        """A rest-to-rest move for the model p (memory, the disk cache, the planner); ``book``: its
        time is this step's planning time (not when it is computed beside the loop)."""
        key = (distance, p)
        g = self._gains.get(key)
        if g is None:
            t0 = time.perf_counter()
            plan = self.cache.get(distance, p, self.settings.plan)
            g = self._gains[key] = tracking_gains(plan, self._tracking, p)
            self._built(f"plan {distance:g} m", t0, book)
        return g

    def _known(self, distance: float, p: Params) -> bool:
        """The move's plan is in memory or on disk (no planner needed)."""
        return (distance, p) in self._gains or self.cache.holds(distance, p, self.settings.plan)

    def _built(self, what: str, t0: float, book: bool = True) -> None:
        """Record a build (a plan, its gains, a catcher); ``book``: as this step's planning time."""
        dt = time.perf_counter() - t0
        self.plan_times.append((what, dt))
        if book:
            self._planning += dt

    def reset(self) -> None:
        self._planning = 0.0
        self._paced = 0.0
        self.rls.reset()
        self.model = self.params
        self.catcher = self.catcher_for(self.model)
        self.catcher.reset()
        self.mode = "catch"  # "plan" or "catch" (the catcher decides its own modes)
        self._target: float | None = None
        self._track: TrackingGains | None = None
        self._x0, self._k = 0.0, 0
        self._replanned = False
        self._pending: Pending | None = None  # a new target's plan computed beside the loop
        self._X_prev: tuple[float, float, float, float] | None = None  # the state a period ago ...
        self._X_prev2: tuple[float, float, float, float] | None = None  # ... and two, with its input
        self._u_prev2 = 0.0
        self.u_prev = 0.0
        self._u_fb = 0.0

    def _replan(self, X) -> str:
        """Plan the rest of the move from X for the estimate; the event's text."""
        tr, k = self._track, self._k
        p = self.rls.params()
        start = np.array([0.0, X[1], X[2], X[3]])
        here = float(X[0]) - self._x0  # where the cart is on the old plan's axis
        rest = (tr.plan.t[k:] - tr.plan.t[k], tr.plan.X[k:] - np.array([here, 0.0, 0.0, 0.0]), tr.plan.u[k:])
        distance = float(tr.plan.distance) - here
        s = self.settings
        wide = replace(s.plan, theta_limit=s.replan_theta_limit)
        plan = None
        t0 = time.perf_counter()
        for settings in (s.plan, wide):  # the pole may already lean more than a plan from rest would let it
            try:
                plan = plan_move(distance, p, settings, start=start, guess=rest, max_iter=s.replan_iterations)
                break
            except PlanError as e:
                why = str(e)
        self._built(f"re-plan {distance:g} m", t0)
        if plan is None:
            return f"no re-plan for M = {p.M:.3f} kg, eta = {p.eta:.3f} kg/s ({why[:80]}); tracking on"
        self._track = tracking_gains(plan, self._tracking, p)
        self._x0, self._k = float(X[0]), 0
        self.model = p
        return f"re-planned for M = {p.M:.3f} kg, eta = {p.eta:.3f} kg/s ({plan.duration:.2f} s to go)"

    def _plan_target(self, x: float, x_d: float) -> None:
        """A new target from rest: its plan for the model, now or beside the loop (mode "wait":
        the catcher holds x meanwhile)."""
        distance, model = round(float(x_d - x), 9), self.model
        self._x0, self._k = x, 0
        self._replanned = False
        if self.settings.planning == "inline" or self._known(distance, model):
            self._track = self.gains_for(distance, model)
            self.mode = "plan"
            return
        self._track, self.mode = None, "wait"
        self._pending = Pending(lambda: self.gains_for(distance, model, book=False), self.Ts, self.settings.plan_latency)

    def _poll(self) -> str | None:
        """One more period of the plan computed beside the loop; once it may be used, it is tracked
        from the start the catcher held (the event's text)."""
        pend = self._pending
        pend.tick()
        paced = pend.paced
        ready = pend.ready()
        self._paced += pend.paced - paced  # this step's wait for the wall clock, left out of its time
        if not ready:
            return None
        self._planning += pend.stall  # past a fixed latency the loop waited for it (0 otherwise)
        self._pending = None
        self._track, self._k, self.mode = pend.result(), 0, "plan"
        return f"plan ready after {pend.steps * self.Ts:.2f} s (computed beside the loop in {pend.wall:.2f} s)"

    def _adapt_catcher(self) -> str | None:
        """Swap in the catcher for the estimate when it is trusted and a grid step away."""
        if self.mode == "plan" or not self.rls.trusted or self.catcher.mode == "plan":
            return None  # the catcher is rebuilt when it is needed, not while a plan is tracked
        M, eta, _ = self.rls.raw()
        c, q = self.catcher.params, self.settings.adaptation.quantum
        if abs(M / c.M - 1.0) <= q and abs(eta / c.eta - 1.0) <= q:  # within a grid step (hysteresis)
            return None
        p = self.rls.params()
        if p == c:
            return None
        old = self.catcher
        self.catcher = self.catcher_for(p)
        self.catcher.take_over(old.u_prev, old.mode if old.mode in ("catch", "pump") else None)
        self.model = p
        return f"catcher for M = {p.M:.3f} kg, eta = {p.eta:.3f} kg/s"

    def _leave_plan(self, why: str) -> str:
        spent = self._track is not None and self._k >= self._track.plan.n
        self._track = None
        self._pending = None  # a plan still computed beside the loop is left to finish, unused
        self.mode = "catch"
        self.catcher.take_over(self._u_fb if spent else self.u_prev, "catch")
        text = f"plan -> catcher ({why})"
        swap = self._adapt_catcher()  # built for the estimate at hand-over
        return f"{text}; {swap}" if swap else text

    # -- the step -------------------------------------------------------------------------------

    def step(self, X, x_d: float, d=None) -> Decision:
        t0 = time.perf_counter()
        x, xd, th, thd = X.tolist() if type(X) is np.ndarray else map(float, X)
        now = (x, xd, th, thd)
        if self._X_prev is not None:
            if self._positions:
                if self._X_prev2 is not None:
                    self.rls.update_positions(self._X_prev2, self._u_prev2, self._X_prev, self.u_prev, now)
            else:
                self.rls.update(self._X_prev, self.u_prev, now)
        self._X_prev2, self._u_prev2, self._X_prev = self._X_prev, self.u_prev, now
        s = self.settings
        events = []
        self._planning = 0.0  # the builds of this step (``_built``)
        self._paced = 0.0  # the wait for the wall clock of a plan beside the loop (``_poll``)
        if x_d != self._target:
            self._target = x_d
            self._pending = None  # a plan still computed beside the loop is for the old target: left
            if abs(xd) <= s.rest_speed and abs(th) <= s.rest_theta and abs(x_d - x) > 1e-9:
                self._plan_target(x, x_d)
            elif self.mode in ("plan", "wait"):
                events.append(self._leave_plan("a new target away from rest"))
        elif self._pending is not None:
            ev = self._poll()
            if ev:
                events.append(ev)
        if self.mode == "wait":  # the catcher holds the start until the plan may be used
            return self._catch(X, self._x0, d, t0, events, "wait")
        ev = self._adapt_catcher()
        if ev:
            events.append(ev)
        if self.mode == "plan" and self._k == s.replan_step and not self._replanned:  # once a move
            self._replanned = True
            if _differs(self.rls.params(), self.model, s.replan_tolerance):
                events.append(self._replan((x, xd, th, thd)))
        if self.mode == "plan":
            tr, k = self._track, self._k
            if k >= tr.plan.n:
                events.append(self._leave_plan("the plan is spent"))
            else:
                Xr = tr.plan.X[k]
                e = np.array([x - self._x0 - Xr[0], xd - Xr[1], th - Xr[2], thd - Xr[3]])
                V = float(e @ tr.P[k] @ e)
                if V > s.funnel_level and k >= s.replan_step:  # before it, the move is not yet identified
                    events.append(self._leave_plan(f"V = {V:.0f} left the funnel at step {k}"))
                else:
                    u_ff = float(tr.plan.u[k])
                    u = max(-self.u_max, min(self.u_max, u_ff - float(tr.K[k] @ e)))
                    self._k = k + 1
                    self.u_prev, self._u_fb = u, u - u_ff
                    return Decision(u, self._diag(PLAN_INDEX, "plan", k, self._x0 + float(Xr[0]), V, math.nan,
                                                  "plan", 0, False, t0), "; ".join(events) or None)
        return self._catch(X, x_d, d, t0, events)

    def _catch(self, X, x_d: float, d, t0: float, events: list, mode: str | None = None) -> Decision:
        """The catcher's step toward x_d, reported as this controller's (``mode``: the catcher's own)."""
        before = len(self.catcher.plan_times)
        dec = _CATCH_STEP(self.catcher, X, x_d, d)
        self._planning += sum(dt for _, dt in self.catcher.plan_times[before:])  # its planned swing-up
        self.u_prev = dec.u
        g = dec.diagnostics
        if dec.event:
            events.append(dec.event)
        return Decision(dec.u, self._diag(1 + g["controller"], mode or g["mode"], -1, g["x_target"], g["funnel"],
                                          g["theta_i"], g["qp_status"], g["qp_iter"], g["fallback"], t0),
                        "; ".join(events) or None)

    def _diag(self, index, mode, k, x_target, V, theta_i, status, iters, fallback, t0) -> dict:
        planning = self._planning
        M, eta, dh = self.rls.raw()
        return {"controller": index, "mode": mode, "plan_step": k, "x_target": x_target, "funnel": V,
                "M_hat": M, "eta_hat": eta, "d_hat": dh, "M_model": self.model.M, "eta_model": self.model.eta,
                "theta_i": theta_i, "qp_status": status, "solve_time": time.perf_counter() - t0 - planning - self._paced,
                "qp_iter": iters, "fallback": fallback, "plan_time": planning}

    def info(self) -> dict:
        s = self.settings
        return {"operating_angles": self.catcher.info().get("operating_angles"), "plan_index": PLAN_INDEX,
                "funnel_level": s.funnel_level, "replan_step": s.replan_step,
                "replan_tolerance": s.replan_tolerance, "force_reserve": s.plan.force_reserve}
