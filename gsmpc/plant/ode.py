"""The paper's eq. 14 as a plant, integrated by classical RK4 with the inputs held over each step."""

from __future__ import annotations

import numpy as np

from ..model.dynamics import f
from ..model.mjcf import physics_dt
from ..model.params import PARAMS, Params

__all__ = ["OdePlant"]


class OdePlant:
    """Eq. 14 by RK4 at ``dt`` (default: the MJCF's timestep, so both plants step alike)."""

    def __init__(self, params: Params = PARAMS, dt: float | None = None):
        dt = physics_dt() if dt is None else dt
        if not dt > 0:
            raise ValueError(f"plant step dt must be > 0 [s], got {dt!r}")
        self.params = self.p = params
        self.dt = float(dt)
        self.reset(np.zeros(4))

    def reset(self, X0) -> np.ndarray:
        self._X = np.array(X0, dtype=float)
        return self.state

    def step(self, u: float, f_m: float = 0.0, f_M: float = 0.0) -> np.ndarray:
        U = np.array([u, f_m, f_M], dtype=float)
        X, h, p = self._X, self.dt, self.p
        k1 = f(X, U, p)
        k2 = f(X + 0.5 * h * k1, U, p)
        k3 = f(X + 0.5 * h * k2, U, p)
        k4 = f(X + h * k3, U, p)
        self._X = X + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return self.state

    def hold(self, u: float, runs: list[tuple[int, float, float]]) -> None:
        for n, f_m, f_M in runs:
            for _ in range(n):
                self.step(u, f_m, f_M)

    @property
    def state(self) -> np.ndarray:
        return self._X.copy()
