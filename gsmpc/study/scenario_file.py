"""Scenario files: the TOML reader and parser of ``[[scenario]]`` tables.

``read_scenario_file(path, build)`` reads a user's file (``read_toml``: a bounded, regular UTF-8
file) and ``parse_scenario_tables(doc, source, build)`` turns the document into scenarios: each
top-level key by its rule (``scenario_rules.SCENARIO_KEYS``), each sub-table by its parser
(``SUBTABLES``), then ``build(**keys, source=source)``. ``gsmpc.study.scenarios`` passes its
``Scenario`` as ``build`` (its ``parse_scenarios`` and ``load_scenarios``), so this module
stands below it. A bad file raises ``ScenarioFileError`` naming the file, the scenario, the key and
what is allowed; the rules that tie keys together are ``Scenario``'s own
(``gsmpc.study.scenarios.validate``), and a ValueError of ``build`` is reported the same way.
"""

from __future__ import annotations

import stat
import tomllib
from functools import partial
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

from ..control.estimator import EstimatorSettings
from ..plant.sensors import SensorSettings
from ..settings import SettingsError, apply
from .disturbances import DISTURBANCES, MIN_HOLD, DisturbanceSpec
from .scenario_rules import (INITIAL_RULES, PLANT_RULES, SENSOR_RULES, ESTIMATOR_KINDS, INITIAL_KEYS, PLANT_KEYS,
                             SCENARIO_KEYS, dotted_keys, frozen_value, is_number, NumberRule, check_controller)

S = TypeVar("S")

__all__ = ["ScenarioFileError", "SUBTABLES", "parse_scenario_tables", "read_scenario_file", "read_toml", "MAX_FILE_BYTES"]


class ScenarioFileError(ValueError):
    """A scenario file that cannot be used; the message names file, scenario, key and the rule."""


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
        out[k] = float(v) if is_number(v) else v
    return out


def _time_or_force(unit: str):
    """Times [s] must be >= 0; forces [N] finite."""
    return NumberRule(lambda x: x >= 0, ">= 0") if unit == "s" else NumberRule(lambda x: True, "finite")


def _disturbance(key: str, v, err) -> dict[str, Any]:
    """The [f_m] or [f_M] sub-table ``key``: a kind of ``DISTURBANCES`` and its keys."""
    table = dict(_table(v, key, err))
    kind = table.pop("kind", None)
    if kind not in DISTURBANCES:
        raise err(f"{key}.kind", f"must be one of {', '.join(repr(k) for k in DISTURBANCES)}, got {kind!r}")
    cls = DISTURBANCES.load(kind)
    rules = {k: _time_or_force(unit) for k, (unit, _) in cls.KEYS.items()}
    if kind == "gauss":
        rules["sigma"] = NumberRule(lambda x: x >= 0, ">= 0")
        rules["hold"] = NumberRule(lambda x: x >= MIN_HOLD, f">= {MIN_HOLD:g} (the physics step)")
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


def _sensor(v, err):
    values = _keys(_table(v, "sensor", err), SENSOR_RULES, "sensor", err)
    return {"sensor": SensorSettings(**values)}  # it makes ``measure`` a tuple


def _controller(v, err):
    """[scenario.controller]: kind and that kind's settings, by name (``ControllerConfig.settings_keys``)."""
    values = dotted_keys(_table(v, "controller", err))
    try:
        check_controller(values)
    except SettingsError as e:
        raise err(*str(e).split(" ", 1)) from None
    return {"controller": tuple((k, frozen_value(x)) for k, x in values.items())}


def _estimator_kind(v):
    if v not in ESTIMATOR_KINDS:
        return f"must be one of {', '.join(map(repr, ESTIMATOR_KINDS))}, got {v!r}"
    return None


def _estimator(v, err):
    """[scenario.estimator]: kind, and the filter's settings by name (``EstimatorSettings``)."""
    table = dotted_keys(_table(v, "estimator", err))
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
    return {"estimator": table.get("kind"), "estimator_settings": tuple((k, frozen_value(x)) for k, x in rest.items())}


def _plant(v, err):
    values = _keys(_table(v, "plant", err), PLANT_RULES, "plant", err)
    return {"plant": tuple((k, values[k]) for k in PLANT_KEYS if k in values)}


def _initial(v, err):
    values = _keys(_table(v, "initial", err), INITIAL_RULES, "initial", err)
    return {"initial": tuple(values.get(k, 0.0) for k in INITIAL_KEYS)}


SUBTABLES.update({"f_m": partial(_disturbance, "f_m"), "f_M": partial(_disturbance, "f_M"), "plant": _plant,
                  "initial": _initial, "sensor": _sensor, "estimator": _estimator, "controller": _controller})


def parse_scenario_tables(doc: Mapping[str, Any], source: str, build: Callable[..., S]) -> dict[str, S]:
    """Scenarios from a parsed TOML document, each made by ``build``; ``source`` names the file in
    messages."""
    if set(doc) - {"scenario"}:
        extra = sorted(set(doc) - {"scenario"})[0]
        raise ScenarioFileError(f"{source}: unknown top-level key {extra!r}; a scenario file holds "
                                "[[scenario]] tables only")
    tables = doc.get("scenario")
    if not isinstance(tables, list) or not tables:
        raise ScenarioFileError(f"{source}: no [[scenario]] tables")
    out: dict[str, S] = {}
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
                kw[k] = float(v) if is_number(v) and k not in ("seed",) else v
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
        try:  # the rules that tie keys together live in the scenario type itself
            out[kw["name"]] = build(**kw, source=source)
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


def read_scenario_file(path, build: Callable[..., S]) -> dict[str, S]:
    """The scenarios of a TOML file, by name, in file order, each made by ``build``."""
    path = Path(path)
    try:
        doc = read_toml(path)
    except OSError as e:
        raise ScenarioFileError(f"{path}: cannot read the scenario file ({e.strerror or e})") from None
    except ValueError as e:
        raise ScenarioFileError(f"{path}: {e}") from None
    return parse_scenario_tables(doc, str(path), build)
