"""The simulated plant: MuJoCo (models/cips.xml) or the analytic ODE, behind one interface."""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np

from .dynamics import f
from .params import PARAMS, Params, model_path

__all__ = ["Plant", "MujocoPlant", "OdePlant", "make_plant", "constant_runs", "PLANTS", "PHYSICS_DT"]

#: Physics step [s]: the MJCF's timestep; the ODE plant uses the same value by default.
PHYSICS_DT = 0.001


class Plant(Protocol):
    """A plant advances by one physics step with (u, f_m, f_M) held over the step."""

    dt: float  # physics step [s]

    def reset(self, X0) -> np.ndarray: ...

    def step(self, u: float, f_m: float = 0.0, f_M: float = 0.0) -> np.ndarray:
        """Advance one physics step and return the state X = [x, x_dot, theta, theta_dot]."""
        ...

    def hold(self, u: float, runs: list[tuple[int, float, float]]) -> None:
        """Advance with u held over ``runs``: (n physics steps, f_m, f_M) with the disturbances
        constant over each run (see ``constant_runs``)."""
        ...

    @property
    def state(self) -> np.ndarray: ...


class MujocoPlant:
    """The MJCF model stepped by MuJoCo; f_m, f_M enter through ``xfrc_applied`` by body name."""

    def __init__(self, path=None):
        self.model = mujoco.MjModel.from_xml_path(str(path or model_path()))
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self._slider = self.model.joint("slider")
        self._hinge = self.model.joint("hinge")
        self._qx, self._qth = int(self._slider.qposadr[0]), int(self._hinge.qposadr[0])
        self._vx, self._vth = int(self._slider.dofadr[0]), int(self._hinge.dofadr[0])
        self._act = int(self.model.actuator("force").id)
        self._pole = int(self.model.body("pole").id)
        self._cart = int(self.model.body("cart").id)
        self.reset(np.zeros(4))

    def reset(self, X0) -> np.ndarray:
        mujoco.mj_resetData(self.model, self.data)
        self.set_state(X0)
        mujoco.mj_forward(self.model, self.data)
        return self.state

    def set_state(self, X) -> None:
        x, xd, th, thd = np.asarray(X, dtype=float)
        self.data.qpos[self._qx], self.data.qpos[self._qth] = x, th
        self.data.qvel[self._vx], self.data.qvel[self._vth] = xd, thd

    def apply(self, u: float, f_m: float, f_M: float) -> None:
        """Write the control and the disturbances into MjData (SPEC section 7)."""
        self.data.ctrl[self._act] = u
        self.data.xfrc_applied[self._pole, 0] = -f_m
        self.data.xfrc_applied[self._cart, 0] = -f_M

    def step(self, u: float, f_m: float = 0.0, f_M: float = 0.0) -> np.ndarray:
        self.apply(u, f_m, f_M)
        mujoco.mj_step(self.model, self.data)
        return self.state

    def hold(self, u: float, runs: list[tuple[int, float, float]]) -> None:
        """u held over the runs; each run of constant disturbances is one mj_step(nstep=n) call,
        so a zero or held disturbance costs no Python per physics step."""
        m, d, xfrc, pole, cart = self.model, self.data, self.data.xfrc_applied, self._pole, self._cart
        d.ctrl[self._act] = u
        for n, f_m, f_M in runs:
            xfrc[pole, 0] = -f_m
            xfrc[cart, 0] = -f_M
            mujoco.mj_step(m, d, n)

    def accelerations(self, X, U) -> np.ndarray:
        """[x_ddot, theta_ddot] from mj_forward at state X and inputs U = [u, f_m, f_M]."""
        self.set_state(X)
        self.apply(*U)
        mujoco.mj_forward(self.model, self.data)
        return np.array([self.data.qacc[self._vx], self.data.qacc[self._vth]])

    @property
    def state(self) -> np.ndarray:
        q, v = self.data.qpos, self.data.qvel
        return np.array([q[self._qx], v[self._vx], q[self._qth], v[self._vth]])


class OdePlant:
    """Eq. 14 integrated by classical RK4 with the inputs held over each step."""

    def __init__(self, p: Params = PARAMS, dt: float = PHYSICS_DT):
        if not dt > 0:
            raise ValueError(f"plant step dt must be > 0 [s], got {dt!r}")
        self.p = p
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


def constant_runs(f_m: np.ndarray, f_M: np.ndarray, n_hold: int) -> list[list[tuple[int, float, float]]]:
    """Split per-physics-step disturbances into, for each control period of n_hold steps, the
    runs over which both are constant: [[(n, f_m, f_M), ...] per period]. Done once per run,
    vectorised, so that the loop hands each period to ``Plant.hold`` as it is."""
    N = len(f_m)
    if len(f_M) != N or N % n_hold:
        raise ValueError(f"disturbances must cover whole control periods of {n_hold} steps")
    change = np.flatnonzero((f_m[1:] != f_m[:-1]) | (f_M[1:] != f_M[:-1])) + 1
    starts = np.union1d(np.arange(0, N, n_hold), change)
    lengths = np.diff(np.append(starts, N))
    runs = list(zip(lengths.tolist(), f_m[starts].tolist(), f_M[starts].tolist()))
    bounds = np.searchsorted(starts, np.arange(0, N + 1, n_hold)).tolist()
    return [runs[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


PLANTS = {"mujoco": MujocoPlant, "ode": OdePlant}


def make_plant(name: str) -> Plant:
    """A plant by name: one of ``PLANTS``."""
    try:
        return PLANTS[name]()
    except KeyError:
        raise ValueError(f"unknown plant {name!r}; valid plants: {', '.join(PLANTS)}") from None
