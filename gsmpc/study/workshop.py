"""The workshop: the plants, controllers and estimators of one process, built once and reused.

``closed_loop`` resets a plant, a controller and an estimator at the start of every case, so one of
each serves every case a process runs: the runner's cases (in this process or a pool worker) and
the sweep's runs on a Dask worker alike. Building seven MPCs costs 15-150 ms and a MuJoCo plant
some 10 ms, against 0.2-0.5 s for a whole 30 s case.
"""

from __future__ import annotations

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


class Workshop:
    """Plants, controllers and estimators built once per process and reused (a cache: it steers
    nothing). ``builds`` counts what was built, for the tests and the benchmarks."""

    def __init__(self, max_plants: int = PLANT_CACHE) -> None:
        self.max_plants = max_plants
        self.plants: OrderedDict[tuple[str, Params], Any] = OrderedDict()
        self.controllers: dict[ControllerConfig, Controller] = {}
        self.estimators: dict[tuple, Estimator] = {}
        self.builds = 0

    def plant(self, name: str, params: Params):
        key = (name, params)
        if key in self.plants:
            self.plants.move_to_end(key)
        else:
            self.plants[key] = make_plant(name, params)
            self.builds += 1
            while len(self.plants) > self.max_plants:
                self.plants.popitem(last=False)
        return self.plants[key]

    def controller(self, config: ControllerConfig) -> Controller:
        if config not in self.controllers:
            self.controllers[config] = Controller(config)
            self.builds += 1
        return self.controllers[config]

    def estimator(self, name: str, sensor: SensorSettings, config: ControllerConfig,
                  settings: EstimatorSettings = EstimatorSettings()) -> Estimator:
        """The estimator ``name`` for a sensor and the controller of ``config`` (its Ts, model)."""
        key = (name, sensor, config, settings)
        if key not in self.estimators:
            c = self.controller(config)
            self.estimators[key] = make_estimator(name, sensor, c.Ts, c.params, config.model, settings)
            self.builds += 1
        return self.estimators[key]


WORKSHOP = Workshop()  # this process's plants, controllers and estimators
