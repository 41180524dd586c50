"""Controllers: the protocol and registry, the reference governor, QP backends, the linear MPC,
the gain schedule, and the paper's GSMPC."""

from .base import CONTROLLERS, Controller, ControllerConfig, Decision, controller_class
from .governor import GOVERNOR_LEAD, governed_target
from .mpc import LinearMPC, MPCResult, MPCSettings, MPCSettingsError, Terminal
from .schedule import GainSchedule, build_gsmpc, build_single, nearest_index

__all__ = ["CONTROLLERS", "Controller", "ControllerConfig", "Decision", "controller_class", "GOVERNOR_LEAD",
           "governed_target", "LinearMPC", "MPCResult", "MPCSettings", "MPCSettingsError", "Terminal",
           "GainSchedule", "build_gsmpc", "build_single", "nearest_index"]
