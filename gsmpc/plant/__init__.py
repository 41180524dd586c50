"""The simulated plant: the protocol every plant follows, and the registry of plants by name."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..model.params import PARAMS, Params
from ..registry import Entry, Registry

__all__ = ["Plant", "PLANTS", "make_plant", "constant_runs", "MujocoPlant", "OdePlant"]


class Plant(Protocol):
    """A plant advances by one physics step with (u, f_m, f_M) held over the step.

    ``params`` are the plant's own physical constants; they may differ from the controller's
    model (a scenario's ``[scenario.plant]`` mismatch).
    """

    dt: float  # physics step [s]
    params: Params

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


#: name -> Entry("module:class", help), imported on first use (one line per plant).
PLANTS: Registry[Entry] = Registry("plant", {
    "mujoco": Entry("gsmpc.plant.mujoco:MujocoPlant", "MuJoCo on the MJCF model"),
    "ode": Entry("gsmpc.plant.ode:OdePlant", "the paper's eq. 14 integrated by RK4"),
})


def plant_class(name: str) -> type:
    """The class registered as ``name``."""
    return PLANTS.load(name)


def make_plant(name: str, params: Params = PARAMS) -> Plant:
    """A plant by name (one of ``PLANTS``) with physical constants ``params``."""
    return plant_class(name)(params=params)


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


def __getattr__(name: str):  # MujocoPlant and OdePlant without importing MuJoCo up front
    if name in ("MujocoPlant", "OdePlant"):
        return plant_class({"MujocoPlant": "mujoco", "OdePlant": "ode"}[name])
    raise AttributeError(name)
