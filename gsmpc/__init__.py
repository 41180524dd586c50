"""gsmpc: gain-scheduled model predictive control of a cart-inverted pendulum (He et al., 2023).

The names a user scripts with (``import gsmpc as gs``); each is imported on first use, so that
``import gsmpc`` itself costs nothing:

- ``Params``, ``PARAMS``, ``model_path``: Table 1 and the MJCF model;
- ``Controller`` (the registry's front door: ``Controller(ControllerConfig(kind=...))``),
  ``ControllerConfig``, ``CONTROLLERS``, ``MPCSettings``;
- ``MujocoPlant``, ``OdePlant``, ``make_plant``;
- ``Scenario``, ``SCENARIOS``, ``load_scenarios``, ``get_scenario``;
- ``closed_loop``, ``run_case``, ``StopToken``, ``run_study``, ``RunOptions``.
"""

from __future__ import annotations

import importlib

__version__ = "0.2.0"

_NAMES = {
    "Params": "gsmpc.model.params", "PARAMS": "gsmpc.model.params", "model_path": "gsmpc.model.params",
    "Controller": "gsmpc.control.base", "ControllerConfig": "gsmpc.control.base",
    "CONTROLLERS": "gsmpc.control.base", "MPCSettings": "gsmpc.control.mpc",
    "MujocoPlant": "gsmpc.plant.mujoco", "OdePlant": "gsmpc.plant.ode", "make_plant": "gsmpc.plant",
    "Scenario": "gsmpc.study.scenarios", "SCENARIOS": "gsmpc.study.scenarios",
    "load_scenarios": "gsmpc.study.scenarios", "get_scenario": "gsmpc.study.scenarios",
    "closed_loop": "gsmpc.study.loop", "run_case": "gsmpc.study.loop", "StopToken": "gsmpc.study.loop",
    "run_study": "gsmpc.study.runner", "RunOptions": "gsmpc.study.runner",
}

__all__ = sorted(_NAMES) + ["__version__"]


def __getattr__(name: str):
    try:
        module = _NAMES[name]
    except KeyError:
        raise AttributeError(f"module 'gsmpc' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
