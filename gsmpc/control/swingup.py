"""Swing-up from any state: an energy pump that brings the pole up, caught by the GSMPC bank.

The pole's energy about its pivot, zero upright (docs/conventions.md §3: a point mass, pivot
acceleration x_ddot):

    E = m l^2 theta_dot^2 / 2 + m g l (cos theta - 1),    dE/dt = m l cos(theta) theta_dot x_ddot

so a cart acceleration of the sign of theta_dot cos(theta) adds energy and the opposite sign
takes it away, whatever the pole's angle (Astrom and Furuta's swing-up). The pump asks for

    a = sat(k_E (E_0 - E) sgn(theta_dot cos theta), a_max) - sat(k_x sat(x - x_d, x_sat) + k_v x_dot, a_x)

(``SwingUpSettings``: E_0 the upright energy plus a margin, the cart held near x_d) and turns it
into a force by eq. 14 (u = D a + eta x_dot + m l theta_dot^2 sin - m g sin cos), saturated at
u_max. The catcher (the GSMPC bank, or the LQR: ``catcher``) takes over when the state enters
the funnel of the upright LQR, V = e' P e <= ``catch_level`` with e = [0, x_dot, theta, theta_dot]
and P the LQR's cost-to-go (the cart position is the catcher's, behind its governor), and hands
back to the pump when V > ``release_level`` (hysteresis). A state that starts in the funnel is the
catcher's from the first step: on the paper's cases this controller is the GSMPC.

From hanging at rest (``planned``), a near-time-optimal swing-up to upright rest at x_d is planned
(``gsmpc.control.swingup_plan``) and tracked by a time-varying LQR, as ``tracking`` tracks its
moves; the pump takes over if the state leaves the plan, and the catcher at its end.

Angles: theta and theta + 2 pi are the same pole. The pump needs only sin and cos; the funnel, the
plan's error and the catcher see theta wrapped into [-pi, pi] (the catcher's reference is theta =
0, and the schedule's nearest operating angle is only meaningful there). An angle already in
[-pi, pi] is passed on untouched, bit for bit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..model.angles import wrap_angle
from ..model.fields import CONTROLLER_FIELD, Field
from ..model.linearize import linearize
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .gsmpc import GSMPC
from .lqr import LQR, LQR_R, LQRSettings
from .riccati import dlqr
from .swingup_plan import SwingUpPlanSettings, plan_swingup
from .tracking import TrackingSettings, tracking_gains
from .trajectory import PlanError

__all__ = ["SwingUpSettings", "SwingUp", "SWINGUP_FIELDS", "CATCHERS", "PUMP", "PLAN", "wrap_angle",
           "pole_energy"]

#: The ``controller`` index while pumping, while tracking the plan; the catcher's law i is 2 + i.
PUMP, PLAN = 0, 1
#: The catchers a swing-up can hand over to.
CATCHERS = ("gsmpc", "lqr")


def pole_energy(theta: float, theta_dot: float, p: Params = PARAMS) -> float:
    """E [J] of the pole about its pivot: 0 upright at rest, -2 m g l hanging at rest."""
    return 0.5 * p.m * p.l * p.l * theta_dot * theta_dot + p.m * p.g * p.l * (math.cos(theta) - 1.0)


@dataclass(frozen=True)
class SwingUpSettings:
    """Tuning of the swing-up (none of it is the paper's; the catcher is the config's GSMPC bank,
    with every GSMPC setting, or the LQR). Units in brackets; the reasons below.

    catcher         who balances once the pole is up: "gsmpc" (the bank) or "lqr"
    energy_gain     k_E, the pump's acceleration per joule of energy error [m/s^2/J]
    energy_margin   E_0, the pump's target energy above upright [J]
    accel_max       a_max, bound of the pump's energy term [m/s^2]
    x_gain, v_gain  k_x [1/s^2], k_v [1/s]: the cart-position and -velocity term
    x_sat           the position error the cart term sees is clipped to this [m] ...
    cart_accel      ... and the whole cart term to this [m/s^2]
    funnel_r        input weight of the funnel's LQR [1/N^2] (state weights: the MPC's w_x, w_theta)
    catch_level     hand over to the catcher when V <= this ...
    release_level   ... and back to the pump when V > this (hysteresis) ...
    release_angle   ... or when |theta| (wrapped) reaches this [rad]: the pole has fallen
    planned         from hanging at rest at the start of a run, track a planned swing-up
    plan            SwingUpPlanSettings of that plan (its Ts is replaced by the controller's)
    q, r            TV-LQR weights on the plan error [x, x_dot, theta, theta_dot] and on u
                    [1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2], [1/N^2]
    max_x_error     leave the plan for the pump when |x - x_ref| exceeds this [m] ...
    max_theta_error ... or |theta - theta_ref| (wrapped) exceeds this [rad]
    hang_theta      "hanging at rest": |theta| >= pi - hang_theta [rad] ...
    hang_speed      ... |theta_dot| <= hang_speed [rad/s] ...
    rest_speed      ... and |x_dot| <= rest_speed [m/s]

    The force bound is the config's mpc.u_max (the plant's |u| <= 100 N), for the pump and the
    plan's tracker as for the catcher. Why these values (MuJoCo and the ODE, Table 1; "the grid"
    is the 15 x 15 starts of the sweep roa_circle, theta0 -180..180 deg, theta_dot0 -5..5 rad/s,
    x_d = 0, 15 s, docs/robustness.md):

    - energy_gain 5, accel_max 40: from hanging the energy term is saturated (|E_0 - E| > 8 J)
      for most of the way up and tapers over the last 8 J. a = 40 m/s^2 needs D a = 40-80 N plus
      the friction, within the 100 N. A scan of 36 combinations (gain 5 or 20, a_max 20/40/60,
      margin 0/0.5/1 J, catch level 10/30) from hanging: gain 20 drives the cart 3.0-4.4 m away
      and settles in 4-6 s; a_max 20 settles in 3.1-4.4 s; 5 and 40 settle in 3.06 s (x_d = 0)
      and 3.64 s (x_d = 5) with the cart within 1.34 m.
    - energy_margin 0: 0.5-1 J above upright was faster from hanging in some combinations (2.0-2.6
      s) but erratic (7.1 s to x_d = 5 with 1 J), and no faster with the catch level kept at 10.
    - x_gain 4, v_gain 4 (a critically damped pair at 2 rad/s, slow against the pole's 4.4 rad/s
      swing, so it does not undo the pump), x_sat 1 m, cart_accel 20 (half of a_max: the pump's
      sign always wins): with them the cart stays within 2.23 m of x_d over the grid. Not tuned
      further.
    - funnel_r = LQR_R with the MPC's w_x, w_theta: the cost-to-go of the LQR baseline's own law.
    - catch_level 10: at rest that is |theta| <= 20 deg, half of GSMPC's 38 deg region at rest
      (docs/robustness.md). With 10 the bank catches every pole it is handed over the grid (no
      release); with 30 (35 deg; and a 0.5 J margin) it dropped 115 and the cart passed 3 m twice.
    - release_level 1000, release_angle 90 deg: the paper's 24 cases reach V = 370 (the 20 m move
      at 7.5 m/s with the pole at 48 deg), so they never release; 90 deg is the study's fall line.
    - planned, plan.force_reserve 10 N (SWINGUP_FORCE_RESERVE), q, r: the tracking controller's
      TV-LQR weights; from hanging at rest the plan settles in 0.62 s (x_d = 0) and 1.04 s
      (x_d = 5), against 3.06 and 3.64 s for the pump alone.
    - max_x_error 0.5 m, max_theta_error 30 deg: tighter than tracking's (1 m, 60 deg), as the
      fallback here is the pump, which recovers from anywhere. With M x 1.7 in the plant the state
      leaves the plan either way; with 30 deg it settles in 3.24 s, with 60 deg and 1 m in 4.68 s.
      The other mismatches tried (eta x 0.7; M x 1.25 with eta x 0.85; M x 0.9, m x 1.1, eta x
      1.1) keep the plan with both.
    - hang_theta 1 deg, hang_speed 0.05 rad/s, rest_speed 0.05 m/s: a start that far from exact
      rest still settles in 0.62 s on the plan (tracking's rest gate is 1 deg and 0.05 m/s too).
    """

    catcher: str = "gsmpc"
    energy_gain: float = 5.0  # [m/s^2/J]
    energy_margin: float = 0.0  # [J]
    accel_max: float = 40.0  # [m/s^2]
    x_gain: float = 4.0  # [1/s^2]
    v_gain: float = 4.0  # [1/s]
    x_sat: float = 1.0  # [m]
    cart_accel: float = 20.0  # [m/s^2]
    funnel_r: float = LQR_R  # [1/N^2]
    catch_level: float = 10.0
    release_level: float = 1000.0
    release_angle: float = math.pi / 2  # [rad]
    planned: bool = True
    plan: SwingUpPlanSettings = field(default_factory=SwingUpPlanSettings)
    q: tuple[float, float, float, float] = (100.0, 1.0, 100.0, 1.0)
    r: float = 1e-3  # [1/N^2]
    max_x_error: float = 0.5  # [m]
    max_theta_error: float = math.radians(30.0)  # [rad]
    hang_theta: float = math.radians(1.0)  # [rad]
    hang_speed: float = 0.05  # [rad/s]
    rest_speed: float = 0.05  # [m/s]

    def __post_init__(self) -> None:
        if self.catcher not in CATCHERS:
            raise ValueError(f"SwingUpSettings.catcher must be one of {', '.join(map(repr, CATCHERS))}, "
                             f"got {self.catcher!r}")
        for name in ("energy_gain", "accel_max", "x_sat", "cart_accel", "funnel_r", "catch_level", "release_angle",
                     "r", "max_x_error", "max_theta_error", "hang_theta", "hang_speed", "rest_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SwingUpSettings.{name} must be a finite number > 0, got {v!r}")
        for name in ("energy_margin", "x_gain", "v_gain"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"SwingUpSettings.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.release_level, (int, float)) and math.isfinite(self.release_level)
                and self.release_level > self.catch_level):
            raise ValueError(f"SwingUpSettings.release_level must be finite and > catch_level "
                             f"({self.catch_level!r}): the hysteresis, got {self.release_level!r}")
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in self.q):
            raise ValueError(f"SwingUpSettings.q must be four finite numbers >= 0, got {self.q!r}")


SWINGUP_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("mode", "", "string", "'pump', 'plan' or 'catch' (the catcher balances)"),
    Field("energy", "J", "number", "the pole's energy E about its pivot (0 upright at rest)"),
    Field("funnel", "", "number", "V = e' P e of the upright LQR, e = [0, x_dot, theta (wrapped), theta_dot]"),
    Field("x_target", "m", "number", "the catcher's governed target, or x_d while pumping"),
    Field("theta_i", "rad", "number", "operating angle of the GSMPC's active MPC (nan otherwise)"),
    Field("qp_status", "", "string", "the GSMPC's QP status, or the mode"),
    Field("solve_time", "s", "number", "wall time of the controller step", wall_clock=True),
    Field("qp_iter", "", "integer", "the GSMPC's QP iterations (0 otherwise)"),
    Field("fallback", "", "boolean", "true when u is not this step's QP solution (GSMPC)"),
)


class SwingUp(Controller):
    """Pump, plan or catch (module docstring). The catcher is built from the same config: the
    GSMPC with every setting of the config, or the LQR with its Ts, u_max, w_x, w_theta, model and
    governor. The estimated input disturbances d go to the GSMPC catcher."""

    FIELDS = SWINGUP_FIELDS
    USES_DISTURBANCE = True
    # Far from upright the scheduled linear models predict badly; the EKF is on eq. 14.
    ESTIMATOR = "ekf"
    SETTINGS = SwingUpSettings

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS):
        super().__init__(config, p)
        s = self.config.settings
        mpc = self.config.mpc
        self.Ts = mpc.Ts
        if s.plan.Ts != self.Ts:  # the plan is on the controller's grid; the logs record it so
            s = replace(s, plan=replace(s.plan, Ts=self.Ts))
            self.config = replace(self.config, settings=s)
        self.settings = s
        self.u_max = mpc.u_max
        if s.catcher == "gsmpc":
            self.catcher = GSMPC(replace(self.config, kind="gsmpc", settings=None), p)
        else:
            self.catcher = LQR(ControllerConfig(kind="lqr", model=self.config.model, mpc=mpc,
                                                governor=self.config.governor, settings=LQRSettings()), p)
        model = linearize(0.0, mpc.Ts, self.config.model, p)
        _, P = dlqr(model.Ad, model.Bu, np.diag([mpc.w_x, 0.0, mpc.w_theta, 0.0]), s.funnel_r)
        self.P = P[1:, 1:].copy()  # the x_dot, theta, theta_dot block: e_x = 0
        (a, b, c), (_, d_, e), (_, _, f) = self.P.tolist()
        self._P = (a, 2 * b, 2 * c, d_, 2 * e, f)  # the quadratic form's six coefficients
        # the catcher's own step, behind no second argument check (this step checked them)
        self._catch_step = getattr(type(self.catcher).step, "__wrapped__", type(self.catcher).step)
        self._mgl, self._ml2, self._ml, self._mg = p.m * p.g * p.l, p.m * p.l * p.l, p.m * p.l, p.m * p.g
        self._gains: dict[float, object] = {}  # |distance| -> TrackingGains of the planned swing-up
        self.plan_times: list[tuple[float, float]] = []  # (distance, wall time [s]) of each plan made
        self.reset()

    def reset(self) -> None:
        self.catcher.reset()
        self.mode: str | None = None
        self.u_prev = 0.0
        self._track = None
        self._k = 0
        self._x0 = 0.0
        self._mirror = 1.0
        self._u_fb = 0.0  # the feedback part of the last tracked input [N]

    def take_over(self, u_prev: float, mode: str | None = None) -> None:
        """Take over a running loop whose last input was ``u_prev`` [N] (bumpless: the catcher's
        du cost starts from it), in ``mode`` ("catch": the catcher balances from the first step,
        as after a catch; None: this controller decides, as at a run's start)."""
        if mode not in (None, "catch", "pump"):
            raise ValueError(f"a swing-up takes over in mode None, 'catch' or 'pump', got {mode!r}")
        self.reset()
        self.mode = mode
        self.u_prev = float(u_prev)
        self.catcher.u_prev = float(u_prev)

    # -- the parts ------------------------------------------------------------------------------

    def funnel(self, x_dot: float, phi: float, theta_dot: float) -> float:
        """V = e' P e, e = [x_dot, phi, theta_dot] (phi wrapped)."""
        a, b, c, d, e, f = self._P
        return a * x_dot * x_dot + b * x_dot * phi + c * x_dot * theta_dot + d * phi * phi + e * phi * theta_dot \
            + f * theta_dot * theta_dot

    def pump(self, X, x_d: float) -> tuple[float, float]:
        """(u [N], E [J]) of the energy pump with the cart term."""
        s, p = self.settings, self.params
        x, xd, th, thd = X.tolist() if type(X) is np.ndarray else map(float, X)
        sn, cs = math.sin(th), math.cos(th)
        E = 0.5 * self._ml2 * thd * thd + self._mgl * (cs - 1.0)
        w = thd * cs
        a_E = s.energy_gain * (s.energy_margin - E) * (1.0 if w >= 0.0 else -1.0)
        a_E = max(-s.accel_max, min(s.accel_max, a_E))
        ex = max(-s.x_sat, min(s.x_sat, x - x_d))
        a_x = max(-s.cart_accel, min(s.cart_accel, s.x_gain * ex + s.v_gain * xd))
        a = a_E - a_x
        D = p.M + p.m * sn * sn
        u = D * a + p.eta * xd + self._ml * thd * thd * sn - self._mg * sn * cs
        return max(-self.u_max, min(self.u_max, u)), E

    def hanging_at_rest(self, X) -> bool:
        s = self.settings
        return (abs(wrap_angle(float(X[2]))) >= math.pi - s.hang_theta and abs(X[3]) <= s.hang_speed
                and abs(X[1]) <= s.rest_speed)

    def gains_for(self, distance: float):
        """The planned swing-up over |distance| and its TV-LQR (planned once per process)."""
        d = abs(distance)
        g = self._gains.get(d)
        if g is None:
            t0 = time.perf_counter()
            plan = plan_swingup(d, self.params, self.settings.plan)
            s = self.settings
            g = self._gains[d] = tracking_gains(plan, TrackingSettings(q=s.q, r=s.r), self.params)
            self.plan_times.append((d, time.perf_counter() - t0))
        return g

    def _start_plan(self, X, x_d: float) -> str:
        """Plan the swing-up from X (hanging at rest) to x_d; the event's text."""
        d = round(float(x_d - X[0]), 9)
        try:
            self._track = self.gains_for(d)
        except PlanError as e:
            self._track = None
            return f"no planned swing-up ({e}); pumping"
        self._k, self._x0 = 0, float(X[0])
        # The plan swings from theta = +pi toward +x; to -x it is mirrored (eq. 14 is odd in X, u).
        self._mirror = -1.0 if d < 0 else 1.0
        return f"planned swing-up to {x_d:g} m ({self._track.plan.duration:.2f} s)"

    def _plan_step(self, X) -> float | None:
        """The tracked plan's input, or None when the plan is spent or the state has left it."""
        tr, k, s = self._track, self._k, self.settings
        if tr is None or k >= tr.plan.n:
            return None
        sg = self._mirror
        Xr = tr.plan.X[k]
        e0 = X[0] - self._x0 - sg * Xr[0]
        e1 = X[1] - sg * Xr[1]
        e2 = wrap_angle(float(X[2] - sg * Xr[2]))
        e3 = X[3] - sg * Xr[3]
        if abs(e0) > s.max_x_error or abs(e2) > s.max_theta_error:
            return None
        K = tr.K[k]
        u_ff = sg * float(tr.plan.u[k])
        u = max(-self.u_max, min(self.u_max, u_ff - (K[0] * e0 + K[1] * e1 + K[2] * e2 + K[3] * e3)))
        self._k = k + 1
        self._u_fb = u - u_ff
        return u

    # -- the step -------------------------------------------------------------------------------

    def step(self, X, x_d: float, d=None) -> Decision:
        t0 = time.perf_counter()
        s = self.settings
        _, xd, th, thd = X.tolist() if type(X) is np.ndarray else map(float, X)
        phi = wrap_angle(th)
        V = self.funnel(xd, phi, thd)
        events = []
        mode = self.mode
        u = None
        if mode is None and V > s.catch_level and s.planned and self.hanging_at_rest(X):
            events.append(self._start_plan(X, x_d))
            mode = "plan" if self._track is not None else None
        if mode == "plan":
            u = self._plan_step(X)
            if u is None:
                k = self._k
                why = "spent" if k >= self._track.plan.n else f"left at step {k}"
                if k >= self._track.plan.n:  # the plan's input after its end is 0: only feedback is left
                    self.u_prev = self._u_fb
                self._track = None
                mode = "plan done"
                events.append(f"plan {why}")
        if mode == "catch":
            if V > s.release_level or abs(phi) >= s.release_angle:
                mode = "pump"
                events.append(f"catch -> pump (V = {V:.1f}, theta = {math.degrees(phi):+.1f} deg)")
        elif mode != "plan":
            if V <= s.catch_level:
                if mode is not None:
                    events.append(f"{mode.split()[0]} -> catch (V = {V:.2f}, theta = {math.degrees(phi):+.1f} deg)")
                mode = "catch"
                self.catcher.reset()
                self.catcher.u_prev = self.u_prev  # bumpless: the catcher's du cost starts from the last u
            else:
                mode = "pump"
        self.mode = mode
        if mode == "catch":
            Xc = X if phi == th else np.array([X[0], X[1], phi, X[3]], dtype=float)
            dec = self._catch_step(self.catcher, Xc, x_d, d) if (d is not None and self.catcher.USES_DISTURBANCE) \
                else self._catch_step(self.catcher, Xc, x_d)
            g = dec.diagnostics
            u = dec.u
            diag = {"controller": 2 + g["controller"], "mode": "catch", "x_target": g["x_target"],
                    "theta_i": g.get("theta_i", math.nan), "qp_status": g.get("qp_status", "lqr"),
                    "qp_iter": g.get("qp_iter", 0), "fallback": g.get("fallback", False)}
            if dec.event:
                events.append(dec.event)
        elif mode == "plan":
            diag = {"controller": PLAN, "mode": "plan", "x_target": float(x_d), "theta_i": math.nan,
                    "qp_status": "plan", "qp_iter": 0, "fallback": False}
        else:
            u, _ = self.pump(X, x_d)
            diag = {"controller": PUMP, "mode": "pump", "x_target": float(x_d), "theta_i": math.nan,
                    "qp_status": "pump", "qp_iter": 0, "fallback": False}
        self.u_prev = u
        diag["energy"] = 0.5 * self._ml2 * thd * thd + self._mgl * (math.cos(th) - 1.0)
        diag["funnel"] = V
        diag["solve_time"] = time.perf_counter() - t0
        return Decision(u, diag, "; ".join(events) if events else None)

    def info(self) -> dict:
        s = self.settings
        out = {"catcher": s.catcher, "funnel_P": self.P.tolist(), "catch_level": s.catch_level,
               "release_level": s.release_level, "release_angle": s.release_angle}
        if s.catcher == "gsmpc":
            out["operating_angles"] = self.catcher.info()["operating_angles"]
        return out
