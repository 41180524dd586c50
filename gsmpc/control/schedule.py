"""Gain scheduling (paper eq. 26): apply the MPC whose operating angle is nearest the measured one."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..model.linearize import OPERATING_ANGLES, ModelKind, model_bank
from ..model.params import PARAMS, Params
from .mpc import LinearMPC, MPCResult, MPCSettings

__all__ = ["nearest_index", "NearestPoint", "GainSchedule", "build_gsmpc", "build_single"]


def nearest_index(theta: float, points) -> int:
    """Eq. 26: I = argmin_i |theta - theta_i|; a tie goes to the lowest index."""
    if not np.isfinite(theta):
        raise ValueError(f"scheduling angle theta must be finite, got {theta!r}")
    return int(np.argmin(np.abs(theta - np.asarray(points))))  # argmin returns the first minimum


class NearestPoint:
    """``nearest_index`` for sorted points, on Python floats: a bisection among the midpoints,
    then the first minimum of |theta - theta_i| among the two or three neighbours found, which
    is eq. 26's answer exactly, ties included (the distances grow away from theta, rounding and
    all). About 0.5 us against NumPy's 5 us, for the per-step hot path."""

    def __init__(self, points):
        pts = [float(p) for p in points]
        if not pts or any(b <= a for a, b in zip(pts, pts[1:])):
            raise ValueError(f"NearestPoint needs strictly increasing points, got {pts}")
        self.points = pts
        self.mids = [(a + b) / 2 for a, b in zip(pts, pts[1:])]
        self.last = len(pts) - 1

    def __call__(self, theta: float) -> int:
        if not math.isfinite(theta):
            raise ValueError(f"scheduling angle theta must be finite, got {theta!r}")
        i = bisect.bisect_left(self.mids, theta)
        pts = self.points
        d = abs(theta - pts[i])
        if i and abs(theta - pts[i - 1]) <= d:  # a rounded midpoint: the lower neighbour (ties go low)
            return i - 1
        if i < self.last and abs(theta - pts[i + 1]) < d:
            return i + 1
        return i


@dataclass
class GainSchedule:
    """The schedule as data: operating points, the controller bank, and the switching rule.

    points[i] is the angle [rad] at which controllers[i] was designed. The rule is eq. 26
    (nearest point, ties to the lower index). With ``hysteresis`` > 0 [rad] the active controller
    is kept until another point is nearer by more than that margin; 0 (the default) is the paper.

    When the active controller changes, the new one is warm-started from the previous one's
    primal-dual solution, so a bank of identical MPCs behaves exactly like a single MPC.
    """

    points: np.ndarray
    controllers: Sequence[LinearMPC]
    hysteresis: float = 0.0  # [rad]
    active: int | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=float)
        self._pts = self.points.tolist()
        self._sorted = bool(np.all(np.diff(self.points) > 0))
        self._mids = ((self.points[1:] + self.points[:-1]) / 2).tolist()
        if self.points.ndim != 1 or len(self.points) == 0:
            raise ValueError("GainSchedule.points must be a non-empty 1-D array of angles [rad]")
        if len(self.controllers) != len(self.points):
            raise ValueError(
                f"GainSchedule needs one controller per point: {len(self.points)} points, "
                f"{len(self.controllers)} controllers"
            )
        if not (np.isfinite(self.hysteresis) and self.hysteresis >= 0):
            raise ValueError(f"GainSchedule.hysteresis must be >= 0 [rad], got {self.hysteresis!r}")

    def nearest(self, theta: float) -> int:
        """Eq. 26 (as ``nearest_index``) in O(log n): bisect on the midpoints, then the exact
        distance test against the neighbours, so ties still go to the lower index."""
        if not self._sorted or not math.isfinite(theta):
            return nearest_index(theta, self.points)
        p = self._pts
        i = bisect.bisect_left(self._mids, theta)
        if i > 0 and abs(theta - p[i - 1]) <= abs(theta - p[i]):
            i -= 1
        elif i + 1 < len(p) and abs(theta - p[i + 1]) < abs(theta - p[i]):
            i += 1
        return i

    def select(self, theta: float) -> int:
        """Index of the controller to apply at measured angle theta."""
        i = self.nearest(theta)
        if self.hysteresis > 0 and self.active is not None and i != self.active:
            d = np.abs(theta - self.points)
            if d[self.active] - d[i] <= self.hysteresis:
                i = self.active
        return i

    def step(self, X, x_target: float, u_prev: float, d=None) -> tuple[int, MPCResult]:
        """Schedule on theta = X[2], then solve the selected MPC (d: the estimated input
        disturbances [d_cart, d_pole] [N], or None)."""
        i = self.select(X[2])
        if self.active is not None and i != self.active:
            self.hand_over(self.controllers[self.active], self.controllers[i])
        self.active = i
        return i, self.controllers[i].solve(X, x_target, u_prev, d)

    @staticmethod
    def hand_over(old: LinearMPC, new: LinearMPC) -> None:
        """Warm-start ``new`` from ``old``'s last primal-dual solution (a switch of controller)."""
        if old is new or old.last_solution is None:
            return
        new.warm_start(*old.last_solution)

    def reset(self) -> None:
        self.active = None
        for c in {id(c): c for c in self.controllers}.values():
            c.reset()


def build_gsmpc(settings: MPCSettings = MPCSettings(), kind: ModelKind | str = ModelKind.AFFINE,
                angles=OPERATING_ANGLES, p: Params = PARAMS, hysteresis: float = 0.0) -> GainSchedule:
    """The paper's GSMPC: one MPC per operating angle (default: the seven of gsmpc.model.linearize.OPERATING_ANGLES)."""
    bank = [LinearMPC(m, settings) for m in model_bank(settings.Ts, kind, angles, p)]
    return GainSchedule(np.asarray(angles, dtype=float), bank, hysteresis)


def build_single(settings: MPCSettings = MPCSettings(), kind: ModelKind | str = ModelKind.AFFINE,
                 p: Params = PARAMS) -> GainSchedule:
    """The baseline: a single MPC designed at theta = 0, as a one-point schedule."""
    return build_gsmpc(settings, kind, angles=[0.0], p=p)
