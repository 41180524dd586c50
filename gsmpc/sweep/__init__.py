"""Sweeps of closed-loop runs on Dask: robustness maps, regions of attraction, Monte Carlo.

``python -m gsmpc.sweep SPEC.toml`` runs a sweep file (``spec``) on a Dask cluster (``engine``)
into a Parquet dataset (``dataset``); ``python -m gsmpc.sweep plot RESULTS`` draws it (``plots``).
Needs the optional extra: ``pip install ".[sweep]"`` (dask distributed, pyarrow). The names below
are imported on first use.
"""

from __future__ import annotations

import importlib

_NAMES = {
    "SweepSpec": "gsmpc.sweep.spec", "Axis": "gsmpc.sweep.spec", "load_sweep": "gsmpc.sweep.spec",
    "parse_sweep": "gsmpc.sweep.spec", "SweepFileError": "gsmpc.sweep.spec", "shipped_sweeps": "gsmpc.sweep.spec",
    "run_sweep": "gsmpc.sweep.engine", "SweepResult": "gsmpc.sweep.engine", "read_table": "gsmpc.sweep.dataset",
    "plot_results": "gsmpc.sweep.plots",
}

__all__ = sorted(_NAMES)


def __getattr__(name: str):
    try:
        module = _NAMES[name]
    except KeyError:
        raise AttributeError(f"module 'gsmpc.sweep' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
