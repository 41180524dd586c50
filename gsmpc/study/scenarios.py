"""Scenarios as data: frozen, named configurations read from TOML files (``tomllib``).

The paper's six ship in ``paper.toml`` beside this module; a user's own file is read the same way
(``load_scenarios(path)``, ``python -m gsmpc.sim --scenario-file my.toml``). The keys, their units
and their ranges are the table ``SCENARIO_KEYS`` (``gsmpc.study.scenario_rules``, with the other
rules) and docs/scenarios.md; the TOML reader and parser are ``gsmpc.study.scenario_file``. A bad
file raises ``ScenarioFileError`` naming the file, the scenario, the key and what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Mapping

from ..control.estimator import EstimatorSettings
from ..control.mpc import MPCSettings
from ..settings import apply
from ..model.params import PARAMS, Params
from ..plant.sensors import ENCODERS, SensorSettings
from .disturbances import DEFAULT_SEED, DISTURBANCES, Disturbance, DisturbanceSpec
from .scenario_file import MAX_FILE_BYTES, ScenarioFileError, parse_scenario_tables, read_scenario_file, read_toml  # noqa: F401
from .scenario_rules import (INITIAL_RULES, PLANT_RULES, CASES, DEFAULT_DURATION, ESTIMATOR_KINDS,  # noqa: F401
                             INITIAL_KEYS, MAX_DURATION, MAX_NAME, MIN_DURATION, OWN_ESTIMATOR, PLANT_KEYS,
                             SCENARIO_KEYS, cases_rule, frozen_value, string_rule, check_controller)

__all__ = ["CASES", "Scenario", "SCENARIOS", "SHIPPED_FILES", "get_scenario", "load_scenarios",
           "parse_scenarios", "shipped_scenarios", "all_shipped", "DEFAULT_DURATION", "MAX_DURATION", "UnknownScenario",
           "ScenarioFileError", "SCENARIO_KEYS", "PLANT_KEYS", "INITIAL_KEYS", "ESTIMATOR_KINDS", "OWN_ESTIMATOR",
           "MAX_PLANT_RATE", "MIN_DURATION", "MAX_NAME", "read_toml", "MAX_FILE_BYTES", "validate"]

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


class UnknownScenario(KeyError):
    def __str__(self) -> str:
        return self.args[0]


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
    command line's ``--controller`` and ``--set`` override them in turn); allow_fall: the pole
    may pass 90 deg without failing the case or stopping a run (a swing-up); cart_bound: |x - x_d|
    must stay within this for the whole run [m] (None: no bound).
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
    allow_fall: bool = False
    cart_bound: float | None = None  # [m]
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
        if self.allow_fall:
            extra.append("falls allowed")
        if self.cart_bound is not None:
            extra.append(f"cart within {self.cart_bound:g} m of x_d")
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
    check("cases", cases_rule, list(sc.cases))
    object.__setattr__(sc, "cases", tuple(sc.cases))
    if sc.settle_by is not None:
        check("settle_by", SCENARIO_KEYS["settle_by"][0], sc.settle_by)
    check("allow_fall", SCENARIO_KEYS["allow_fall"][0], sc.allow_fall)
    if sc.cart_bound is not None:
        check("cart_bound", SCENARIO_KEYS["cart_bound"][0], sc.cart_bound)
    for key in ("figure", "text"):
        check(key, string_rule, getattr(sc, key))
    plant = sc.plant
    if not isinstance(plant, tuple) or not all(isinstance(kv, tuple) and len(kv) == 2 for kv in plant):
        raise ValueError(f"plant must be (key, value) pairs of {', '.join(PLANT_KEYS)}, got {plant!r}")
    keys = [k for k, _ in plant]
    if len(set(keys)) != len(keys):
        raise ValueError(f"plant sets a key twice: {keys}")
    for k, v in plant:
        if k not in PLANT_RULES:
            raise ValueError(f"plant.{k} is not a plant key; valid keys: {', '.join(PLANT_KEYS)}")
        check(f"plant.{k}", PLANT_RULES[k], v)
    initial = tuple(sc.initial) if isinstance(sc.initial, (list, tuple)) else sc.initial
    if not isinstance(initial, tuple) or len(initial) != len(INITIAL_KEYS):
        raise ValueError(f"initial must be the four numbers [{', '.join(INITIAL_KEYS)}], got {sc.initial!r}")
    for k, v in zip(INITIAL_KEYS, initial):
        check(f"initial.{k}", INITIAL_RULES[k], v)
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
        object.__setattr__(sc, key, tuple((k, frozen_value(v)) for k, v in pairs))
    check_controller(dict(sc.controller))
    apply(EstimatorSettings(), dict(sc.estimator_settings), "estimator.")
    if not isinstance(sc.sensor, SensorSettings):
        raise ValueError(f"sensor must be a SensorSettings, got {sc.sensor!r}")
    try:
        sc.sensor.delay_steps(DEFAULT_TS)
    except ValueError as e:
        raise ValueError(f"sensor.delay: {e}") from None


def parse_scenarios(doc: Mapping[str, Any], source: str) -> dict[str, Scenario]:
    """Scenarios from a parsed TOML document (``[[scenario]]`` tables); ``source`` names the file
    in messages. Raises ScenarioFileError."""
    return parse_scenario_tables(doc, source, Scenario)


def load_scenarios(path) -> dict[str, Scenario]:
    """The scenarios of a TOML file, by name, in file order. Raises ScenarioFileError."""
    return read_scenario_file(path, Scenario)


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
