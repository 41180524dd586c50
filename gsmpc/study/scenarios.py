"""Scenarios as data: frozen, named configurations read from TOML files (``tomllib``).

The paper's six ship in ``paper.toml`` beside this module; a user's own file is read the same way
(``load_scenarios(path)``, ``python -m gsmpc.sim --scenario-file my.toml``). The keys, their units
and their ranges are the table ``SCENARIO_KEYS`` below and docs/scenarios.md. A bad file raises
``ScenarioFileError`` naming the file, the scenario, the key and what is allowed.
"""

from __future__ import annotations

import math
import re
import stat
import tomllib
from dataclasses import dataclass, field
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping

from ..control.base import CONTROLLERS, ControllerConfig
from ..control.estimator import ESTIMATORS, EstimatorSettings
from ..control.mpc import MPCSettings
from ..settings import SettingsError, apply, keys
from ..model.params import PARAMS, Params
from ..plant.sensors import ENCODERS, FULL_STATE, MAX_DELAY, SensorSettings
from .disturbances import DEFAULT_SEED, DISTURBANCES, MIN_HOLD, Disturbance, DisturbanceSpec

__all__ = ["CASES", "Scenario", "SCENARIOS", "SHIPPED_FILES", "get_scenario", "load_scenarios",
           "parse_scenarios", "shipped_scenarios", "all_shipped", "DEFAULT_DURATION", "MAX_DURATION", "UnknownScenario",
           "ScenarioFileError", "SCENARIO_KEYS", "PLANT_KEYS", "INITIAL_KEYS", "ESTIMATOR_KINDS", "OWN_ESTIMATOR",
           "MAX_PLANT_RATE", "MIN_DURATION", "MAX_NAME", "read_toml", "MAX_FILE_BYTES", "validate"]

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

#: Case letter -> (f_m on, f_M on), paper section 4: A nominal, B f_m, C f_M, D both.
CASES: dict[str, tuple[bool, bool]] = {"A": (False, False), "B": (True, False), "C": (False, True), "D": (True, True)}

#: The plant parameters a scenario may change (applied to the simulated plant only).
PLANT_KEYS = ("M", "m", "l", "eta")
#: The initial state's keys [m, m/s, rad, rad/s].
INITIAL_KEYS = ("x", "x_dot", "theta", "theta_dot")

NAME_RE = re.compile(r"^[a-z0-9_-]+$")

#: The default controller's period [s], against which a scenario's sensor delay must be whole
#: periods when it is read (a controller with another period is checked again at run time).
DEFAULT_TS = MPCSettings().Ts

#: The fastest rate [1/s] a scenario's plant may have, so that the 1 ms RK4 step integrates it:
#: RK4 is stable for |lambda dt| up to 2.79 on the real axis and 2.83 on the imaginary one, i.e.
#: 2785 1/s at dt = 1 ms (measured on MuJoCo: eta / M = 2700 1/s integrates, 3000 1/s diverges).
#: The plant's fastest rates are the slider's damping on the cart alone, eta / M (the pole adds
#: mass only away from upright), and the pole's swing, sqrt(g (M + m) / (M l)). 2000 1/s keeps a
#: margin of 1.4; beyond it a run would diverge, which the loop reports (``DIVERGED_STATE``).
MAX_PLANT_RATE = 2000.0  # [1/s]

#: ``[scenario.estimator] kind = "own"``: the controller's own filter (``Controller.ESTIMATOR``:
#: kalman for the GSMPC, ekf for tracking), whichever controller runs the scenario.
OWN_ESTIMATOR = "own"
#: The estimator kinds a scenario may name: a registered estimator, or the controller's own.
ESTIMATOR_KINDS = (*ESTIMATORS, OWN_ESTIMATOR)


class UnknownScenario(KeyError):
    def __str__(self) -> str:
        return self.args[0]


class ScenarioFileError(ValueError):
    """A scenario file that cannot be used; the message names file, scenario, key and the rule."""


@dataclass(frozen=True)
class Scenario:
    """A step X0 -> x_d with the cases A-D of its disturbances (f_m on the pole, f_M on the cart).

    plant: parameters of the simulated plant that differ from Table 1 (the controller keeps the
    nominal model); initial: X0; settle_by: case A's settle deadline [s] (None: derived by
    ``gsmpc.study.metrics.settle_deadline``); sensor: what is measured, how finely, how noisily
    and how late (``gsmpc.plant.sensors``; default the exact full state); estimator: what turns
    the reading into the state the controller sees, a name in ``ESTIMATOR_KINDS`` (None, the
    default: none for the exact sensor, as the paper ran it, else the controller's own filter;
    ``estimator_for``); estimator_settings: the filter's settings that differ from
    ``EstimatorSettings``' defaults; controller: the controller's kind and settings
    (``ControllerConfig.with_settings`` keys) that the scenario asks for, over the run's (the
    command line's ``--controller`` and ``--set`` override them in turn).
    """

    name: str
    x_d: float  # [m]
    f_m: DisturbanceSpec = DisturbanceSpec()
    f_M: DisturbanceSpec = DisturbanceSpec()
    duration: float = DEFAULT_DURATION  # [s]
    cases: tuple[str, ...] = tuple(CASES)
    seed: int = DEFAULT_SEED
    plant: tuple[tuple[str, float], ...] = ()  # (key, value) of PLANT_KEYS
    initial: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # X0 [m, m/s, rad, rad/s]
    settle_by: float | None = None  # [s]
    sensor: SensorSettings = SensorSettings()  # what the controller side reads (default: exact state)
    estimator: str | None = None  # a name in ESTIMATOR_KINDS; None: estimator_for's default
    estimator_settings: tuple[tuple[str, Any], ...] = ()  # (dotted key of EstimatorSettings, value)
    controller: tuple[tuple[str, Any], ...] = ()  # ("kind" or a dotted key of ControllerConfig, value)
    figure: str = ""
    text: str = ""  # the file's description, if it gives one
    source: str = field(default="", compare=False)  # the file it came from

    def __post_init__(self) -> None:
        validate(self)
        if self.plant:
            p = self.plant_params
            rates = {"eta / M": p.eta / p.M, "sqrt(g (M + m) / (M l))": math.sqrt(p.g * (p.M + p.m) / (p.M * p.l))}
            for what, rate in rates.items():
                if not rate <= MAX_PLANT_RATE:
                    raise ValueError(f"plant: {what} = {rate:.4g} 1/s is faster than the 1 ms physics step "
                                     f"integrates (at most {MAX_PLANT_RATE:g} 1/s, docs/scenarios.md); "
                                     f"with M = {p.M:g} kg, m = {p.m:g} kg, l = {p.l:g} m, eta = {p.eta:g} kg/s")
        if self.estimator is not None and self.estimator not in ESTIMATOR_KINDS:
            raise ValueError(f"estimator.kind must be one of {', '.join(map(repr, ESTIMATOR_KINDS))}, "
                             f"got {self.estimator!r}")
        if self.estimator == "none" and not self.sensor.full:
            raise ValueError(f"estimator.kind 'none' needs the full state, but the sensor measures only "
                             f"{list(self.sensor.measure)}: name a filter ("
                             f"{', '.join(repr(k) for k in ESTIMATOR_KINDS if k != 'none')})")

    def estimator_for(self, own: str) -> str:
        """The estimator a case of this scenario runs with, for a controller whose own filter is
        ``own`` (``Controller.ESTIMATOR``): the scenario's, else none when the sensor is exact
        (the paper's exact state), else the controller's own."""
        if self.estimator is None:
            return "none" if self.sensor.exact else own
        return own if self.estimator == OWN_ESTIMATOR else self.estimator

    @property
    def plant_params(self) -> Params:
        """Table 1 with this scenario's plant changes."""
        return PARAMS.replace(**dict(self.plant)) if self.plant else PARAMS

    @property
    def noisy(self) -> bool:
        """True when a disturbance is noise: the study then judges RMS over the last seconds."""
        return self.f_m.noise or self.f_M.noise

    @property
    def description(self) -> str:
        if self.text:
            return self.text
        parts = [_spec_text(n, s) for n, s in (("f_m", self.f_m), ("f_M", self.f_M))]
        what = ", ".join(p for p in parts if p) or "no disturbances"
        extra = []
        if self.plant:
            extra.append("plant " + ", ".join(f"{k} = {v:g}" for k, v in self.plant))
        if any(self.initial):
            extra.append("X0 = [" + ", ".join(f"{v:g}" for v in self.initial) + "]")
        if not self.sensor.exact:
            extra.append(_sensor_text(self.sensor))
        if self.estimator is not None:
            extra.append(f"estimator {self.estimator}")
        if self.estimator_settings:
            extra.append("estimator " + ", ".join(f"{k} = {v}" for k, v in self.estimator_settings))
        if self.controller:
            extra.append("controller " + ", ".join(f"{k} = {v}" for k, v in self.controller))
        cases = "".join(self.cases)
        cases = "A-D" if cases == "ABCD" else ", ".join(self.cases)
        fig = f" ({self.figure})" if self.figure else ""
        return f"x_d = {self.x_d:g} m, {what}{'; ' + '; '.join(extra) if extra else ''}; cases {cases}{fig}"

    def disturbances(self, case: str, seed: int | None = None, duration: float | None = None
                     ) -> tuple[Disturbance, Disturbance]:
        """(f_m, f_M) of a case; ``seed`` overrides the scenario's noise seed."""
        if case not in CASES:
            raise ValueError(f"unknown case {case!r}; valid cases: {', '.join(CASES)}")
        on_m, on_M = CASES[case]
        seed = self.seed if seed is None else seed
        span = (duration or self.duration) + 1.0
        none = DisturbanceSpec()
        f_m = (self.f_m if on_m else none).build("f_m", seed, 0, span)
        f_M = (self.f_M if on_M else none).build("f_M", seed, 1, span)
        return f_m, f_M


def _spec_text(name: str, spec: DisturbanceSpec) -> str:
    if spec.kind == "none":
        return ""
    v = dict(spec.values)
    if spec.kind == "pulse":
        return f"{name} pulse {v['peak']:g} N at {v['t_start']:g}-{v['t_end']:g} s"
    if spec.kind == "gauss":
        return f"{name} Gaussian noise sigma {v['sigma']:g} N held {v.get('hold', 0.01) * 1e3:g} ms"
    if spec.kind == "step":
        return f"{name} constant {v['value']:g} N from {v.get('t_start', 0.0):g} s"
    return f"{name} {spec.kind}"


def _sensor_text(s: SensorSettings) -> str:
    parts = ["encoders x, theta" if s.measure == ENCODERS else "full state"]
    if s.x_resolution or s.theta_resolution:
        parts.append(f"counts {s.x_resolution * 1e3:g} mm, {s.theta_resolution * 180 / math.pi:.3g} deg")
    if s.x_sigma or s.theta_sigma:
        parts.append(f"noise {s.x_sigma * 1e3:g} mm, {s.theta_sigma * 180 / math.pi:.3g} deg")
    if s.delay:
        parts.append(f"delay {s.delay * 1e3:g} ms")
    return "sensor " + ", ".join(parts)


# -- parsing --------------------------------------------------------------------------------------

def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Number:
    """A check of one numeric key: a finite number for which ``rule`` holds, ``text`` saying the
    rule in messages. (A class, not a closure: the check runs at call time, where mutation
    testing can switch its variants on.)"""

    def __init__(self, rule: Callable[[float], bool], text: str):
        self.rule, self.text = rule, text

    def __call__(self, v) -> str | None:
        if not _is_number(v):
            return f"must be a number ({self.text}), got {v!r}"
        if not math.isfinite(v) or not self.rule(v):
            return f"must be {self.text}, got {v!r}"
        return None


def _string(v):
    return None if isinstance(v, str) else f"must be a string, got {v!r}"


def _name(v):
    if not isinstance(v, str) or not NAME_RE.match(v):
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


def _cases(v):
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
    "x_d": (_Number(lambda v: abs(v) <= 1e4, "finite, |x_d| <= 1e4"), "m", "required; the target cart position"),
    "duration": (_Number(lambda v: MIN_DURATION <= v <= MAX_DURATION, f">= {MIN_DURATION:g} and <= {MAX_DURATION:g}"), "s",
                 f"simulated time per case (default {DEFAULT_DURATION:g})"),
    "cases": (_cases, "", "cases to run (default [\"A\",\"B\",\"C\",\"D\"])"),
    "seed": (_seed, "", f"noise seed (default {DEFAULT_SEED})"),
    "settle_by": (_Number(lambda v: v > 0, "> 0"), "s", "case A's settle deadline (default: derived)"),
    "figure": (_string, "", "the figure this scenario reproduces (for the description)"),
    "description": (_string, "", "one line of text (default: generated from the keys)"),
}

_PLANT_RULES = {
    "M": _Number(lambda v: v > 0, "> 0"),
    "m": _Number(lambda v: v > 0, "> 0"),
    "l": _Number(lambda v: v > 0, "> 0"),
    "eta": _Number(lambda v: v >= 0, ">= 0"),
}
_INITIAL_RULES = {
    "x": _Number(lambda v: abs(v) <= 1e4, "finite, |x| <= 1e4"),
    "x_dot": _Number(lambda v: True, "finite"),
    "theta": _Number(lambda v: abs(v) < math.pi / 2, "in (-pi/2, pi/2): the pole above the cart"),
    "theta_dot": _Number(lambda v: True, "finite"),
}

#: Sub-tables of a scenario -> parser(table, where) returning the Scenario field(s) they set.
#: (One line per sub-table; sensors and others join here.)
SUBTABLES: dict[str, Callable[[Any, Callable[[str, str], ScenarioFileError]], dict[str, Any]]] = {}


def _table(v, key, err):
    if not isinstance(v, dict):
        raise err(key, f"must be a table, got {v!r}")
    return v


def _keys(table: Mapping, rules: Mapping, key: str, err) -> dict[str, Any]:
    unknown = sorted(set(table) - set(rules))
    if unknown:
        raise err(f"{key}.{unknown[0]}", f"is not a key of [{key}]; valid keys: {', '.join(rules)}")
    out = {}
    for k, v in table.items():
        msg = rules[k](v)
        if msg:
            raise err(f"{key}.{k}", msg)
        out[k] = float(v) if _is_number(v) else v
    return out


def _time_or_force(unit: str):
    """Times [s] must be >= 0; forces [N] finite."""
    return _Number(lambda x: x >= 0, ">= 0") if unit == "s" else _Number(lambda x: True, "finite")


def _disturbance(key: str, v, err) -> dict[str, Any]:
    """The [f_m] or [f_M] sub-table ``key``: a kind of ``DISTURBANCES`` and its keys."""
    table = dict(_table(v, key, err))
    kind = table.pop("kind", None)
    if kind not in DISTURBANCES:
        raise err(f"{key}.kind", f"must be one of {', '.join(repr(k) for k in DISTURBANCES)}, got {kind!r}")
    cls = DISTURBANCES.load(kind)
    rules = {k: _time_or_force(unit) for k, (unit, _) in cls.KEYS.items()}
    if kind == "gauss":
        rules["sigma"] = _Number(lambda x: x >= 0, ">= 0")
        rules["hold"] = _Number(lambda x: x >= MIN_HOLD, f">= {MIN_HOLD:g} (the physics step)")
    values = _keys(table, rules, key, err)
    missing = [k for k, (_, default) in cls.KEYS.items() if default is None and k not in values]
    if missing:
        raise err(f"{key}.{missing[0]}", f"is required for kind = {kind!r} (keys: {', '.join(cls.KEYS)})")
    spec = DisturbanceSpec(kind, tuple(sorted(values.items())))
    try:  # the kind's own checks (e.g. pulse times in order)
        spec.build(key, 0, 0, 1.0)
    except ValueError as e:
        raise err(key, str(e)) from None
    return {key: spec}


def _measure(v):
    if v not in (list(ENCODERS), list(FULL_STATE)):
        return f"must be {list(ENCODERS)} or the full state {list(FULL_STATE)}, got {v!r}"
    return None


_SENSOR_RULES = {
    "measure": _measure,
    "x_resolution": _Number(lambda v: 0 <= v <= 1, ">= 0 and <= 1 (an encoder count, in m)"),
    "theta_resolution": _Number(lambda v: 0 <= v <= 0.1, ">= 0 and <= 0.1 (an encoder count, in rad)"),
    "x_sigma": _Number(lambda v: 0 <= v <= 1, ">= 0 and <= 1 (in m)"),
    "theta_sigma": _Number(lambda v: 0 <= v <= 0.1, ">= 0 and <= 0.1 (in rad)"),
    "delay": _Number(lambda v: 0 <= v <= MAX_DELAY, f">= 0 and <= {MAX_DELAY:g} (in s, whole control periods)"),
}


def _sensor(v, err):
    values = _keys(_table(v, "sensor", err), _SENSOR_RULES, "sensor", err)
    return {"sensor": SensorSettings(**values)}  # it makes ``measure`` a tuple


def validate(sc: "Scenario") -> None:
    """The rules of a scenario, the same whether it comes from a file, a sweep's point or a
    script (``Scenario(...)`` runs them): each key's rule of the tables above, the disturbance
    kinds' own checks, and the delay in whole control periods. Raises ValueError naming the key.
    (Normalizes ``cases`` and ``initial`` to tuples.)"""

    def check(key: str, rule, value) -> None:
        msg = rule(value)
        if msg:
            raise ValueError(f"{key} {msg}")

    for key in ("name", "x_d", "duration", "seed"):
        check(key, SCENARIO_KEYS[key][0], getattr(sc, key))
    if not isinstance(sc.cases, (list, tuple)):
        raise ValueError(f"cases must be a list of case letters from {list(CASES)}, got {sc.cases!r}")
    check("cases", _cases, list(sc.cases))
    object.__setattr__(sc, "cases", tuple(sc.cases))
    if sc.settle_by is not None:
        check("settle_by", SCENARIO_KEYS["settle_by"][0], sc.settle_by)
    for key in ("figure", "text"):
        check(key, _string, getattr(sc, key))
    plant = sc.plant
    if not isinstance(plant, tuple) or not all(isinstance(kv, tuple) and len(kv) == 2 for kv in plant):
        raise ValueError(f"plant must be (key, value) pairs of {', '.join(PLANT_KEYS)}, got {plant!r}")
    keys = [k for k, _ in plant]
    if len(set(keys)) != len(keys):
        raise ValueError(f"plant sets a key twice: {keys}")
    for k, v in plant:
        if k not in _PLANT_RULES:
            raise ValueError(f"plant.{k} is not a plant key; valid keys: {', '.join(PLANT_KEYS)}")
        check(f"plant.{k}", _PLANT_RULES[k], v)
    initial = tuple(sc.initial) if isinstance(sc.initial, (list, tuple)) else sc.initial
    if not isinstance(initial, tuple) or len(initial) != len(INITIAL_KEYS):
        raise ValueError(f"initial must be the four numbers [{', '.join(INITIAL_KEYS)}], got {sc.initial!r}")
    for k, v in zip(INITIAL_KEYS, initial):
        check(f"initial.{k}", _INITIAL_RULES[k], v)
    object.__setattr__(sc, "initial", tuple(float(v) for v in initial))
    for key in ("f_m", "f_M"):
        spec = getattr(sc, key)
        if not isinstance(spec, DisturbanceSpec):
            raise ValueError(f"{key} must be a DisturbanceSpec, got {spec!r}")
        if spec.kind not in DISTURBANCES:
            raise ValueError(f"{key}.kind must be one of {', '.join(map(repr, DISTURBANCES))}, got {spec.kind!r}")
        try:  # the kind's own checks (its keys, times in order, the noise's hold)
            spec.build(key, 0, 0, 1.0)
        except (ValueError, TypeError, KeyError) as e:
            raise ValueError(f"{key}: {e}") from None
    for key in ("controller", "estimator_settings"):
        pairs = getattr(sc, key)
        if not isinstance(pairs, tuple) or not all(isinstance(kv, tuple) and len(kv) == 2 for kv in pairs):
            raise ValueError(f"{key} must be (key, value) pairs, got {pairs!r}")
        object.__setattr__(sc, key, tuple((k, _frozen(v)) for k, v in pairs))
    check_controller(dict(sc.controller))
    apply(EstimatorSettings(), dict(sc.estimator_settings), "estimator.")
    if not isinstance(sc.sensor, SensorSettings):
        raise ValueError(f"sensor must be a SensorSettings, got {sc.sensor!r}")
    try:
        sc.sensor.delay_steps(DEFAULT_TS)
    except ValueError as e:
        raise ValueError(f"sensor.delay: {e}") from None


def _frozen(v):
    """A setting's value as a Scenario holds it (hashable: lists become tuples)."""
    return tuple(_frozen(x) for x in v) if isinstance(v, (list, tuple)) else v


def _dotted(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A TOML table with sub-tables as dotted keys: {"plan": {"force_reserve": 5}} -> {"plan.force_reserve": 5}."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_dotted(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def check_controller(settings: dict[str, Any]) -> None:
    """A scenario's controller settings: with a ``kind``, settings that kind reads; without one
    (the run's controller decides, e.g. a sweep's controllers), settings that some controller
    reads (``gsmpc.study.runner.controller_config`` checks them against the run's kind)."""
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


def _controller(v, err):
    """[scenario.controller]: kind and that kind's settings, by name (``ControllerConfig.settings_keys``)."""
    values = _dotted(_table(v, "controller", err))
    try:
        check_controller(values)
    except SettingsError as e:
        raise err(*str(e).split(" ", 1)) from None
    return {"controller": tuple((k, _frozen(x)) for k, x in values.items())}


def _estimator_kind(v):
    if v not in ESTIMATOR_KINDS:
        return f"must be one of {', '.join(map(repr, ESTIMATOR_KINDS))}, got {v!r}"
    return None


def _estimator(v, err):
    """[scenario.estimator]: kind, and the filter's settings by name (``EstimatorSettings``)."""
    table = _dotted(_table(v, "estimator", err))
    if "kind" in table:  # else the default rule (``Scenario.estimator_for``), with these settings
        msg = _estimator_kind(table["kind"])
        if msg:
            raise err("estimator.kind", msg)
    rest = {k: x for k, x in table.items() if k != "kind"}
    try:
        apply(EstimatorSettings(), rest, "estimator.")
    except SettingsError as e:
        text = str(e).replace("valid keys: ", "valid keys: kind, ", 1)
        raise err(*text.split(" ", 1)) from None
    return {"estimator": table.get("kind"), "estimator_settings": tuple((k, _frozen(x)) for k, x in rest.items())}


def _plant(v, err):
    values = _keys(_table(v, "plant", err), _PLANT_RULES, "plant", err)
    return {"plant": tuple((k, values[k]) for k in PLANT_KEYS if k in values)}


def _initial(v, err):
    values = _keys(_table(v, "initial", err), _INITIAL_RULES, "initial", err)
    return {"initial": tuple(values.get(k, 0.0) for k in INITIAL_KEYS)}


SUBTABLES.update({"f_m": partial(_disturbance, "f_m"), "f_M": partial(_disturbance, "f_M"), "plant": _plant,
                  "initial": _initial, "sensor": _sensor, "estimator": _estimator, "controller": _controller})


def parse_scenarios(doc: Mapping[str, Any], source: str) -> dict[str, Scenario]:
    """Scenarios from a parsed TOML document; ``source`` names the file in messages."""
    if set(doc) - {"scenario"}:
        extra = sorted(set(doc) - {"scenario"})[0]
        raise ScenarioFileError(f"{source}: unknown top-level key {extra!r}; a scenario file holds "
                                "[[scenario]] tables only")
    tables = doc.get("scenario")
    if not isinstance(tables, list) or not tables:
        raise ScenarioFileError(f"{source}: no [[scenario]] tables")
    out: dict[str, Scenario] = {}
    for i, t in enumerate(tables, 1):
        label = f"scenario #{i}"
        if isinstance(t, dict) and isinstance(t.get("name"), str):
            label = f"scenario {t['name']!r}"

        def err(key: str, msg: str, label=label) -> ScenarioFileError:
            return ScenarioFileError(f"{source}: {label}: {key} {msg}")

        if not isinstance(t, dict):
            raise err("[[scenario]]", "must be a table")
        kw: dict[str, Any] = {}
        for k, v in t.items():
            if k in SUBTABLES:
                kw.update(SUBTABLES[k](v, err))
            elif k in SCENARIO_KEYS:
                msg = SCENARIO_KEYS[k][0](v)
                if msg:
                    raise err(k, msg)
                kw[k] = float(v) if _is_number(v) and k not in ("seed",) else v
            else:
                valid = ", ".join(list(SCENARIO_KEYS) + [f"[{s}]" for s in SUBTABLES])
                raise err(k, f"is not a scenario key; valid keys: {valid}")
        for req in ("name", "x_d"):
            if req not in kw:
                raise err(req, "is required")
        if kw["name"] in out:
            raise err("name", f"{kw['name']!r} is defined twice in the file")
        if "cases" in kw:
            kw["cases"] = tuple(kw["cases"])
        if "description" in kw:
            kw["text"] = kw.pop("description")
        try:  # the rules that tie keys together live in Scenario itself
            out[kw["name"]] = Scenario(**kw, source=source)
        except ValueError as e:
            raise ScenarioFileError(f"{source}: {label}: {e}") from None
    return out


#: The largest scenario or sweep file read [bytes]: they are text of a few kB, and the bound keeps a
#: wrong path (a device such as /dev/zero) from filling the memory.
MAX_FILE_BYTES = 10 * 2**20


def read_toml(path) -> dict[str, Any]:
    """A TOML file of the user's, parsed: a regular file of at most MAX_FILE_BYTES of UTF-8 (a
    byte-order mark is allowed). Raises OSError when it cannot be read, ValueError naming what is
    wrong otherwise (a FIFO, a device or a folder; too large; not UTF-8; malformed TOML)."""
    p = Path(path)
    st = p.stat()
    if not stat.S_ISREG(st.st_mode):
        raise ValueError("is not a regular file (a folder, a FIFO or a device)")
    if st.st_size > MAX_FILE_BYTES:
        raise ValueError(f"is {st.st_size} bytes, more than a TOML file of this kind can be ({MAX_FILE_BYTES} bytes)")
    with open(p, "rb") as fh:
        data = fh.read(MAX_FILE_BYTES + 1)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(f"is not UTF-8 text: {e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"malformed TOML: {e}") from None


def load_scenarios(path) -> dict[str, Scenario]:
    """The scenarios of a TOML file, by name, in file order."""
    path = Path(path)
    try:
        doc = read_toml(path)
    except OSError as e:
        raise ScenarioFileError(f"{path}: cannot read the scenario file ({e.strerror or e})") from None
    except ValueError as e:
        raise ScenarioFileError(f"{path}: {e}") from None
    return parse_scenarios(doc, str(path))


#: The scenario files shipped in the package: group -> file name beside this module. "paper" is
#: the paper's six (``SCENARIOS``, what ``--scenario all`` runs); "beyond" the constant pushes and
#: the sensor cases (docs/estimation.md).
SHIPPED_FILES: dict[str, str] = {"paper": "paper.toml", "beyond": "beyond.toml"}


def shipped_scenarios(group: str) -> dict[str, Scenario]:
    try:
        name = SHIPPED_FILES[group]
    except KeyError:
        raise ValueError(f"unknown scenario group {group!r}; valid: {', '.join(SHIPPED_FILES)}") from None
    res = resources.files(__package__).joinpath(name)
    doc = tomllib.loads(res.read_text(encoding="utf-8"))
    return parse_scenarios(doc, name)


#: The paper's six scenarios, by name.
SCENARIOS: dict[str, Scenario] = shipped_scenarios("paper")


def all_shipped() -> dict[str, Scenario]:
    """Every shipped scenario by name, file by file in SHIPPED_FILES' order (names are unique
    across the files)."""
    out: dict[str, Scenario] = dict(SCENARIOS)
    for group in SHIPPED_FILES:
        if group == "paper":
            continue
        for name, sc in shipped_scenarios(group).items():
            if name in out:
                raise ScenarioFileError(f"{sc.source}: scenario {name!r} is also in {out[name].source}")
            out[name] = sc
    return out


def get_scenario(name: str, scenarios: Mapping[str, Scenario] | None = None) -> Scenario:
    """A scenario by name: of ``scenarios``, or of every shipped file."""
    pool = all_shipped() if scenarios is None else scenarios
    try:
        return pool[name]
    except KeyError:
        raise UnknownScenario(
            f"unknown scenario {name!r}; valid scenarios: {', '.join(pool)} (or 'all')"
        ) from None
