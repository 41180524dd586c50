"""One shape for the package's name tables: controllers, plants, estimators, sinks, QP solvers
and disturbances.

A ``Registry`` maps a name to an ``Entry``: the ``target`` ("module:attr", imported on first
``load``), one line of ``help``, and, in a subclass of ``Entry``, the table's own fields (e.g. a
sink's scope and capabilities). It is a read-only mapping: iteration gives the names in the order
registered, ``in``, ``len`` and ``list`` work as on a dict. An unknown name raises one error, in
one text: ``unknown {what} {name!r}; valid {what}s: a, b, c``; it is a KeyError (so that
``Mapping.get`` and ``in`` work) and a ValueError (what the public ``make_*`` functions raise).

This module imports nothing of the package and nothing heavy: a table is cheap to define, and
a target's module (casadi, mujoco, ...) is imported only when ``load`` asks for it.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

__all__ = ["Entry", "Registry", "UnknownName"]


@dataclass(frozen=True)
class Entry:
    """One name's entry: ``target`` "module:attr", imported on first use; one line of help."""

    target: str
    help: str = ""

    def __post_init__(self) -> None:
        module, sep, attr = self.target.partition(":")
        if not (module and sep and attr) or ":" in attr:
            raise ValueError(f"registry target must be 'module:attr', got {self.target!r}")

    @property
    def module(self) -> str:
        return self.target.partition(":")[0]

    @property
    def attr(self) -> str:
        return self.target.partition(":")[2]


class UnknownName(KeyError, ValueError):
    """A name that is not in a registry; the message lists the valid ones."""

    def __init__(self, what: str, name: object, valid: tuple[str, ...]):
        super().__init__(f"unknown {what} {name!r}; valid {what}s: {', '.join(valid)}")
        self.what, self.name, self.valid = what, name, valid

    def __str__(self) -> str:  # KeyError's own would quote the message
        return str(self.args[0])


E = TypeVar("E", bound=Entry)


class Registry(Mapping[str, E], Generic[E]):
    """name -> Entry, in the order given. ``what`` names the kind of thing in the error text.

    Entries are given as ``Entry`` objects, or as a "module:attr" string or a
    ("module:attr", help) pair, which become plain ``Entry`` objects.
    """

    def __init__(self, what: str, entries: Mapping[str, E | str | tuple[str, str]]):
        self.what = what
        self._entries: dict[str, E] = {}
        for name, e in entries.items():
            if isinstance(e, str):
                e = Entry(e)
            elif isinstance(e, tuple):
                e = Entry(*e)
            if not isinstance(e, Entry):
                raise TypeError(f"{what} {name!r}: an entry must be an Entry, 'module:attr' or (target, help)")
            self._entries[name] = e  # type: ignore[assignment]
        self._loaded: dict[str, Any] = {}

    def __getitem__(self, name: str) -> E:
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise UnknownName(self.what, name, tuple(self._entries)) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.what!r}, {list(self._entries)})"

    def check(self, name: str) -> str:
        """``name`` if it is registered, else the UnknownName error."""
        self[name]
        return name

    def load(self, name: str) -> Any:
        """The attribute ``name``'s target names, its module imported on first use."""
        try:
            return self._loaded[name]
        except (KeyError, TypeError):
            pass
        entry = self[name]
        value = getattr(importlib.import_module(entry.module), entry.attr)
        self._loaded[name] = value
        return value

    def name_of(self, attr: str) -> str | None:
        """The first name whose target's attribute is called ``attr``; None if none is."""
        return next((n for n, e in self._entries.items() if e.attr == attr), None)
