"""The workshop: the plants, controllers and estimators of one process, built once and reused.

``closed_loop`` resets a plant, a controller and an estimator at the start of every case, so one of
each serves every case a process runs: the runner's cases (in this process or a pool worker) and
the sweep's runs on a Dask worker alike. Building seven MPCs costs 15-150 ms and a MuJoCo plant
some 10 ms, against 0.2-0.5 s for a whole 30 s case.

Each thread has its own: a plant, a controller and an estimator hold the state of the case they
run, so two cases at once (a Dask worker with several threads runs a task in each) never share one.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

from ..control.base import Controller, ControllerConfig
from ..control.estimator import Estimator, EstimatorSettings, make_estimator
from ..model.params import Params
from ..plant import make_plant
from ..plant.sensors import SensorSettings

__all__ = ["Workshop", "WORKSHOP", "PLANT_CACHE"]

#: Plants a process keeps built (by plant name and parameters), least recently used dropped: a
#: sweep over plant parameters meets thousands, and the sweep orders its runs so that one plant
#: serves all the runs on it.
PLANT_CACHE = 32


class _Shelf(threading.local):
    """One thread's plants (least recently used first), controllers and estimators: each thread
    that touches a shelf sees its own, made on its first use there."""

    def __init__(self) -> None:
        self.plants: OrderedDict[tuple[str, Params], Any] = OrderedDict()
        self.controllers: dict[ControllerConfig, Controller] = {}
        self.estimators: dict[tuple, Estimator] = {}


class Workshop:
    """Plants, controllers and estimators built once per process and thread, and reused (a cache:
    it steers nothing). ``builds`` counts what was built in every thread, for the tests and the
    benchmarks."""

    def __init__(self, max_plants: int = PLANT_CACHE) -> None:
        self.max_plants = max_plants
        self.builds = 0
        self._shelf = _Shelf()
        self._count = threading.Lock()

    @property
    def plants(self) -> OrderedDict:
        """This thread's plants, by (plant name, parameters), least recently used first."""
        return self._shelf.plants

    @property
    def controllers(self) -> dict:
        """This thread's controllers, by their config."""
        return self._shelf.controllers

    @property
    def estimators(self) -> dict:
        """This thread's estimators, by (name, sensor, controller config, settings)."""
        return self._shelf.estimators

    def _built(self) -> None:
        with self._count:
            self.builds += 1

    def plant(self, name: str, params: Params):
        plants = self.plants
        key = (name, params)
        if key in plants:
            plants.move_to_end(key)
        else:
            plants[key] = make_plant(name, params)
            self._built()
            while len(plants) > self.max_plants:
                plants.popitem(last=False)
        return plants[key]

    def controller(self, config: ControllerConfig) -> Controller:
        controllers = self.controllers
        if config not in controllers:
            controllers[config] = Controller(config)
            self._built()
        return controllers[config]

    def estimator(self, name: str, sensor: SensorSettings, config: ControllerConfig,
                  settings: EstimatorSettings = EstimatorSettings()) -> Estimator:
        """The estimator ``name`` for a sensor and the controller of ``config`` (its Ts, model)."""
        estimators = self.estimators
        key = (name, sensor, config, settings)
        if key not in estimators:
            c = self.controller(config)
            estimators[key] = make_estimator(name, sensor, c.Ts, c.params, config.model, settings)
            self._built()
        return estimators[key]


WORKSHOP = Workshop()  # this process's plants, controllers and estimators
