"""Near-time-optimal rest-to-rest moves of the cart on eq. 14 (CasADi + IPOPT), cached on disk.

A plan takes the plant from rest at x = 0 to rest at x = distance with |u| <= u_max - force
reserve (and, optionally, |theta| <= theta_limit). It is found in two solves, both by direct
multiple shooting with an RK4 integrator:

1. free final time: ``free_intervals`` intervals of length T / N, minimise T. Its optimum T* is
   the move's minimum time under the bounds (``Plan.t_min``).
2. the controller's grid: n = ceil(T* / Ts) intervals of exactly Ts, zero-order-hold inputs (what
   the controller can apply), minimise the input's rate sum (u_k - u_{k-1})^2 (the plan is
   tracked better when it is smooth; the slack below one Ts leaves little room). If the
   rounding is infeasible on the coarser input grid, n grows one step at a time.

The motion is invariant under a shift of x, so a plan depends on the distance only; it is
cached under a hash of the distance, the plant parameters, the settings and the planner's code
version (``plan_key``), in ``cache_dir()``: $GSMPC_CACHE, else the user's cache folder
(``$XDG_CACHE_HOME`` or ``~/.cache``) + ``gsmpc/plans``. Files are written atomically.

CasADi is an optional dependency: ``pip install "gsmpc[plan]"``.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..logs.files import atomic_write
from ..model.params import PARAMS, Params

__all__ = ["FORCE_RESERVE", "THETA_LIMIT", "PlanSettings", "Plan", "PlanError", "plan_move", "get_plan",
           "plan_key", "cache_dir", "CODE_VERSION", "CACHE_ENV", "casadi_dynamics", "PlanCache"]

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
    """Hash of this module's source and the CasADi version: a planner change misses the cache."""
    h = hashlib.sha256(Path(__file__).read_bytes())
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
                    600-interval figure at 1/20/40 m and solves in about a second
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
    xd, th, thd = X[1], X[2], X[3]
    s, c = ca.sin(th), ca.cos(th)
    D = p.M + p.m * s * s
    N = u - p.eta * xd - p.m * p.l * thd * thd * s + p.m * p.g * s * c
    xdd = N / D
    thdd = c / p.l * xdd + p.g * s / p.l
    return ca.Function("f", [X, u], [ca.vertcat(xd, xdd, thd, thdd)])


def _rk4(f, substeps: int):
    import casadi as ca

    X = ca.MX.sym("X", 4)
    u = ca.MX.sym("u")
    h = ca.MX.sym("h")
    Xk, dt = X, h / substeps
    for _ in range(substeps):
        k1 = f(Xk, u)
        k2 = f(Xk + dt / 2 * k1, u)
        k3 = f(Xk + dt / 2 * k2, u)
        k4 = f(Xk + dt * k3, u)
        Xk = Xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [X, u, h], [Xk])


def _ipopt(opti, tol: float) -> None:
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.tol": tol, "ipopt.max_iter": 3000})


def _bounds(opti, Xs, Us, distance, s: PlanSettings, p: Params):
    u_lim = p.u_max - s.force_reserve
    opti.subject_to(Xs[:, 0] == 0)
    opti.subject_to(Xs[:, -1] == np.array([distance, 0.0, 0.0, 0.0]))
    opti.subject_to(opti.bounded(-u_lim, Us, u_lim))
    if s.theta_limit is not None:
        opti.subject_to(opti.bounded(-s.theta_limit, Xs[2, :], s.theta_limit))


def _free_time(F, distance: float, s: PlanSettings, p: Params):
    import casadi as ca

    N = s.free_intervals
    opti = ca.Opti()
    T = opti.variable()
    Xs, Us = opti.variable(4, N + 1), opti.variable(1, N)
    for k in range(N):
        opti.subject_to(Xs[:, k + 1] == F(Xs[:, k], Us[k], T / N))
    _bounds(opti, Xs, Us, distance, s, p)
    opti.subject_to(opti.bounded(0.05, T, 60.0))
    opti.minimize(T)
    T0 = 1.0 + abs(distance) / 8.0  # [s] a guess: about 8 m/s average on long moves
    opti.set_initial(T, T0)
    opti.set_initial(Xs[0, :], np.linspace(0.0, distance, N + 1))
    opti.set_initial(Xs[1, :], distance / T0)
    _ipopt(opti, s.tol)
    sol = opti.solve()
    return float(sol.value(T)), np.asarray(sol.value(Xs)).T, np.atleast_1d(sol.value(Us))


def _on_grid(F, distance: float, n: int, guess_t, guess_X, guess_u, s: PlanSettings, p: Params):
    import casadi as ca

    opti = ca.Opti()
    Xs, Us = opti.variable(4, n + 1), opti.variable(1, n)
    for k in range(n):
        opti.subject_to(Xs[:, k + 1] == F(Xs[:, k], Us[k], s.Ts))
    _bounds(opti, Xs, Us, distance, s, p)
    du = Us[1:] - Us[:-1]
    opti.minimize(s.rate_weight * ca.sumsqr(du) + s.rate_weight * (Us[0] ** 2 + Us[-1] ** 2))
    tg = np.arange(n + 1) * s.Ts * guess_t[-1] / (n * s.Ts)  # the guess stretched onto the grid
    for i in range(4):
        opti.set_initial(Xs[i, :], np.interp(tg, guess_t, guess_X[:, i]))
    opti.set_initial(Us, np.interp(tg[:-1], guess_t[:-1], guess_u))
    _ipopt(opti, s.tol)
    sol = opti.solve()
    return np.asarray(sol.value(Xs)).T, np.atleast_1d(sol.value(Us))


#: Grid solves tried beyond ceil(T* / Ts) before giving up (each one Ts longer).
GRID_RETRIES = 5


def plan_move(distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings()) -> Plan:
    """Plan the move (no cache). Raises PlanError when CasADi is missing or IPOPT fails."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        raise PlanError("planning needs CasADi: pip install 'gsmpc[plan]'") from None
    distance = float(distance)
    if not math.isfinite(distance):
        raise ValueError(f"plan distance must be finite [m], got {distance!r}")
    t0 = time.perf_counter()
    s = settings
    if abs(distance) < 1e-9:  # nothing to do: stay at rest
        return Plan(0.0, s.Ts, np.zeros((1, 4)), np.zeros(0), 0.0, time.perf_counter() - t0)
    F = _rk4(casadi_dynamics(p), s.substeps)
    try:
        T, X1, u1 = _free_time(F, distance, s, p)
    except RuntimeError as e:
        raise PlanError(f"free-final-time solve failed for a {distance:g} m move: {e}") from e
    t1 = np.linspace(0.0, T, s.free_intervals + 1)
    n0 = max(1, math.ceil(T / s.Ts - 1e-6))
    last: Exception | None = None
    for n in range(n0, n0 + GRID_RETRIES + 1):
        try:
            X, u = _on_grid(F, distance, n, t1, X1, u1, s, p)
            return Plan(distance, s.Ts, X, u, T, time.perf_counter() - t0)
        except RuntimeError as e:
            last = e
    raise PlanError(f"no plan on the Ts = {s.Ts} s grid for a {distance:g} m move within "
                    f"{GRID_RETRIES} steps of T* = {T:.3f} s: {last}")


def plan_key(distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings(),
             code_version: str | None = None) -> str:
    """Hash of everything that shapes the plan: distance, plant parameters, settings, code."""
    doc = {"distance": repr(float(distance)), "params": asdict(p), "settings": asdict(settings),
           "code": CODE_VERSION if code_version is None else code_version}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def cache_dir() -> Path:
    """$GSMPC_CACHE, else $XDG_CACHE_HOME/gsmpc/plans, else ~/.cache/gsmpc/plans."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gsmpc" / "plans"


class PlanCache:
    """Plans on disk, one ``KEY.npz`` each; ``hits`` and ``misses`` count this object's lookups."""

    def __init__(self, folder: Path | None = None):
        self.folder = Path(folder) if folder is not None else None
        self.hits = 0
        self.misses = 0

    def path(self, key: str) -> Path:
        return (self.folder or cache_dir()) / f"{key}.npz"

    def load(self, key: str) -> Plan | None:
        try:
            with np.load(self.path(key), allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                return Plan(meta["distance"], meta["Ts"], z["X"], z["u"], meta["t_min"], meta["solve_time"],
                            key, True)
        except (OSError, KeyError, ValueError):  # missing or unreadable: plan again
            return None

    def store(self, plan: Plan) -> None:
        path = self.path(plan.key)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"distance": plan.distance, "Ts": plan.Ts, "t_min": plan.t_min, "solve_time": plan.solve_time}
        buf = io.BytesIO()
        np.savez(buf, X=plan.X, u=plan.u, meta=np.array(json.dumps(meta)))
        with atomic_write(path, "wb") as fh:
            fh.write(buf.getvalue())

    def get(self, distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings()) -> Plan:
        key = plan_key(distance, p, settings)
        plan = self.load(key)
        if plan is not None:
            self.hits += 1
            return plan
        self.misses += 1
        plan = plan_move(distance, p, settings)
        plan = Plan(plan.distance, plan.Ts, plan.X, plan.u, plan.t_min, plan.solve_time, key, False)
        self.store(plan)
        return plan


def get_plan(distance: float, p: Params = PARAMS, settings: PlanSettings = PlanSettings()) -> Plan:
    """The plan for a move, from the default cache folder (planned and stored on a miss)."""
    return PlanCache().get(distance, p, settings)
