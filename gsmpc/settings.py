"""Settings as data: a frozen dataclass of settings changed by dotted keys and plain values.

Every tuning knob of the study is a field of a frozen dataclass (``MPCSettings``, ``LQRSettings``,
``TrackingSettings`` with its ``PlanSettings``, ``EstimatorSettings``, ...). This module turns
``{"horizon": 40, "plan.force_reserve": 5.0}`` into the changed dataclass, the same way for a
scenario file's ``[scenario.controller]`` table, the CLI's ``--set controller.horizon=40`` and a
sweep axis ``controller.horizon``: a new field of a settings class is a new key everywhere, with
nothing else to touch.

Values are checked against the field's annotation (a number for a float, an integer for an int,
a list of numbers for a tuple of floats, the string "none" for None where a field allows it) and
then by the class's own ``__post_init__``. A bad key or value raises ``SettingsError`` naming the
key and, for a bad key, the valid ones.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from typing import Any, Mapping

__all__ = ["SettingsError", "apply", "keys", "flat", "parse_value"]


class SettingsError(ValueError):
    """A setting that does not exist, or a value its field does not take."""


def _hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _options(annotation) -> tuple:
    """The alternatives of a union annotation (``int | None`` -> (int, NoneType)), else (annotation,)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def _is_settings(annotation) -> bool:
    return isinstance(annotation, type) and dataclasses.is_dataclass(annotation)


def keys(obj_or_cls, prefix: str = "") -> list[str]:
    """Every settable dotted key of a settings class (nested settings classes included)."""
    cls = obj_or_cls if isinstance(obj_or_cls, type) else type(obj_or_cls)
    hints = _hints(cls)
    out: list[str] = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        nested = [a for a in _options(hints[f.name]) if _is_settings(a)]
        if nested:
            out.extend(keys(nested[0], f"{prefix}{f.name}."))
        else:
            out.append(prefix + f.name)
    return out


def _coerce(key: str, value: Any, annotation) -> Any:
    """``value`` as the field ``key`` of type ``annotation`` takes it, or SettingsError."""
    options = _options(annotation)
    if value is None or (isinstance(value, str) and value.lower() == "none"):
        if type(None) in options:
            return None
        raise SettingsError(f"{key} cannot be none")
    for a in options:
        if a is type(None):
            continue
        origin = typing.get_origin(a)
        if a is bool:
            if isinstance(value, bool):
                return value
        elif a is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            if isinstance(value, float) and value.is_integer() and float not in options:
                return int(value)
        elif a is float:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
        elif a is str:
            if isinstance(value, str):
                return value
        elif isinstance(a, type) and issubclass(a, enum.Enum):
            if isinstance(value, str):
                try:
                    return a(value)
                except ValueError:
                    raise SettingsError(f"{key} must be one of {', '.join(repr(m.value) for m in a)}, "
                                        f"got {value!r}") from None
        elif origin is tuple:
            args = typing.get_args(a)
            if isinstance(value, (list, tuple)):
                if len(args) == 2 and args[1] is Ellipsis:
                    return tuple(_coerce(f"{key}[{i}]", v, args[0]) for i, v in enumerate(value))
                if len(value) == len(args):
                    return tuple(_coerce(f"{key}[{i}]", v, t) for i, (v, t) in enumerate(zip(value, args)))
                raise SettingsError(f"{key} must be a list of {len(args)} values, got {len(value)}")
    names = " or ".join(_type_name(a) for a in options)
    raise SettingsError(f"{key} must be {names}, got {value!r}")


def _type_name(a) -> str:
    if a is type(None):
        return '"none"'
    if a is float:
        return "a number"
    if a is int:
        return "an integer"
    if a is bool:
        return "true or false"
    if a is str:
        return "a string"
    if isinstance(a, type) and issubclass(a, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in a)
    if typing.get_origin(a) is tuple:
        args = typing.get_args(a)
        return "a list of numbers" if args[-1] is Ellipsis else f"a list of {len(args)} numbers"
    return getattr(a, "__name__", str(a))


def apply(obj, overrides: Mapping[str, Any], prefix: str = ""):
    """``obj`` (a frozen settings dataclass) with ``overrides`` (dotted key -> plain value) set.
    ``prefix`` is how the keys are named in messages (e.g. "controller.")."""
    if not overrides:
        return obj
    cls = type(obj)
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if head not in fields:
            raise SettingsError(f"{prefix}{key} is not a setting; valid keys: {', '.join(keys(cls))}")
        sub = [a for a in _options(hints[head]) if _is_settings(a)]
        if sub:
            if not rest:
                raise SettingsError(f"{prefix}{key} is a group of settings; give one of them: "
                                    f"{', '.join(keys(sub[0], f'{prefix}{head}.'))}")
            nested.setdefault(head, {})[rest] = value
        elif rest:
            raise SettingsError(f"{prefix}{key}: {prefix}{head} is a single setting, not a group")
        else:
            direct[head] = _coerce(prefix + key, value, hints[head])
    for head, sub_overrides in nested.items():
        current = getattr(obj, head)
        if current is None:
            current = [a for a in _options(hints[head]) if _is_settings(a)][0]()
        direct[head] = apply(current, sub_overrides, f"{prefix}{head}.")
    try:
        return dataclasses.replace(obj, **direct)
    except (ValueError, TypeError) as e:  # the class's own rules, which name their field
        raise SettingsError(f"{prefix.rstrip('.') or cls.__name__}: {e}") from None


def flat(obj, prefix: str = "") -> dict[str, Any]:
    """Every setting of ``obj`` by dotted key, as plain values (enums as their value, tuples as
    lists): what the run's metadata records."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out.update(flat(v, f"{prefix}{f.name}."))
        elif isinstance(v, enum.Enum):
            out[prefix + f.name] = v.value
        elif isinstance(v, tuple):
            out[prefix + f.name] = list(v)
        else:
            out[prefix + f.name] = v
    return out


def parse_value(text: str) -> Any:
    """A value given on the command line (``--set KEY=VALUE``), read as TOML when it is one
    (``40``, ``0.02``, ``true``, ``[100.0, 1.0, 100.0, 1.0]``, ``"text"``), else as a bare word
    (``paper``, ``none``)."""
    import tomllib

    try:
        v = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()
    if isinstance(v, float) and not math.isfinite(v):
        raise SettingsError(f"{text!r} is not a finite number")
    return v
