"""The paper's controller: reference governor + nearest-angle gain schedule over a bank of linear
MPCs (GSMPC), and the single MPC at theta = 0 as its baseline."""

from __future__ import annotations

import math


from ..model.fields import CONTROLLER_FIELD, Field
from ..model.linearize import OPERATING_ANGLES
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .governor import governed_target
from .schedule import GainSchedule, build_gsmpc, build_single

__all__ = ["GSMPC", "SingleMPC", "SCHEDULE_FIELDS"]

#: What a scheduled-MPC step reports, after the active index (CONTROLLER_FIELD).
SCHEDULE_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("theta_i", "rad", "number", "operating angle of the active MPC"),
    Field("x_target", "m", "number", "target the MPC sees (x_d after the reference governor)"),
    Field("qp_status", "", "string", "QP solver status of the step, or 'fallback: ...'"),
    Field("solve_time", "s", "number", "wall time of the controller step (schedule + QP)", wall_clock=True),
    Field("qp_iter", "", "integer", "QP solver iterations"),
    Field("fallback", "", "boolean", "true when u is not this step's QP solution"),
)


class GSMPC(Controller):
    """measure -> govern -> schedule -> solve; remembers the last applied u (for the Δu cost).
    With an estimate of the input disturbances d, every MPC predicts with it (offset-free)."""

    FIELDS = SCHEDULE_FIELDS
    USES_DISTURBANCE = True  # its MPCs predict with the estimated input disturbances (offset-free)

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS):
        super().__init__(config, p)
        self.schedule: GainSchedule = self._build_schedule()
        self.Ts = self.config.mpc.Ts
        self.u_prev = 0.0
        self._points = self.schedule.points.tolist()
        self._active: int | None = None

    def _build_schedule(self) -> GainSchedule:
        c = self.config
        return build_gsmpc(c.mpc, c.model, OPERATING_ANGLES, self.params, c.hysteresis)

    def reset(self) -> None:
        self.schedule.reset()
        self.u_prev = 0.0
        self._active = None

    def step(self, X, x_d: float, d=None) -> Decision:
        x_target = governed_target(X[0], x_d, self.config.governor)
        i, res = self.schedule.step(X, x_target, self.u_prev, d)
        self.u_prev = res.u
        theta_i = self._points[i]
        event = None
        if i != self._active and self._active is not None:
            event = (f"controller {self._active} -> {i} (theta_i = {math.degrees(theta_i):+.1f} deg, "
                     f"theta = {math.degrees(X[2]):+.2f} deg)")
        self._active = i
        return Decision(res.u, {"controller": i, "theta_i": theta_i, "x_target": x_target,
                                "qp_status": res.status, "solve_time": res.solve_time,
                                "qp_iter": res.iterations, "fallback": res.fallback}, event)

    def info(self) -> dict:
        return {"operating_angles": [float(a) for a in self.schedule.points]}


class SingleMPC(GSMPC):
    """The baseline: one MPC designed at theta = 0 (a one-point schedule), the same tuning."""

    def _build_schedule(self) -> GainSchedule:
        return build_single(self.config.mpc, self.config.model, self.params)
