"""Near-time-optimal rest-to-rest moves of the cart on eq. 14 (CasADi + IPOPT), cached on disk.

A plan takes the plant from rest at x = 0 to rest at x = distance with |u| <= u_max - force
reserve (and, optionally, |theta| <= theta_limit). It is found in two solves, both by direct
multiple shooting with an RK4 integrator, as CasADi nlpsol problems built once per shape and kept
for the process, the distance, start, plant and bounds inputs of the solve (``plan_nlp``):

1. free final time: ``free_intervals`` intervals of length T / N, minimise T, from a straight
   line at about 8 m/s (or the stretched ``guess``), with IPOPT's defaults. Its optimum T* is the
   move's minimum time under the bounds (``Plan.t_min``). It is a local optimum: at 40 m this
   start finds 5.148 s, and other IPOPT paths (other options, other starts) find 5.134 s
   (257 steps instead of 258); the planner keeps the path, so its plans stay what they were.
2. the controller's grid: n = ceil(T* / Ts) intervals of exactly Ts, zero-order-hold inputs (what
   the controller can apply), minimise the input's rate sum (u_k - u_{k-1})^2 (the plan is
   tracked better when it is smooth; the slack below one Ts leaves little room), from the
   free-time optimum stretched onto the grid, IPOPT's barrier starting at
   ``plan_nlp.GRID_MU_INIT``. If the rounding is infeasible on the coarser input grid, n grows
   one step at a time.

The motion is invariant under a shift of x, so a plan depends on the distance only; it is
cached under a hash of the distance, the plant parameters, the settings and the planner's code
version (``plan_key``), in ``cache_dir()``: $GSMPC_CACHE, else the user's cache folder
(``$XDG_CACHE_HOME`` or ``~/.cache``) + ``gsmpc/plans``.

The cache heals itself (``PlanCache``): an entry is written to a temporary name in its folder,
read back and checked, then renamed (nothing incomplete carries a final name); an entry carries
what its key was made of, and on load it must hash to its file's name, match the lookup's
distance, plant parameters and settings, and hold finite arrays of the right shapes that start at
rest at 0 and end at rest at the distance. Anything else (unreadable, truncated, another key's,
wrong shapes, NaN) is a miss: planned again and overwritten. A folder that cannot be read or
written costs one warning line per process (``gsmpc: warning: plan cache FOLDER ...``) and the run
goes on uncached.

CasADi is an optional dependency: ``pip install "gsmpc[plan]"``.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import stat
import sys
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..files import atomic_write, user_cache_dir
from ..model.params import PARAMS, Params
from . import plan_nlp

__all__ = ["FORCE_RESERVE", "THETA_LIMIT", "PlanSettings", "Plan", "PlanError", "plan_move", "get_plan",
           "plan_key", "cache_dir", "CODE_VERSION", "CACHE_ENV", "casadi_dynamics", "PlanCache", "rk4", "use_ipopt"]

#: Force held back from the bound [N]: the plan uses |u| <= u_max - FORCE_RESERVE, so the
#: tracking feedback has this much authority left at the plan's saturated arcs. 10 N covers a
#: +10 % friction error at the 10 m/s top speed (eta * v * 10 % = 10 N) with the plan's own speed
#: below that.
FORCE_RESERVE = 10.0  # [N]

#: Bound on the planned |theta| [rad] (None: unbounded). Unbounded, the 40 m move finds a
#: faster local optimum that swings the pole over the top (peak 266 deg), and the 20 m move peaks
#: at 60 deg. 55 deg costs 0.05 s at 20 m and 40 m (T* 2.905 / 5.148 s against 2.856 / 5.085 s
#: at 60 deg; none at 1 m, which peaks at 42 deg) and leaves 7 deg of the study's 62 deg goal
#: for the tracking error.
THETA_LIMIT: float | None = math.radians(55.0)  # [rad]

#: Environment variable naming the plan cache folder.
CACHE_ENV = "GSMPC_CACHE"


def _code_version() -> str:
    """Hash of the planner's sources (this module, ``plan_nlp``) and the CasADi version: a planner
    change misses the cache."""
    h = hashlib.sha256(Path(__file__).read_bytes())
    h.update(Path(plan_nlp.__file__).read_bytes())
    try:
        from importlib.metadata import version

        h.update(version("casadi").encode())
    except Exception:  # pragma: no cover - casadi missing: nothing can be planned anyway
        pass
    return h.hexdigest()[:16]


#: The planner's code version (part of every cache key).
CODE_VERSION = _code_version()


class PlanError(RuntimeError):
    """No plan: IPOPT failed, or CasADi is missing."""


@dataclass(frozen=True)
class PlanSettings:
    """What shapes a plan besides the distance and the plant (all part of the cache key).

    Ts              the plan's grid and input hold [s] (the tracking controller's Ts)
    force_reserve   u is planned within u_max - force_reserve [N]
    theta_limit     |theta| <= this on the plan [rad]; None: unbounded
    free_intervals  intervals of the free-final-time solve: 100 puts T* within 1 % of the
                    600-interval figure at 1/20/40 m and solves in 0.1 to 0.2 s
    substeps        RK4 steps per interval in both solves: 4 steps of 5 ms at Ts = 0.02 s
                    integrate the plan to about 1e-7 of a fine RK4
    rate_weight     weight of sum (u_k - u_{k-1})^2 in the grid solve [1/N^2] (its only cost)
    tol             IPOPT's tolerance
    """

    Ts: float = 0.02  # [s]
    force_reserve: float = FORCE_RESERVE  # [N]
    theta_limit: float | None = THETA_LIMIT  # [rad]
    free_intervals: int = 100
    substeps: int = 4
    rate_weight: float = 1e-4  # [1/N^2]
    tol: float = 1e-8

    def __post_init__(self):
        if not (math.isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"PlanSettings.Ts must be > 0 [s], got {self.Ts!r}")
        if not (math.isfinite(self.force_reserve) and self.force_reserve >= 0):
            raise ValueError(f"PlanSettings.force_reserve must be >= 0 [N], got {self.force_reserve!r}")
        if self.theta_limit is not None and not (0 < self.theta_limit < math.pi / 2):
            raise ValueError(f"PlanSettings.theta_limit must be None or in (0, pi/2) [rad], got {self.theta_limit!r}")
        if not (isinstance(self.free_intervals, int) and self.free_intervals >= 10):
            raise ValueError(f"PlanSettings.free_intervals must be an integer >= 10, got {self.free_intervals!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"PlanSettings.substeps must be an integer >= 1, got {self.substeps!r}")


@dataclass(frozen=True)
class Plan:
    """A rest-to-rest move from x = 0 to x = distance on the grid t_k = k Ts.

    X (n+1, 4): the planned states; u (n,): the input held over [t_k, t_k+1) [N];
    t_min: the free-final-time optimum [s] (<= n Ts); solve_time: wall time of the two solves [s]
    (as planned, also when read from the cache); cached: this object came from the cache.
    """

    distance: float  # [m]
    Ts: float  # [s]
    X: np.ndarray
    u: np.ndarray
    t_min: float  # [s]
    solve_time: float  # [s]
    key: str = ""
    cached: bool = False

    @property
    def n(self) -> int:
        return len(self.u)

    @property
    def duration(self) -> float:
        return self.n * self.Ts

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n + 1) * self.Ts


def casadi_dynamics(p: Params = PARAMS):
    """Eq. 14 with f_m = f_M = 0 as a CasADi function f(X, u) (the same formula as
    gsmpc.model.dynamics.f; tests compare the two)."""
    import casadi as ca

    X = ca.SX.sym("X", 4)
    u = ca.SX.sym("u")
    return ca.Function("f", [X, u], [plan_nlp.eq14(X, u, *plan_nlp.plant_vector(p))])


def rk4(f, substeps: int):
    import casadi as ca

    X = ca.MX.sym("X", 4)
    u = ca.MX.sym("u")
    h = ca.MX.sym("h")
    Xk, dt = X, h / substeps
    for _ in range(substeps):
        Xk = plan_nlp.rk4_update(f, Xk, u, dt)
    return ca.Function("F", [X, u, h], [Xk])


#: IPOPT's iteration cap of a plan (a rest-to-rest move converges in tens to hundreds).
MAX_ITER = 3000


def use_ipopt(opti, tol: float, max_iter: int = MAX_ITER) -> None:
    opti.solver("ipopt", plan_nlp.ipopt_options(tol, max_iter))


def _free_time(distance: float, s: PlanSettings, p: Params, start=None, guess=None, max_iter=MAX_ITER):
    N = s.free_intervals
    S = plan_nlp.free_time(N, s.substeps, s.tol, max_iter, start is not None, s.theta_limit is not None)
    if guess is None:
        T0 = 1.0 + abs(distance) / 8.0  # [s] a guess: about 8 m/s average on long moves
        X0 = np.zeros((N + 1, 4))
        X0[:, 0] = np.linspace(0.0, distance, N + 1)
        X0[:, 1] = distance / T0
        u0 = np.zeros(N)
    else:  # (t, X, u) of a nearby plan, stretched onto the N intervals
        gt, gX, gu = guess
        T0 = float(gt[-1])
        X0, u0 = _stretched(gt, gX, gu, np.linspace(0.0, T0, N + 1))
    T, X, u, _ = plan_nlp.solve(S, np.concatenate(([T0], X0.ravel(), u0)), distance, start, p,
                                p.u_max - s.force_reserve, s.theta_limit)
    return T, X, u


def _stretched(gt, gX, gu, tg):
    """The guess (gt, gX, gu) at the times tg: X (len(tg), 4), u (len(tg) - 1,)."""
    X = np.column_stack([np.interp(tg, gt, gX[:, i]) for i in range(4)])
    return X, np.interp(tg[:-1], gt[:-1], gu)


def _on_grid(distance: float, n: int, guess_t, guess_X, guess_u, s: PlanSettings, p: Params, start=None,
             max_iter=MAX_ITER):
    S = plan_nlp.grid(n, s.Ts, s.substeps, s.rate_weight, s.tol, max_iter, start is not None,
                      s.theta_limit is not None)
    tg = np.arange(n + 1) * s.Ts * guess_t[-1] / (n * s.Ts)  # the guess stretched onto the grid
    X0, u0 = _stretched(guess_t, guess_X, guess_u, tg)
    _, X, u, _ = plan_nlp.solve(S, np.concatenate((X0.ravel(), u0)), distance, start, p,
                                p.u_max - s.force_reserve, s.theta_limit)
    return X, u


#: Grid solves tried beyond ceil(T* / Ts) before giving up (each one Ts longer).
GRID_RETRIES = 5


def plan_move(distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings(), start=None,
              guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None, max_iter: int = MAX_ITER) -> Plan:
    """Plan the move (no cache). Raises PlanError when CasADi is missing or IPOPT fails.

    ``start`` (default rest): the state [0, x_dot, theta, theta_dot] the move starts from, x
    measured from the start (a re-plan mid-move: ``gsmpc.control.robust``); ``guess``: (t, X, u)
    of a nearby plan (e.g. the rest of the plan being left) to start IPOPT from instead of the
    straight line; ``max_iter``: IPOPT's cap on each solve. A plan from a moving start is still a
    move to rest at ``distance``."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        raise PlanError("planning needs CasADi: pip install 'gsmpc[plan]'") from None
    distance = float(distance)
    if not math.isfinite(distance):
        raise ValueError(f"plan distance must be finite [m], got {distance!r}")
    t0 = time.perf_counter()
    s = settings
    if start is not None:
        start = np.asarray(start, dtype=float)
        if start.shape != (4,) or not np.all(np.isfinite(start)) or start[0] != 0.0:
            raise ValueError(f"a plan's start must be a finite state [0, x_dot, theta, theta_dot], got {start!r}")
    if abs(distance) < 1e-9 and start is None:  # nothing to do: stay at rest
        return Plan(0.0, s.Ts, np.zeros((1, 4)), np.zeros(0), 0.0, time.perf_counter() - t0)
    with SOLVE_LOCK:  # the kept solvers and the compiled step are not for two threads at once
        return _solve(distance, s, p, start, guess, max_iter, t0)


#: One plan at a time in a process: a plan computed beside the loop (``gsmpc.control.plan_worker``)
#: and one in the loop's own thread share ``plan_nlp``'s solvers, whose work memory is their own.
SOLVE_LOCK = threading.Lock()


def _solve(distance: float, s: PlanSettings, p: Params, start, guess, max_iter: int, t0: float) -> Plan:
    try:
        T, X1, u1 = _free_time(distance, s, p, start, guess, max_iter)
    except RuntimeError as e:
        raise PlanError(f"free-final-time solve failed for a {distance:g} m move: {e}") from e
    t1 = np.linspace(0.0, T, s.free_intervals + 1)
    n0 = max(1, math.ceil(T / s.Ts - 1e-6))
    last: Exception | None = None
    for n in range(n0, n0 + GRID_RETRIES + 1):
        try:
            X, u = _on_grid(distance, n, t1, X1, u1, s, p, start, max_iter)
            return Plan(distance, s.Ts, X, u, T, time.perf_counter() - t0)
        except RuntimeError as e:
            last = e
    raise PlanError(f"no plan on the Ts = {s.Ts} s grid for a {distance:g} m move within "
                    f"{GRID_RETRIES} steps of T* = {T:.3f} s: {last}")


def _key_doc(distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings(),
             code_version: str | None = None) -> dict:
    """What a plan's key is made of (also stored in its cache entry, and compared on load)."""
    return {"distance": repr(float(distance)), "params": asdict(p), "settings": asdict(settings),
            "code": CODE_VERSION if code_version is None else code_version}


def _hash_doc(doc: dict) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def plan_key(distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings(),
             code_version: str | None = None) -> str:
    """Hash of everything that shapes the plan: distance, plant parameters, settings, code."""
    return _hash_doc(_key_doc(distance, p, settings, code_version))


def cache_dir() -> Path:
    """$GSMPC_CACHE, else $XDG_CACHE_HOME/gsmpc/plans, else ~/.cache/gsmpc/plans."""
    return user_cache_dir(CACHE_ENV, "plans")


#: Largest cache entry read [bytes]: a 60 s plan at Ts = 1 ms is about 2.4 MB; anything far
#: larger is not a plan, and is not read into memory.
MAX_ENTRY_BYTES = 64 << 20

#: Slack of the load checks: the plan's end points [m, m/s, rad, rad/s] (IPOPT meets them to
#: ~1e-27), its input bound [N] (met to ~1e-6) and theta bound [rad].
_END_TOL, _U_TOL, _THETA_TOL = 1e-6, 1e-3, 1e-6

#: Cache folders already warned about in this process: one line each, however many plans and
#: PlanCache objects (a tracking controller makes one per case) meet the problem.
_WARNED: set[str] = set()


class BadEntry(ValueError):
    """A cache entry that is not the plan of its key (the message says why)."""


def _warn_once(folder: Path, text: str) -> None:
    if str(folder) in _WARNED:
        return
    _WARNED.add(str(folder))
    print(f"gsmpc: warning: plan cache {folder} {text}", file=sys.stderr, flush=True)


def _reason(e: OSError, folder: Path) -> str:
    """Why ``folder`` cannot be used, in words: the folder (or a parent) is a file, else the OS's."""
    for d in (folder, *folder.parents):
        if d.exists() or d.is_symlink():
            if not d.is_dir():
                return "it is a file, not a folder" if d == folder else f"{d} is a file, not a folder"
            break
    return e.strerror or str(e) or type(e).__name__


def _check(plan: Plan, doc: dict) -> None:
    """Raise BadEntry unless ``plan`` is a plausible plan of ``doc`` (a ``_key_doc``)."""
    X, u = plan.X, plan.u
    if not (X.dtype.kind == "f" and u.dtype.kind == "f"):
        raise BadEntry(f"arrays of type {X.dtype}/{u.dtype}, not floats")
    if X.ndim != 2 or X.shape[1] != 4 or u.ndim != 1 or X.shape[0] != u.shape[0] + 1:
        raise BadEntry(f"X of shape {X.shape} and u of shape {u.shape}, not (n+1, 4) and (n,)")
    distance = float(doc["distance"])
    s, p = doc["settings"], doc["params"]
    if plan.distance != distance:
        raise BadEntry(f"a {plan.distance!r} m plan, not {distance!r} m")
    if plan.Ts != s["Ts"]:
        raise BadEntry(f"Ts = {plan.Ts!r} s, not {s['Ts']!r} s")
    if (plan.n == 0) != (abs(distance) < 1e-9):
        raise BadEntry(f"{plan.n} steps for a {distance!r} m move")
    if not (np.isfinite(X).all() and np.isfinite(u).all()
            and math.isfinite(plan.t_min) and math.isfinite(plan.solve_time)):
        raise BadEntry("non-finite values")
    if np.abs(X[0]).max() > _END_TOL or np.abs(X[-1] - [distance, 0.0, 0.0, 0.0]).max() > _END_TOL:
        raise BadEntry(f"does not go from rest at 0 to rest at {distance!r} m")
    if u.size and np.abs(u).max() > p["u_max"] - s["force_reserve"] + _U_TOL:
        raise BadEntry("the input passes its bound")
    if s["theta_limit"] is not None and np.abs(X[:, 2]).max() > s["theta_limit"] + _THETA_TOL:
        raise BadEntry("theta passes its bound")
    if not (0.0 <= plan.t_min <= plan.duration + 1e-9 and plan.solve_time >= 0.0):
        raise BadEntry(f"t_min = {plan.t_min!r} s outside [0, {plan.duration!r}] s")


def _encode(plan: Plan, doc: dict) -> bytes:
    meta = {"distance": plan.distance, "Ts": plan.Ts, "t_min": plan.t_min, "solve_time": plan.solve_time,
            "key_doc": doc}
    buf = io.BytesIO()
    np.savez(buf, X=np.asarray(plan.X, dtype=float), u=np.asarray(plan.u, dtype=float),
             meta=np.array(json.dumps(meta, allow_nan=False)))
    return buf.getvalue()


def _decode(raw: bytes, key: str, expected: dict | None) -> Plan:
    """The plan in an entry's bytes, checked against its key; raises on anything else."""
    with np.load(io.BytesIO(raw), allow_pickle=False) as z:
        missing = {"X", "u", "meta"} - set(z.files)
        if missing:
            raise BadEntry(f"no {', '.join(sorted(missing))} in it")
        X, u, meta = z["X"], z["u"], z["meta"]
    if meta.shape != () or meta.dtype.kind != "U":
        raise BadEntry("its meta is not one string")
    meta = json.loads(str(meta))
    doc = meta.get("key_doc") if isinstance(meta, dict) else None  # None: an entry older than it
    if not isinstance(doc, dict) or _hash_doc(doc) != key:
        raise BadEntry("it was stored for another key")
    if expected is not None and json.dumps(doc, sort_keys=True) != json.dumps(expected, sort_keys=True):
        raise BadEntry("its distance, plant or settings differ from the lookup's")
    plan = Plan(float(meta["distance"]), float(meta["Ts"]), X, u, float(meta["t_min"]),
                float(meta["solve_time"]), key, True)
    _check(plan, doc)
    return plan


class PlanCache:
    """Plans on disk, one ``KEY.npz`` each; ``hits`` and ``misses`` count this object's lookups.

    A lookup never fails for the cache's sake: an entry that is absent, unreadable or not its key's
    plan is a miss (``last_miss`` says why), planned again and overwritten; a folder that cannot be
    read or written is warned about once per process (``problem`` holds the reason) and the plan
    is computed without it."""

    def __init__(self, folder: Path | None = None):
        self.folder = Path(folder) if folder is not None else None
        self.hits = 0
        self.misses = 0
        self.last_miss: str | None = None
        self.problem: str | None = None

    def path(self, key: str) -> Path:
        return (self.folder or cache_dir()) / f"{key}.npz"

    def _read(self, path: Path) -> bytes | None:
        try:
            st = path.stat()
            if not stat.S_ISREG(st.st_mode):
                self.last_miss = "not a regular file"
                return None
            if st.st_size > MAX_ENTRY_BYTES:
                self.last_miss = f"{st.st_size} bytes, more than a plan"
                return None
            return path.read_bytes()
        except FileNotFoundError:
            self.last_miss = "absent"
        except OSError as e:
            folder = path.parent
            if not (folder.is_dir() and os.access(folder, os.R_OK | os.X_OK)) or isinstance(e, NotADirectoryError):
                self.problem = f"cannot be read ({_reason(e, folder)})"
                _warn_once(folder, f"{self.problem}; planning without it")
            self.last_miss = f"unreadable ({e.strerror or e})"
        return None

    def load(self, key: str, distance: float | None = None, p: Params = PARAMS,
             settings: PlanSettings = PlanSettings()) -> Plan | None:
        """The entry of ``key`` if it is that key's plan, else None (``last_miss`` says why). With
        ``distance``, the entry must also be the plan of (distance, p, settings)."""
        raw = self._read(self.path(key))
        if raw is None:
            return None
        expected = None if distance is None else _key_doc(distance, p, settings)
        try:
            return _decode(raw, key, expected)
        except Exception as e:  # truncated, garbage, another key's, wrong shapes, NaN: a miss
            self.last_miss = f"rejected: {type(e).__name__}: {e}"
            return None

    def store(self, plan: Plan, p: Params = PARAMS, settings: PlanSettings = PlanSettings()) -> Path | None:
        """Write ``plan`` (of ``p`` and ``settings``) atomically and read it back; the path, or None
        when the folder cannot be written (warned once) or the plan is not storable."""
        doc = _key_doc(plan.distance, p, settings)
        key = _hash_doc(doc)
        if plan.key and plan.key != key:
            raise ValueError(f"plan key {plan.key} is not the key of its distance, plant and settings ({key})")
        plan = replace(plan, key=key)
        try:
            _check(plan, doc)
        except BadEntry as e:
            self.last_miss = f"not stored: {e}"
            return None
        raw = _encode(plan, doc)

        def verify(tmp: Path) -> None:
            back = _decode(Path(tmp).read_bytes(), key, doc)
            if not (np.array_equal(back.X, plan.X) and np.array_equal(back.u, plan.u)):
                raise BadEntry("the entry read back differs from the plan")

        path = self.path(key)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_write(path, "wb", verify=verify) as fh:
                fh.write(raw)
        except OSError as e:
            cause = e.__cause__ if isinstance(e.__cause__, OSError) else e
            self.problem = f"cannot be written ({_reason(cause, path.parent)})"
            _warn_once(path.parent, f"{self.problem}; plans are not kept")
            return None
        return path

    def holds(self, distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings()) -> bool:
        """A sound entry of this move is on disk: ``get`` would not plan."""
        return self.load(plan_key(distance, p, settings), distance, p, settings) is not None

    def get(self, distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings()) -> Plan:
        key = plan_key(distance, p, settings)
        plan = self.load(key, distance, p, settings)
        if plan is not None:
            self.hits += 1
            return plan
        self.misses += 1
        # the distance asked (a -0.0 or 1e-10 m move is planned as 0.0, its key is the one asked)
        plan = replace(plan_move(distance, p, settings), distance=float(distance), key=key, cached=False)
        self.store(plan, p, settings)
        return plan


def get_plan(distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings()) -> Plan:
    """The plan for a move, from the default cache folder (planned and stored on a miss)."""
    return PlanCache().get(distance, p, settings)
