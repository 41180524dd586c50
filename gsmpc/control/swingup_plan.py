"""Time-optimal swing-ups on eq. 14 (CasADi + IPOPT): from hanging at rest to upright at rest.

The same machinery as the planned moves (``gsmpc.control.trajectory``: direct multiple shooting
with RK4, then a solve on the controller's grid), for the other boundary conditions: the plant
starts at rest hanging, X = [0, 0, pi, 0], and ends at rest upright at x = distance,
[distance, 0, 0, 0], with |u| <= u_max - force_reserve and no bound on theta.

The minimum-time problem has local optima (the number and order of the bang-bang arcs), so the
free-final-time solve starts from several guesses (``GUESSES``: bang-bang inputs of two and
three arcs of either sign) and keeps the fastest. On Table 1 with |u| <= 100 N it finds 0.570 s
to x = 0 (three arcs; the two-arc start converges to 0.635 s), 0.399 s with x free, 0.730 s
with M x 1.7 (docs/robustness.md).

``plan_swingup`` is what the ``swingup`` controller tracks: the fastest swing-up with the force
reserve, put on the Ts grid with a smooth input (``trajectory``'s grid solve, with its rate
cost). Plans are kept in memory per process (``functools.lru_cache``: a sweep's worker plans
once); they are not written to the plan cache on disk, whose entries start at rest upright.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from ..model.params import PARAMS, Params
from .trajectory import Plan, PlanError, use_ipopt, rk4, casadi_dynamics

__all__ = ["HANGING", "GUESSES", "SwingUpPlanSettings", "SwingUpOptimum", "time_optimal_swingup", "plan_swingup",
           "SWINGUP_FORCE_RESERVE"]

#: The start of every swing-up: at rest, hanging [m, m/s, rad, rad/s].
HANGING = (0.0, 0.0, math.pi, 0.0)

#: Initial input guesses of the free-final-time solve, as (sign, switch fractions): u = sign * u_lim
#: flipping sign at each fraction of the horizon. Three arcs find the 0.570 s optimum at x = 0,
#: two arcs a 0.635 s local one; both signs, as a plan to x != 0 is not symmetric.
GUESSES: tuple[tuple[float, tuple[float, ...]], ...] = (
    (1.0, (1 / 3, 2 / 3)), (-1.0, (1 / 3, 2 / 3)), (1.0, (0.5,)), (-1.0, (0.5,)))

#: Force held back from the bound while tracking a planned swing-up [N]: the TV-LQR's authority on
#: the saturated arcs. 10 N is ``trajectory``'s reserve. On MuJoCo from hanging to x_d = 0 it
#: settles in 0.62 s (T* 0.620 s) against 0.60 s with 5 N (T* 0.593 s), and with the plant's
#: M x 1.7 in 3.24 s against 7.24 s (the state leaves the plan either way, and the pump takes
#: over); with M x 1.25 and eta x 0.85 both keep the plan (1.44 s against 2.08 s).
SWINGUP_FORCE_RESERVE = 10.0  # [N]


@dataclass(frozen=True)
class SwingUpPlanSettings:
    """What shapes a planned swing-up besides the distance and the plant.

    Ts              the plan's grid and input hold [s] (the controller's Ts replaces it)
    force_reserve   u is planned within u_max - force_reserve [N]
    free_intervals  intervals of the free-final-time solves (100: within 0.1 % of 200 at x = 0)
    substeps        RK4 steps per interval
    rate_weight     weight of sum (u_k - u_{k-1})^2 in the grid solve [1/N^2]
    tol             IPOPT's tolerance
    starts          the first ``starts`` of GUESSES are tried (the fastest kept); the others only
                    if none of them converges. 1: the three-arc start alone, which finds the
                    optimum to 0 m and 5 m on Table 1 (the other starts add 3-6 s each, for nothing
                    there)
    """

    Ts: float = 0.02  # [s]
    force_reserve: float = SWINGUP_FORCE_RESERVE  # [N]
    starts: int = 1
    free_intervals: int = 100
    substeps: int = 4
    rate_weight: float = 1e-4  # [1/N^2]
    tol: float = 1e-8

    def __post_init__(self):
        if not (isinstance(self.Ts, (int, float)) and math.isfinite(self.Ts) and self.Ts > 0):
            raise ValueError(f"SwingUpPlanSettings.Ts must be > 0 [s], got {self.Ts!r}")
        if not (isinstance(self.force_reserve, (int, float)) and math.isfinite(self.force_reserve)
                and 0 <= self.force_reserve < PARAMS.u_max):
            raise ValueError(f"SwingUpPlanSettings.force_reserve must be in [0, {PARAMS.u_max:g}) [N], "
                             f"got {self.force_reserve!r}")
        if not (isinstance(self.starts, int) and 1 <= self.starts <= len(GUESSES)):
            raise ValueError(f"SwingUpPlanSettings.starts must be an integer in 1 .. {len(GUESSES)}, got {self.starts!r}")
        if not (isinstance(self.free_intervals, int) and self.free_intervals >= 10):
            raise ValueError(f"SwingUpPlanSettings.free_intervals must be an integer >= 10, got {self.free_intervals!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"SwingUpPlanSettings.substeps must be an integer >= 1, got {self.substeps!r}")
        for name in ("rate_weight", "tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SwingUpPlanSettings.{name} must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class SwingUpOptimum:
    """The minimum-time swing-up: T [s], and the optimal t (N+1,), X (N+1, 4), u (N,) [N]."""

    T: float
    t: np.ndarray
    X: np.ndarray
    u: np.ndarray
    solve_time: float  # [s] wall time of all the starts


def _guess(N: int, u_lim: float, sign: float, switches: tuple[float, ...]) -> np.ndarray:
    s = (np.arange(N) + 0.5) / N
    flips = np.searchsorted(np.asarray(switches), s)
    return sign * u_lim * np.where(flips % 2 == 0, 1.0, -1.0)


def _free_time(F, distance: float | None, u_lim: float, N: int, tol: float, u0: np.ndarray, end_theta: float = 0.0):
    import casadi as ca

    opti = ca.Opti()
    T = opti.variable()
    Xs, Us = opti.variable(4, N + 1), opti.variable(1, N)
    for k in range(N):
        opti.subject_to(Xs[:, k + 1] == F(Xs[:, k], Us[k], T / N))
    opti.subject_to(Xs[:, 0] == np.array(HANGING))
    if distance is None:  # x free at the end
        opti.subject_to(Xs[1, -1] == 0)
        opti.subject_to(Xs[2:, -1] == np.array([end_theta, 0.0]))
    else:
        opti.subject_to(Xs[:, -1] == np.array([distance, 0.0, end_theta, 0.0]))
    opti.subject_to(opti.bounded(-u_lim, Us, u_lim))
    opti.subject_to(opti.bounded(0.05, T, 20.0))
    opti.minimize(T)
    T0 = 0.8 + (0.0 if distance is None else abs(distance) / 8.0)
    opti.set_initial(T, T0)
    opti.set_initial(Xs[0, :], np.linspace(0.0, distance or 0.0, N + 1))
    opti.set_initial(Xs[2, :], np.linspace(math.pi, end_theta, N + 1))
    opti.set_initial(Us, u0)
    use_ipopt(opti, tol)
    sol = opti.solve()
    return float(sol.value(T)), np.asarray(sol.value(Xs)).T, np.atleast_1d(sol.value(Us))


def _need_casadi() -> None:
    try:
        import casadi  # noqa: F401
    except ImportError:
        raise PlanError("planning needs CasADi: pip install 'gsmpc[plan]'") from None


def time_optimal_swingup(distance: float | None = 0.0, p: Params = PARAMS, force_reserve: float = 0.0,
                         intervals: int = 100, substeps: int = 4, tol: float = 1e-8,
                         guesses=GUESSES, both_ways: bool = False) -> SwingUpOptimum:
    """The minimum-time swing-up from hanging at rest at x = 0 to upright at rest at x = distance
    (None: anywhere) with |u| <= u_max - force_reserve, the best of the ``guesses`` starts. The
    pole swings up through theta = pi -> 0; ``both_ways`` also tries pi -> 2 pi (the same as
    swinging to -distance, mirrored: no gain at distance 0 or None). Raises PlanError when
    CasADi is missing or no start converges."""
    _need_casadi()
    if distance is not None and not math.isfinite(distance):
        raise ValueError(f"swing-up distance must be finite [m] or None, got {distance!r}")
    t0 = time.perf_counter()
    F = rk4(casadi_dynamics(p), substeps)
    u_lim = p.u_max - force_reserve
    best = None
    errors = []
    ends = (0.0, 2 * math.pi) if both_ways else (0.0,)
    for (sign, switches), end in ((g, e) for e in ends for g in guesses):
        try:
            T, X, u = _free_time(F, distance, u_lim, intervals, tol, _guess(intervals, u_lim, sign, switches), end)
        except RuntimeError as e:
            errors.append(str(e))
            continue
        if best is None or T < best[0] - 1e-9:
            best = (T, X, u)
    if best is None:
        raise PlanError(f"no swing-up to {distance!r} m converged: {errors[-1] if errors else '?'}")
    T, X, u = best
    return SwingUpOptimum(T, np.linspace(0.0, T, intervals + 1), X, u, time.perf_counter() - t0)


def _on_grid(F, distance: float, n: int, opt: SwingUpOptimum, s: SwingUpPlanSettings, u_lim: float):
    import casadi as ca

    opti = ca.Opti()
    Xs, Us = opti.variable(4, n + 1), opti.variable(1, n)
    for k in range(n):
        opti.subject_to(Xs[:, k + 1] == F(Xs[:, k], Us[k], s.Ts))
    opti.subject_to(Xs[:, 0] == np.array(HANGING))
    opti.subject_to(Xs[:, -1] == np.array([distance, 0.0, 0.0, 0.0]))
    opti.subject_to(opti.bounded(-u_lim, Us, u_lim))
    du = Us[1:] - Us[:-1]
    opti.minimize(s.rate_weight * ca.sumsqr(du) + s.rate_weight * (Us[0] ** 2 + Us[-1] ** 2))
    tg = np.arange(n + 1) * opt.T / n  # the optimum stretched onto the grid
    for i in range(4):
        opti.set_initial(Xs[i, :], np.interp(tg, opt.t, opt.X[:, i]))
    opti.set_initial(Us, np.interp(tg[:-1], opt.t[:-1], opt.u))
    use_ipopt(opti, s.tol)
    sol = opti.solve()
    return np.asarray(sol.value(Xs)).T, np.atleast_1d(sol.value(Us))


#: Grid solves tried beyond ceil(T* / Ts) before giving up (each one Ts longer).
GRID_RETRIES = 5


@functools.lru_cache(maxsize=16)
def plan_swingup(distance: float = 0.0, p: Params = PARAMS, settings: SwingUpPlanSettings = SwingUpPlanSettings()
                 ) -> Plan:
    """The swing-up the controller tracks: hanging at rest at 0 to upright at rest at ``distance``,
    on the Ts grid, |u| <= u_max - force_reserve. ``Plan.X[0]`` is HANGING; ``t_min`` is the
    free-final-time optimum with the reserve. Kept in memory (the arguments are its key).
    Raises PlanError when CasADi is missing or IPOPT fails."""
    distance = float(distance)
    if not math.isfinite(distance):
        raise ValueError(f"swing-up distance must be finite [m], got {distance!r}")
    t0 = time.perf_counter()
    s = settings
    try:
        opt = time_optimal_swingup(distance, p, s.force_reserve, s.free_intervals, s.substeps, s.tol,
                                   GUESSES[:s.starts])
    except PlanError:
        if s.starts == len(GUESSES):
            raise
        opt = time_optimal_swingup(distance, p, s.force_reserve, s.free_intervals, s.substeps, s.tol,
                                   GUESSES[s.starts:])
    F = rk4(casadi_dynamics(p), s.substeps)
    n0 = max(1, math.ceil(opt.T / s.Ts - 1e-6))
    last: Exception | None = None
    for n in range(n0, n0 + GRID_RETRIES + 1):
        try:
            X, u = _on_grid(F, distance, n, opt, s, p.u_max - s.force_reserve)
            return Plan(distance, s.Ts, X, u, opt.T, time.perf_counter() - t0)
        except RuntimeError as e:
            last = e
    raise PlanError(f"no swing-up on the Ts = {s.Ts} s grid to {distance:g} m within {GRID_RETRIES} steps of "
                    f"T* = {opt.T:.3f} s: {last}")
