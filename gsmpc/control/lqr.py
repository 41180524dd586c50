"""Baseline: a saturated discrete LQR at theta = 0 behind the same reference governor as GSMPC."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..model.fields import CONTROLLER_FIELD, Field
from ..model.linearize import linearize
from ..model.params import PARAMS, Params
from .base import Controller, ControllerConfig, Decision
from .governor import governed_target
from .riccati import dlqr

__all__ = ["LQR", "LQR_R", "LQRSettings", "LQR_FIELDS"]

#: LQR input weight R [1/N^2] (state weights: the MPC's w_x on x and w_theta on theta, none on the
#: rates). A decade sweep on the governed 20 m step (ODE plant, Ts = 0.02 s): R = 1e-2 crawls
#: (settles at 11.8 s, peak theta 19 deg), 1e-3 settles at 7.28 s (peak 45 deg), 1e-4 drops the
#: pole (its gain saturates u through the swing-back). 1e-3 is the most aggressive decade that
#: keeps the pole: a competent, not a straw-man, baseline.
LQR_R = 1e-3  # [1/N^2]


@dataclass(frozen=True)
class LQRSettings:
    """The LQR's own setting (its state weights are the MPC's w_x and w_theta, its period and
    force bound the MPC's Ts and u_max).

    r   input weight R [1/N^2] (LQR_R: the reason for its value)
    """

    r: float = LQR_R  # [1/N^2]

    def __post_init__(self) -> None:
        if isinstance(self.r, bool) or not isinstance(self.r, (int, float)) or not (math.isfinite(self.r) and self.r > 0):
            raise ValueError(f"LQRSettings.r must be a finite number > 0 [1/N^2], got {self.r!r}")

LQR_FIELDS: tuple[Field, ...] = (
    CONTROLLER_FIELD,
    Field("x_target", "m", "number", "target the LQR sees (x_d after the reference governor)"),
    Field("u_lqr", "N", "number", "the unsaturated LQR input -K (X - X_target)"),
    Field("solve_time", "s", "number", "wall time of the controller step", wall_clock=True),
)


class LQR(Controller):
    """u = sat(-K (X - [x_t, 0, 0, 0])), K the discrete LQR of the ZOH model at theta = 0 (the
    MPCs' Ts), x_t the governed target. One law: ``controller`` is always 0."""

    FIELDS = LQR_FIELDS
    SETTINGS = LQRSettings
    CONFIG_KEYS = ("model", "governor", "mpc.Ts", "mpc.u_max", "mpc.w_x", "mpc.w_theta")

    def __init__(self, config: ControllerConfig | None = None, p: Params = PARAMS):
        super().__init__(config, p)
        s = self.config.mpc
        self.r = self.config.settings.r
        self.Ts = s.Ts
        self.u_max = s.u_max
        model = linearize(0.0, s.Ts, self.config.model, p)
        Q = np.diag([s.w_x, 0.0, s.w_theta, 0.0])
        K, _ = dlqr(model.Ad, model.Bu, Q, self.r)
        self.K = K[0]
        self._k = self.K.tolist()

    def reset(self) -> None:
        pass  # no memory

    def step(self, X, x_d: float) -> Decision:
        t0 = time.perf_counter()
        x_t = governed_target(X[0], x_d, self.config.governor)
        k = self._k
        u_lin = -(k[0] * (X[0] - x_t) + k[1] * X[1] + k[2] * X[2] + k[3] * X[3])
        u = max(-self.u_max, min(self.u_max, u_lin))
        return Decision(u, {"controller": 0, "x_target": x_t, "u_lqr": u_lin,
                            "solve_time": time.perf_counter() - t0})

    def info(self) -> dict:
        return {"K": self.K.tolist(), "R": self.r}
