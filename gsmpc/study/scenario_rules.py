"""The rules of a scenario's keys: the constants, the checks of one value and the key tables.

Shared by ``gsmpc.study.scenarios`` (``Scenario`` runs them on itself, whatever made it) and
``gsmpc.study.scenario_file`` (the TOML parser names the file, scenario and key around them).
A check takes a value and returns None when it holds, else the words of what is wrong.
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable, Mapping

from ..control.base import CONTROLLERS, ControllerConfig
from ..control.estimator import ESTIMATORS
from ..plant.sensors import ENCODERS, FULL_STATE, MAX_DELAY
from ..settings import SettingsError
from .disturbances import DEFAULT_SEED

__all__ = ["MAX_INITIAL_THETA", "DEFAULT_DURATION", "MIN_DURATION", "MAX_NAME", "MAX_DURATION", "CASES", "PLANT_KEYS", "INITIAL_KEYS",
           "NAME_RE", "OWN_ESTIMATOR", "ESTIMATOR_KINDS", "SCENARIO_KEYS", "check_controller", "PLANT_RULES",
           "INITIAL_RULES", "SENSOR_RULES", "NumberRule", "is_number", "string_rule", "cases_rule", "frozen_value",
           "dotted_keys"]

#: Simulated time per case [s]. The paper's figures are not labelled with a length; 30 s covers
#: both pulses (8-9 s, 15-16 s), 5 s of recovery after each and the settling of x_d = 40 by 15 s,
#: and meets the study's >= 30 s criterion.
DEFAULT_DURATION = 30.0  # [s]

#: Shortest simulated case [s]: five control periods at the default Ts = 0.02 s. A case must
#: record at least two control steps to have figures to judge (settling, the final state); and a
#: controller with a longer period is held to two of its own periods at run time.
MIN_DURATION = 0.1  # [s]

#: Longest scenario name [characters]: it names a folder (most file systems take 255 bytes), and
#: the staging folder adds a prefix and a suffix.
MAX_NAME = 100

#: Longest simulated case [s]. One hour is 180 000 control steps at Ts = 0.02 s (a trace of about
#: 25 MB); beyond it a typo (an extra zero or two) would silently ask for gigabytes.
MAX_DURATION = 3600.0  # [s]

#: Largest |initial.theta| [rad]. Any angle is a pole position (pi is hanging, theta + 2 pi is
#: theta); the bound only keeps the wrap exact: at 1e4 rad a double resolves 2e-12 rad.
MAX_INITIAL_THETA = 1e4  # [rad]

#: Case letter -> (f_m on, f_M on), paper section 4: A nominal, B f_m, C f_M, D both.
CASES: dict[str, tuple[bool, bool]] = {"A": (False, False), "B": (True, False), "C": (False, True), "D": (True, True)}

#: The plant parameters a scenario may change (applied to the simulated plant only).
PLANT_KEYS = ("M", "m", "l", "eta")
#: The initial state's keys [m, m/s, rad, rad/s].
INITIAL_KEYS = ("x", "x_dot", "theta", "theta_dot")

NAME_RE = re.compile(r"[a-z0-9_-]+")  # the whole name (fullmatch: "$" would let a final newline in)

#: ``[scenario.estimator] kind = "own"``: the controller's own filter (``Controller.ESTIMATOR``:
#: kalman for the GSMPC, ekf for tracking), whichever controller runs the scenario.
OWN_ESTIMATOR = "own"
#: The estimator kinds a scenario may name: a registered estimator, or the controller's own.
ESTIMATOR_KINDS = (*ESTIMATORS, OWN_ESTIMATOR)



def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class NumberRule:
    """A check of one numeric key: a finite number for which ``rule`` holds, ``text`` saying the
    rule in messages. (A class, not a closure: the check runs at call time, where mutation
    testing can switch its variants on.)"""

    def __init__(self, rule: Callable[[float], bool], text: str):
        self.rule, self.text = rule, text

    def __call__(self, v) -> str | None:
        if not is_number(v):
            return f"must be a number ({self.text}), got {v!r}"
        if not math.isfinite(v) or not self.rule(v):
            return f"must be {self.text}, got {v!r}"
        return None


def string_rule(v):
    return None if isinstance(v, str) else f"must be a string, got {v!r}"


def _name(v):
    if not isinstance(v, str) or not NAME_RE.fullmatch(v):
        return f"must be lowercase letters, digits, '_' and '-', got {v!r}"
    if len(v) > MAX_NAME:
        return f"must be at most {MAX_NAME} characters (it names a folder), got {len(v)}"
    if v == "all":
        return "must not be 'all' (it means every scenario on the command line)"
    return None


def _seed(v):
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
        return f"must be an integer in 0 .. 2**63-1, got {v!r}"
    return None


def _bool(v):
    return None if isinstance(v, bool) else f"must be true or false, got {v!r}"


def cases_rule(v):
    if not isinstance(v, list) or not v or not all(isinstance(c, str) for c in v):
        return f"must be a non-empty list of case letters from {list(CASES)}, got {v!r}"
    bad = [c for c in v if c not in CASES]
    if bad:
        return f"has unknown case(s) {bad}; valid cases: {list(CASES)}"
    if len(set(v)) != len(v):
        return f"lists a case twice: {v!r}"
    return None


#: Top-level keys of a [[scenario]] table -> (check, unit, meaning). Sub-tables are below.
SCENARIO_KEYS: dict[str, tuple[Callable[[Any], str | None], str, str]] = {
    "name": (_name, "", "required; lowercase letters, digits, '_' and '-'"),
    "x_d": (NumberRule(lambda v: abs(v) <= 1e4, "finite, |x_d| <= 1e4"), "m", "required; the target cart position"),
    "duration": (NumberRule(lambda v: MIN_DURATION <= v <= MAX_DURATION, f">= {MIN_DURATION:g} and <= {MAX_DURATION:g}"), "s",
                 f"simulated time per case (default {DEFAULT_DURATION:g})"),
    "cases": (cases_rule, "", "cases to run (default [\"A\",\"B\",\"C\",\"D\"])"),
    "seed": (_seed, "", f"noise seed (default {DEFAULT_SEED})"),
    "settle_by": (NumberRule(lambda v: v > 0, "> 0"), "s", "case A's settle deadline (default: derived)"),
    "allow_fall": (_bool, "", "true: the pole may pass 90 deg (a swing-up); the run is not stopped at a fall and a "
                   "fall is no failure (default false)"),
    "cart_bound": (NumberRule(lambda v: v > 0, "> 0"), "m", "|x - x_d| must stay within this for the whole run "
                   "(default: no bound)"),
    "figure": (string_rule, "", "the figure this scenario reproduces (for the description)"),
    "description": (string_rule, "", "one line of text (default: generated from the keys)"),
}

PLANT_RULES = {
    "M": NumberRule(lambda v: v > 0, "> 0"),
    "m": NumberRule(lambda v: v > 0, "> 0"),
    "l": NumberRule(lambda v: v > 0, "> 0"),
    "eta": NumberRule(lambda v: v >= 0, ">= 0"),
}
INITIAL_RULES = {
    "x": NumberRule(lambda v: abs(v) <= 1e4, "finite, |x| <= 1e4"),
    "x_dot": NumberRule(lambda v: True, "finite"),
    "theta": NumberRule(lambda v: abs(v) <= MAX_INITIAL_THETA,
                     "finite, |theta| <= 1e4 (any angle: 0 upright, pi hanging; theta and theta + 2 pi "
                     "are the same pole)"),
    "theta_dot": NumberRule(lambda v: True, "finite"),
}

def _measure(v):
    if v not in (list(ENCODERS), list(FULL_STATE)):
        return f"must be {list(ENCODERS)} or the full state {list(FULL_STATE)}, got {v!r}"
    return None


SENSOR_RULES = {
    "measure": _measure,
    "x_resolution": NumberRule(lambda v: 0 <= v <= 1, ">= 0 and <= 1 (an encoder count, in m)"),
    "theta_resolution": NumberRule(lambda v: 0 <= v <= 0.1, ">= 0 and <= 0.1 (an encoder count, in rad)"),
    "x_sigma": NumberRule(lambda v: 0 <= v <= 1, ">= 0 and <= 1 (in m)"),
    "theta_sigma": NumberRule(lambda v: 0 <= v <= 0.1, ">= 0 and <= 0.1 (in rad)"),
    "delay": NumberRule(lambda v: 0 <= v <= MAX_DELAY, f">= 0 and <= {MAX_DELAY:g} (in s, whole control periods)"),
}


def frozen_value(v):
    """A setting's value as a Scenario holds it (hashable: lists become tuples)."""
    return tuple(frozen_value(x) for x in v) if isinstance(v, (list, tuple)) else v


def dotted_keys(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A TOML table with sub-tables as dotted keys: {"plan": {"force_reserve": 5}} -> {"plan.force_reserve": 5}."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(dotted_keys(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def check_controller(settings: dict[str, Any]) -> None:
    """A scenario's controller settings: with a ``kind``, settings that kind reads; without one
    (the run's controller decides, e.g. a sweep's controllers), settings that some controller
    reads (``gsmpc.study.runner.controller_config`` checks them against the run's kind)."""
    if not settings:  # most scenarios (and every sweep point of a plant axis): nothing to check
        return
    settings = dict(settings)
    if "kind" in settings:
        kind = settings.pop("kind")
        if kind not in CONTROLLERS:
            raise SettingsError(f"controller.kind must be one of {', '.join(map(repr, CONTROLLERS))}, got {kind!r}")
        ControllerConfig(kind=kind).with_settings(settings)
        return
    errors = []
    for kind in CONTROLLERS:
        try:
            ControllerConfig(kind=kind).with_settings(settings)
            return
        except SettingsError as e:
            errors.append(e)
    if any("is not a setting of" not in str(e) for e in errors):  # a bad value: the first kind's words
        raise next(e for e in errors if "is not a setting of" not in str(e))
    raise SettingsError(f"controller: {', '.join(settings)} is not a setting of any controller "
                        f"({', '.join(CONTROLLERS)}); e.g. {errors[0]}")
