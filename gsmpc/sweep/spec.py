"""Sweep files: a base scenario and case, the controllers, and the axes whose points are runs.

A sweep file is TOML (keys in docs/robustness.md)::

    [sweep]
    name = "eta_M"                 # the output: OUT/eta_M.parquet
    scenario = "pulse_xd20"        # a shipped scenario, or one in scenario_file
    case = "D"
    controllers = ["gsmpc", "single"]

    [[sweep.axis]]
    key = "plant.eta"              # any scenario key, dotted
    grid = { start = 5.0, stop = 20.0, num = 4 }   # or values = [...], or random = {...}

Each point's scenario is the base scenario's TOML table with the point's values written in at
their dotted keys, read again by the scenario parser (``parse_scenarios``): a sweep can set
exactly what a scenario file can, and a bad key or value is refused with the scenario file's own
rule. A bad sweep file raises ``SweepFileError`` naming the file and the key.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ..control.base import CONTROLLERS
from ..logs.files import flatten
from ..plant import PLANTS
from ..study.scenarios import CASES, SHIPPED_FILES, Scenario, ScenarioFileError, parse_scenarios, read_toml

__all__ = ["SweepFileError", "Axis", "SweepSpec", "load_sweep", "parse_sweep", "shipped_sweeps",
           "SWEEP_KEYS", "AXIS_KEYS", "DISTRIBUTIONS", "MAX_POINTS", "apply_values"]

#: Most points (runs per controller) one sweep may ask for. A million runs is some 100 core-hours
#: (docs/robustness.md); beyond it an extra zero is more likely a typo than a plan.
MAX_POINTS = 1_000_000
#: From this many points on, building them (each one a scenario checked like a file's: some 0.3 ms)
#: takes seconds to minutes, and ``load_sweep``'s ``progress(done, total)`` is called every 10 %.
PROGRESS_POINTS = 20_000

#: Random-axis distributions -> their parameters (all required besides n and seed).
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "loguniform": ("low", "high"),
    "normal": ("mean", "std"),
    "integers": ("low", "high"),  # low .. high inclusive
}

#: [sweep] keys -> meaning (the first five are a contract: users' sweep files rely on them).
SWEEP_KEYS: dict[str, str] = {
    "name": "required; names the output OUT/NAME.parquet (letters, digits, '_', '-')",
    "scenario": "required; a shipped scenario, or one defined in scenario_file",
    "scenario_file": "optional; a scenario file (a path relative to the sweep file)",
    "case": f"required; the case letter, one of {', '.join(CASES)}",
    "controllers": "required; controller names from the registry",
    "controllers_if_registered": "optional; also run these controllers where they are registered",
    "set": "optional table; dotted scenario keys set at every point (e.g. duration, x_d)",
    "combine": "optional; 'product' (default: every combination of the axes) or 'zip' (axes side by side)",
    "plant": f"optional; the simulated plant, one of {', '.join(PLANTS)} (default mujoco)",
    "stop_on_fall": "optional bool; end a run when the pole falls (default true: the rest says nothing)",
    "description": "optional; one line of text",
    "axis": "[[sweep.axis]] tables: key plus one of grid, values, random",
}
#: [[sweep.axis]] keys -> meaning.
AXIS_KEYS: dict[str, str] = {
    "key": "required; a dotted scenario key (plant.eta, initial.theta, x_d, seed, duration, f_m.peak, ...)",
    "grid": "{ start, stop, num, log = false }: num values from start to stop (geometric with log = true)",
    "values": "a list of values",
    "random": "{ distribution, n, seed, ... }: n draws; distributions " +
              ", ".join(f"{k} ({', '.join(v)})" for k, v in DISTRIBUTIONS.items()),
}

NAME_RE = re.compile(r"[A-Za-z0-9_-]+")  # the whole name (fullmatch: "$" would let a final newline in)
#: A dotted scenario key (the whole key).
KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


class SweepFileError(ValueError):
    """A sweep file that cannot be used; the message names the file, the key and the rule."""


@dataclass(frozen=True)
class Axis:
    """One swept scenario key and its values, in order."""

    key: str
    values: tuple


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file. ``points`` are the axis values of each point (one tuple per point, in
    ``axes`` order) and ``scenarios`` the scenario of each point, validated."""

    name: str
    scenario: str
    case: str
    controllers: tuple[str, ...]
    axes: tuple[Axis, ...]
    points: tuple[tuple, ...]
    scenarios: tuple[Scenario, ...] = field(repr=False)
    plant: str = "mujoco"
    stop_on_fall: bool = True
    combine: str = "product"
    settings: Mapping[str, Any] = field(default_factory=dict)  # the [sweep.set] table
    description: str = ""
    source: str = ""
    document: Mapping[str, Any] = field(default_factory=dict, repr=False)  # the file as read

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(a.key for a in self.axes)

    @property
    def runs(self) -> int:
        return len(self.points) * len(self.controllers)


def _err(source: str, key: str, msg: str) -> SweepFileError:
    return SweepFileError(f"{source}: {key} {msg}")


# -- the base scenario's TOML data and dotted overrides -----------------------------------------------

def _scenario_tables(doc: Any, source: str) -> dict[str, dict]:
    tables = doc.get("scenario") if isinstance(doc, dict) else None
    if not isinstance(tables, list):
        raise SweepFileError(f"{source}: no [[scenario]] tables")
    return {t["name"]: t for t in tables if isinstance(t, dict) and isinstance(t.get("name"), str)}


def _shipped_tables() -> dict[str, tuple[dict, str]]:
    """Every shipped scenario's TOML table and the file it is in (paper.toml, beyond.toml)."""
    out: dict[str, tuple[dict, str]] = {}
    for name in SHIPPED_FILES.values():
        text = resources.files("gsmpc.study").joinpath(name).read_text(encoding="utf-8")
        out.update({k: (t, name) for k, t in _scenario_tables(tomllib.loads(text), name).items()})
    return out


def _base_table(name: str, scenario_file: Path | None, source: str) -> tuple[dict, str]:
    """The TOML table of the base scenario and the file it came from."""
    pool: dict[str, tuple[dict, str]] = _shipped_tables()
    if scenario_file is not None:
        try:
            doc = read_toml(scenario_file)
        except OSError as e:
            raise _err(source, "sweep.scenario_file", f"cannot be read: {e.strerror or e} ({scenario_file})") from None
        except ValueError as e:
            raise _err(source, "sweep.scenario_file", f"{e} ({scenario_file})") from None
        try:
            parse_scenarios(doc, str(scenario_file))  # the whole file must be valid
        except ScenarioFileError as e:
            raise _err(source, "sweep.scenario_file", f"is not a valid scenario file: {e}") from None
        pool.update({k: (t, str(scenario_file)) for k, t in _scenario_tables(doc, str(scenario_file)).items()})
    if name not in pool:
        raise _err(source, "sweep.scenario", f"{name!r} is not a known scenario; valid: {', '.join(pool)}")
    return pool[name]


def apply_values(table: Mapping[str, Any], values: Mapping[str, Any]) -> dict:
    """A copy of a scenario's TOML table with each dotted key set (sub-tables created as needed)."""
    out = copy.deepcopy(dict(table))
    for key, value in values.items():
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            child = node.get(p)
            if not isinstance(child, dict):
                child = {} if child is None else child  # a non-table is left for the parser to refuse
                node[p] = child
            node = child
        if not isinstance(node, dict):
            raise ScenarioFileError(f"{key} cannot be set: {'.'.join(parts[:-1])} is not a table")
        node[parts[-1]] = value
    return out


def _scenario(table: Mapping[str, Any], values: Mapping[str, Any], where: str) -> Scenario:
    doc = {"scenario": [apply_values(table, values)]}
    (sc,) = parse_scenarios(doc, where).values()
    return sc


# -- axes ---------------------------------------------------------------------------------------------

def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _plain(v: Any) -> Any:
    """numpy scalars -> Python numbers (the scenario parser checks Python types)."""
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _grid(g: Any, where: str, source: str) -> tuple:
    if not isinstance(g, dict):
        raise _err(source, where, f"must be a table {{ start, stop, num }}, got {g!r}")
    unknown = sorted(set(g) - {"start", "stop", "num", "log"})
    if unknown:
        raise _err(source, f"{where}.{unknown[0]}", "is not a grid key; valid: start, stop, num, log")
    for k in ("start", "stop"):
        if not _is_number(g.get(k)) or not math.isfinite(g[k]):
            raise _err(source, f"{where}.{k}", f"must be a finite number, got {g.get(k)!r}")
    num = g.get("num")
    if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= MAX_POINTS:
        raise _err(source, f"{where}.num", f"must be an integer in 1 .. {MAX_POINTS}, got {num!r}")
    log = g.get("log", False)
    if not isinstance(log, bool):
        raise _err(source, f"{where}.log", f"must be true or false, got {log!r}")
    a, b = g["start"], g["stop"]
    if log:
        if not (a > 0 and b > 0):
            raise _err(source, where, f"with log = true needs start and stop > 0, got {a!r}, {b!r}")
        vals = np.geomspace(a, b, num)
    else:
        vals = np.linspace(a, b, num)
    if isinstance(a, int) and isinstance(b, int) and not log and np.all(vals == np.round(vals)):
        return tuple(int(v) for v in np.round(vals))  # an integer grid stays integers (seeds)
    return tuple(float(v) for v in vals)


def _random(r: Any, where: str, source: str) -> tuple:
    if not isinstance(r, dict):
        raise _err(source, where, f"must be a table {{ distribution, n, seed, ... }}, got {r!r}")
    dist = r.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise _err(source, f"{where}.distribution",
                   f"must be one of {', '.join(repr(d) for d in DISTRIBUTIONS)}, got {dist!r}")
    params = DISTRIBUTIONS[dist]
    unknown = sorted(set(r) - {"distribution", "n", "seed", *params})
    if unknown:
        raise _err(source, f"{where}.{unknown[0]}",
                   f"is not a key of a {dist!r} axis; valid: distribution, n, seed, {', '.join(params)}")
    n, seed = r.get("n"), r.get("seed")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_POINTS:
        raise _err(source, f"{where}.n", f"must be an integer in 1 .. {MAX_POINTS}, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _err(source, f"{where}.seed", f"must be an integer >= 0 (the draws must be repeatable), got {seed!r}")
    for k in params:
        if not _is_number(r.get(k)) or not math.isfinite(r[k]):
            raise _err(source, f"{where}.{k}", f"is required for {dist!r} and must be a finite number, got {r.get(k)!r}")
    rng = np.random.default_rng(seed)
    if dist == "uniform":
        lo, hi = r["low"], r["high"]
        if not lo < hi:
            raise _err(source, where, f"needs low < high, got {lo!r}, {hi!r}")
        return tuple(float(v) for v in rng.uniform(lo, hi, n))
    if dist == "loguniform":
        lo, hi = r["low"], r["high"]
        if not 0 < lo < hi:
            raise _err(source, where, f"needs 0 < low < high, got {lo!r}, {hi!r}")
        return tuple(float(v) for v in np.exp(rng.uniform(math.log(lo), math.log(hi), n)))
    if dist == "normal":
        if not r["std"] >= 0:
            raise _err(source, f"{where}.std", f"must be >= 0, got {r['std']!r}")
        return tuple(float(v) for v in rng.normal(r["mean"], r["std"], n))
    lo, hi = r["low"], r["high"]  # integers
    if not (isinstance(lo, int) and isinstance(hi, int) and lo <= hi):
        raise _err(source, where, f"needs integers low <= high, got {lo!r}, {hi!r}")
    return tuple(int(v) for v in rng.integers(lo, hi, n, endpoint=True))


def _axis(t: Any, i: int, source: str) -> Axis:
    where = f"sweep.axis[{i}]"
    if not isinstance(t, dict):
        raise _err(source, where, f"must be a table, got {t!r}")
    unknown = sorted(set(t) - set(AXIS_KEYS))
    if unknown:
        raise _err(source, f"{where}.{unknown[0]}", f"is not an axis key; valid keys: {', '.join(AXIS_KEYS)}")
    key = t.get("key")
    if not isinstance(key, str) or not KEY_RE.fullmatch(key):
        raise _err(source, f"{where}.key", f"must be a dotted scenario key such as 'plant.eta', got {key!r}")
    if key == "name":
        raise _err(source, f"{where}.key", "'name' cannot be swept (it names the base scenario)")
    given = [k for k in ("grid", "values", "random") if k in t]
    if len(given) != 1:
        raise _err(source, f"axis {key!r}", f"needs exactly one of grid, values, random; got {given or 'none'}")
    kind = given[0]
    where = f"axis {key!r} {kind}"
    if kind == "grid":
        vals = _grid(t["grid"], where, source)
    elif kind == "random":
        vals = _random(t["random"], where, source)
    else:
        vals = t["values"]
        if not isinstance(vals, list) or not vals:
            raise _err(source, where, f"must be a non-empty list, got {vals!r}")
        if len(vals) > MAX_POINTS:
            raise _err(source, where, f"has {len(vals)} values; at most {MAX_POINTS}")
        vals = tuple(_plain(v) for v in vals)
        if key == "cases":
            raise _err(source, "axis 'cases'", "cannot be swept: a sweep runs one case (sweep.case); run one "
                       "sweep per case")
        lists = [v for v in vals if isinstance(v, (list, dict))]
        if lists:
            raise _err(source, where, f"must be numbers or strings, got {lists[0]!r}")
    if len(set(vals)) != len(vals) and kind != "random":
        raise _err(source, where, "repeats a value (each point is a row, keyed by its values)")
    return Axis(key, tuple(vals))


# -- the file -----------------------------------------------------------------------------------------

def _string_list(v: Any, key: str, source: str) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(c, str) for c in v):
        raise _err(source, key, f"must be a list of controller names from {list(CONTROLLERS)}, got {v!r}")
    return tuple(v)


def parse_sweep(doc: Mapping[str, Any], source: str, base_dir: Path | None = None,
                progress: Callable[[int, int], None] | None = None) -> SweepSpec:
    """A sweep from a parsed TOML document; ``source`` names the file in messages and ``base_dir``
    is where a relative ``scenario_file`` is looked for."""
    if set(doc) != {"sweep"}:
        extra = sorted(set(doc) - {"sweep"})
        raise SweepFileError(f"{source}: unknown top-level key {extra[0]!r}; a sweep file holds one [sweep] table"
                             if extra else f"{source}: no [sweep] table")
    s = doc["sweep"]
    if not isinstance(s, dict):
        raise _err(source, "sweep", "must be a table")
    unknown = sorted(set(s) - set(SWEEP_KEYS))
    if unknown:
        raise _err(source, f"sweep.{unknown[0]}", f"is not a sweep key; valid keys: {', '.join(SWEEP_KEYS)}")
    for req in ("name", "scenario", "case", "controllers"):
        if req not in s:
            raise _err(source, f"sweep.{req}", f"is required ({SWEEP_KEYS[req]})")
    name = s["name"]
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise _err(source, "sweep.name", f"must be letters, digits, '_' and '-', got {name!r}")
    case = s["case"]
    if case not in CASES:
        raise _err(source, "sweep.case", f"must be one of {', '.join(CASES)}, got {case!r}")
    wanted = _string_list(s["controllers"], "sweep.controllers", source)
    if not wanted:
        raise _err(source, "sweep.controllers", "must name at least one controller")
    bad = [c for c in wanted if c not in CONTROLLERS]
    if bad:
        raise _err(source, "sweep.controllers", f"has unknown controller(s) {bad}; valid controllers: "
                   f"{', '.join(CONTROLLERS)}")
    optional = _string_list(s.get("controllers_if_registered", []), "sweep.controllers_if_registered", source)
    controllers = tuple(dict.fromkeys(wanted + tuple(c for c in optional if c in CONTROLLERS)))
    plant = s.get("plant", "mujoco")
    if plant not in PLANTS:
        raise _err(source, "sweep.plant", f"must be one of {', '.join(PLANTS)}, got {plant!r}")
    stop_on_fall = s.get("stop_on_fall", True)
    if not isinstance(stop_on_fall, bool):
        raise _err(source, "sweep.stop_on_fall", f"must be true or false, got {stop_on_fall!r}")
    combine = s.get("combine", "product")
    if combine not in ("product", "zip"):
        raise _err(source, "sweep.combine", f"must be 'product' or 'zip', got {combine!r}")
    description = s.get("description", "")
    if not isinstance(description, str):
        raise _err(source, "sweep.description", f"must be a string, got {description!r}")
    settings = s.get("set", {})
    if not isinstance(settings, dict):
        raise _err(source, "sweep.set", f"must be a table of dotted scenario keys, got {settings!r}")
    settings = flatten(settings)

    scenario = s["scenario"]
    if not isinstance(scenario, str):
        raise _err(source, "sweep.scenario", f"must be a scenario name, got {scenario!r}")
    sfile = s.get("scenario_file")
    if sfile is not None:
        if not isinstance(sfile, str):
            raise _err(source, "sweep.scenario_file", f"must be a path, got {sfile!r}")
        sfile = Path(sfile) if Path(sfile).is_absolute() or base_dir is None else base_dir / sfile
    table, origin = _base_table(scenario, sfile, source)
    try:
        _scenario(table, settings, origin)
    except ScenarioFileError as e:
        raise _err(source, "sweep.set", f"gives a bad scenario: {e}") from None
    table = apply_values(table, settings)

    raw_axes = s.get("axis", [])
    if not isinstance(raw_axes, list) or not raw_axes:
        raise _err(source, "sweep.axis", "needs at least one [[sweep.axis]] table")
    axes = tuple(_axis(t, i, source) for i, t in enumerate(raw_axes))
    keys = [a.key for a in axes]
    dup = [k for k in keys if keys.count(k) > 1]
    if dup:
        raise _err(source, f"axis {dup[0]!r}", "is given twice")
    clash = [k for k in keys if k in settings]
    if clash:
        raise _err(source, f"axis {clash[0]!r}", "is also in [sweep.set]; give it in one place")
    if "controller" in keys:
        raise _err(source, "axis 'controller'", "is not a scenario key (controllers are sweep.controllers)")

    # Each value alone first, so that a bad one is named with its axis.
    for a in axes:
        for v in dict.fromkeys(a.values):
            try:
                _scenario(table, {a.key: v}, origin)
            except ScenarioFileError as e:
                raise _err(source, f"axis {a.key!r} value {v!r}", f"gives a bad scenario: {e}") from None
    if combine == "zip":
        n = {len(a.values) for a in axes}
        if len(n) != 1:
            raise _err(source, "sweep.combine", f"= 'zip' needs axes of one length; got {[len(a.values) for a in axes]}")
        points = tuple(zip(*(a.values for a in axes)))
    else:
        total = math.prod(len(a.values) for a in axes)
        if total > MAX_POINTS:
            raise _err(source, "sweep.axis", f"make {total} points; at most {MAX_POINTS}")
        points = tuple(itertools.product(*(a.values for a in axes)))
    if len(set(points)) != len(points):
        raise _err(source, "sweep.axis", "give the same point twice (a random axis drew a value twice?); "
                   "each point is one row, keyed by its values")
    scenarios = []
    every = max(1, len(points) // 10) if progress is not None and len(points) >= PROGRESS_POINTS else 0
    for i, p in enumerate(points):
        if every and i % every == 0:
            progress(i, len(points))
        try:
            scenarios.append(_scenario(table, dict(zip(keys, p)), origin))
        except ScenarioFileError as e:
            where = ", ".join(f"{k} = {v!r}" for k, v in zip(keys, p))
            raise _err(source, f"point ({where})", f"gives a bad scenario: {e}") from None
    _check_controllers(scenarios, controllers, source)
    return SweepSpec(name, scenario, case, controllers, axes, points, tuple(scenarios), plant, stop_on_fall,
                     combine, settings, description, source, dict(doc))


def _check_controllers(scenarios, controllers, source: str) -> None:
    """Every controller of the sweep reads every controller setting its points set (each distinct
    set of settings checked once per controller)."""
    from ..study.runner import RunOptions, controller_config

    seen = {}
    for sc in scenarios:
        seen.setdefault(sc.controller, sc)
    for sc in seen.values():
        for c in controllers:
            try:
                controller_config(sc, RunOptions(set=(("controller.kind", c),)))
            except ValueError as e:
                raise _err(source, "sweep.controllers", f"{c!r} cannot run these points: {e}") from None


def load_sweep(path, progress: Callable[[int, int], None] | None = None) -> SweepSpec:
    """The sweep of a TOML file, or a shipped sweep by name (``shipped_sweeps``)."""
    p = Path(path)
    if not p.exists() and str(path) in shipped_sweeps():
        res = resources.files(__package__).joinpath(shipped_sweeps()[str(path)])
        return parse_sweep(tomllib.loads(res.read_text(encoding="utf-8")), f"{path} (shipped)", None, progress)
    try:
        doc = read_toml(p)
    except OSError as e:
        raise SweepFileError(f"{p}: cannot read the sweep file ({e.strerror or e}); shipped sweeps: "
                             f"{', '.join(shipped_sweeps())}") from None
    except ValueError as e:
        raise SweepFileError(f"{p}: {e}") from None
    return parse_sweep(doc, str(p), p.parent, progress)


def shipped_sweeps() -> dict[str, str]:
    """The sweeps shipped beside this module: name -> file name."""
    return {f.name[: -len(".toml")]: f.name for f in resources.files(__package__).iterdir()
            if f.name.endswith(".toml")}
