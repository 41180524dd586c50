"""Fixed affine maps v -> A v + b as generated Python functions, for the per-step hot path.

A 6 x 8 matrix product through NumPy costs about 1 us of call overhead per operation on this
plant's tiny vectors, several times the arithmetic. For a matrix known when the controller or
filter is built (a scheduled model, a steady-state gain) the map is written out once as Python
source: one expression per output, the matrix entries as literal constants, its zeros dropped,
and compiled with ``compile``. The call then costs only the float arithmetic: the scheduled
Kalman filter's whole step is some 3 us instead of some 30 us (docs/bench.md). No compiler, no
dependency, nothing to install, and the "compile" at construction takes well under a millisecond.

The result equals ``A @ v + b`` to rounding: the sums are formed left to right, where NumPy's
order may differ in the last bit (tests/control/test_affine.py holds it to 1e-14 relative).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["affine_function", "correction_function", "filter_function"]


def affine_function(A, b=None, name: str = "affine") -> Callable[..., tuple[float, ...]]:
    """``f(v0, v1, ..., v_{n-1}) -> (A v + b) as a tuple of floats``; A is m x n, b of length m
    (None: zero). Entries must be finite."""
    A = np.asarray(A, dtype=float)
    if A.ndim != 2:
        raise ValueError(f"affine_function needs a matrix, got an array of shape {A.shape}")
    m, n = A.shape
    b = np.zeros(m) if b is None else np.asarray(b, dtype=float).reshape(-1)
    if b.shape != (m,):
        raise ValueError(f"affine_function: b must have {m} entries, got {b.shape[0]}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        raise ValueError("affine_function: the matrix and the offset must be finite")
    rows = [_sum([(float(A[r, c]), f"v{c}") for c in range(n)], float(b[r])) for r in range(m)]
    args = ", ".join(f"v{c}" for c in range(n))
    return _define(name, args, [], rows, f"v -> A v + b, A {m} x {n}")


def correction_function(L, measured, name: str = "correct") -> Callable[..., tuple[float, ...]]:
    """The measurement update of a Kalman filter with a fixed gain, ``f(z..., y...) -> z + L (y -
    z[measured])``, in its innovation form (k subtractions, then n x k terms: fewer than the
    n x (n + k) of the same map written as one matrix). L is n x k; ``measured`` names the k
    entries of z that y reads."""
    L = np.asarray(L, dtype=float)
    n, k = L.shape
    measured = [int(i) for i in measured]
    if len(measured) != k or not all(0 <= i < n for i in measured):
        raise ValueError(f"correction_function: {k} measured entries of 0..{n - 1} needed, got {measured}")
    if not np.all(np.isfinite(L)):
        raise ValueError("correction_function: the gain must be finite")
    setup = [f"e{j} = y{j} - z{measured[j]}" for j in range(k)]
    rows = [_sum([(1.0, f"z{r}")] + [(float(L[r, j]), f"e{j}") for j in range(k)], 0.0) for r in range(n)]
    args = ", ".join([f"z{r}" for r in range(n)] + [f"y{j}" for j in range(k)])
    return _define(name, args, setup, rows, f"(z, y) -> z + L (y - z[measured]), L {n} x {k}")


def filter_function(A, b, L, measured, index: int, bounds: tuple[float, float], name: str = "filter"):
    """One period of a fixed-gain Kalman filter, for a gain that holds only in a region:
    ``f(v..., y...) -> z + L (y - z[measured])`` with the prediction ``z = A v + b``, when
    ``bounds[0] < z[index] < bounds[1]`` (an open interval: a NaN is outside it); else None,
    and the caller corrects with the gain of the region z is in.

    It is ``affine_function(A, b)`` followed by ``correction_function(L, measured)`` in one call:
    the same expressions in the same order, so the same floats, bit for bit, with one call and
    one tuple fewer on the hot path."""
    A, L = np.asarray(A, dtype=float), np.asarray(L, dtype=float)
    if A.ndim != 2 or L.ndim != 2 or L.shape[0] != A.shape[0]:
        raise ValueError(f"filter_function needs an m x n matrix and an m x k gain, got {A.shape} and {L.shape}")
    m, n = A.shape
    k = L.shape[1]
    b = np.asarray(b, dtype=float).reshape(-1)
    measured = [int(i) for i in measured]
    if b.shape != (m,) or len(measured) != k or not all(0 <= i < m for i in measured) or not 0 <= index < m:
        raise ValueError(f"filter_function: b of {m} entries, {k} measured entries and the region's entry "
                         f"among 0..{m - 1} needed, got {b.shape[0]}, {measured}, {index}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b)) and np.all(np.isfinite(L))):
        raise ValueError("filter_function: the matrix, the offset and the gain must be finite")
    lo, hi = (float(v) for v in bounds)
    if not lo < hi:
        raise ValueError(f"filter_function: the region must be an interval lo < hi, got {bounds}")
    inside = " and ".join([f"{lo!r} < z{index}"] * (lo > -math.inf) + [f"z{index} < {hi!r}"] * (hi < math.inf))
    setup = [f"z{r} = {_sum([(float(A[r, c]), f'v{c}') for c in range(n)], float(b[r]))}" for r in range(m)]
    setup.append(f"if not ({inside or f'z{index} == z{index}'}):")
    setup.append("    return None")
    setup += [f"e{j} = y{j} - z{measured[j]}" for j in range(k)]
    rows = [_sum([(1.0, f"z{r}")] + [(float(L[r, j]), f"e{j}") for j in range(k)], 0.0) for r in range(m)]
    args = ", ".join([f"v{c}" for c in range(n)] + [f"y{j}" for j in range(k)])
    return _define(name, args, setup, rows, f"v, y -> z = A v + b -> z + L (y - z[measured]) while z[{index}] is in "
                                            f"({lo!r}, {hi!r}), A {m} x {n}, L {m} x {k}")


def _sum(terms: list[tuple[float, str]], offset: float) -> str:
    parts = [name if coef == 1.0 else f"{coef!r} * {name}" for coef, name in terms if coef != 0.0]
    if offset != 0.0:
        parts.append(repr(offset))
    return " + ".join(parts) if parts else "0.0"


def _define(name: str, args: str, setup: list[str], rows: list[str], doc: str):
    body = "".join(f"    {line}\n" for line in setup)
    src = f"def {name}({args}):\n{body}    return ({', '.join(rows)},)\n"
    namespace: dict = {}
    exec(compile(src, f"<{name}>", "exec"), namespace)
    fn = namespace[name]
    fn.__doc__ = f"{doc} (generated by gsmpc.control.affine)"
    return fn
