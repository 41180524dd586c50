"""The logs' file formats: the CSV contract, and the one JSON conversion every writer uses; written
through the safe-writing primitives of gsmpc.files (re-exported here: atomic_write, commit,
WriteError, stage_dir, swap_in, ...)."""

from __future__ import annotations

import csv
import dataclasses
import enum
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..files import WriteError, atomic_write, commit, discard, fsync_dir, os_cause, remove_stage, stage_dir, swap_in, temp_path  # noqa: F401,E501

__all__ = ["temp_path", "atomic_write", "commit", "discard", "jsonable", "write_json", "write_csv", "stage_dir",
           "swap_in", "remove_stage",
           "read_csv", "WriteError", "fsync_dir", "os_cause", "flatten"]


def jsonable(v: Any) -> Any:
    """A value JSON can hold: numpy scalars and arrays, tuples, paths, enums and dataclasses
    converted; NaN and infinities become null (JSON has no such numbers)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return jsonable(v.item())
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, enum.Enum):
        return jsonable(v.value)
    if isinstance(v, Path):
        return str(v)
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return jsonable(dataclasses.asdict(v))
    return str(v)


def flatten(d: dict, prefix: str = "") -> dict:
    """{"mpc": {"Ts": 0.02}} -> {"mpc.Ts": 0.02}: nested tables as dotted keys."""
    out: dict = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def write_json(path: Path, doc: Any) -> Path:
    """JSON, indented, atomically; ``doc`` through ``jsonable``."""
    text = json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n"
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return Path(path)


def _cell(v):
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v


def write_csv(path: Path, trace: dict[str, np.ndarray], columns: tuple[str, ...]) -> Path:
    """The CSV contract: a header of ``columns``, one row per control step; atomically, and the
    row count checked before the rename."""
    cols = [trace[c] for c in columns]
    n = len(cols[0]) if cols else 0

    def verify(tmp: Path) -> None:
        with open(tmp, newline="") as fh:
            rows = sum(1 for _ in fh) - 1
        if rows != n:
            raise WriteError(f"{rows} rows written, {n} expected")

    with atomic_write(path, "w", verify=verify, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for k in range(n):
            w.writerow([_cell(c[k]) for c in cols])
    return Path(path)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV written by ``write_csv``, as float arrays (booleans as 0/1; text columns as str)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = {}
    for k in (rows[0].keys() if rows else []):
        vals = [r[k] for r in rows]
        try:
            out[k] = np.array([1.0 if v == "true" else 0.0 if v == "false" else float(v) for v in vals])
        except ValueError:
            out[k] = np.array(vals, dtype=object)
    return out
