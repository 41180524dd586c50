"""Shared pieces of the benchmark: the clock, statistics, the stage log, optional solvers."""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

from ..machine import NOT_INSTALLED, loadavg

__all__ = ["ns", "TOL_U", "REPO", "NOT_INSTALLED", "stats", "agreement", "stage", "loadavg", "optional",
           "median"]

ns = time.perf_counter_ns
#: [N] two answers agree when their first moves differ by at most this
TOL_U = 1e-4
REPO = Path(__file__).resolve().parents[2]
_T0 = time.perf_counter()


def stats(samples_ns) -> dict:
    """Median, p90, p99 and min of samples in ns, as microseconds."""
    a = np.asarray(samples_ns, dtype=float) / 1e3
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "median_us": float(np.median(a)), "p90_us": float(np.percentile(a, 90)),
            "p99_us": float(np.percentile(a, 99)), "min_us": float(a.min())}


def median(xs) -> float:
    return float(np.median(np.asarray(xs, dtype=float)))


def agreement(u, u_ref, active) -> dict:
    """First moves of a method against the GSMPC's (OSQP) answers."""
    d = np.abs(np.asarray(u, dtype=float) - u_ref)
    k = int(np.nanargmax(d)) if np.any(np.isfinite(d)) else 0
    return {"max_du": float(np.nanmax(d)), "n_over_tol": int(np.sum(~(d <= TOL_U))), "worst_step": k,
            "worst_step_bound_active": bool(active[k])}


def stage(text: str) -> None:
    """A progress line on stderr, with the bench's elapsed time and the load."""
    print(f"[bench {time.perf_counter() - _T0:5.0f} s, load {loadavg()}] {text}", file=sys.stderr, flush=True)


_OPTIONAL: dict[str, object] = {}


def optional(name: str):
    """An optional solver module, or None when it is not installed (imported once)."""
    if name not in _OPTIONAL:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _OPTIONAL[name] = __import__(name)
        except Exception:  # ImportError, or a broken install
            _OPTIONAL[name] = None
    return _OPTIONAL[name]
