"""The planner's two NLPs (``gsmpc.control.trajectory``), built once per shape and kept for the process.

Both solves are CasADi ``nlpsol`` problems over MX. Their dynamics are one RK4 step of eq. 14,
``rk4_step``: Phi(X, u, h, P), the plant's parameters P = (M, m, l, eta, g) an input, mapped over
the N intervals (``Phi.map(N)``) and called ``substeps`` times in a row (``shoot``). The NLP's
graph is a handful of MX nodes whatever N, and its derivatives are those of Phi, mapped: the
loop over the intervals runs inside CasADi, not node by node.

Everything that differs between plans of one shape is an input of the solve, not a constant of
the NLP: the distance and the start state (the parameter vector, with P), the input and theta
bounds (``lbg`` / ``ubg``) and the initial guess. So one solver serves every plan with the same
number of intervals and the same solver settings, for any plant and any distance; ``free_time``
and ``grid`` keep the solvers built in this process (a build costs tens of ms: 50 to 100 ms at
146 to 258 intervals on a loaded 2-core machine; the Opti graph they replace was built again, and
its solver with it, on every call).

Phi's derivatives are compiled to C: the solves spend most of their time evaluating them, and
the 40 m plan takes 0.5 s compiled against 3.5 to 4.3 s on CasADi's virtual machine (no faster
than the Opti graph: it is the evaluation, not the graph's build, that costs). They are compiled
once per machine into a library on disk (``library``, in ``library_dir()``: 5 to 6 s of gcc at
``COMPILE_FLAGS``), loaded and checked by every process that plans (about 1 s before its first
plan: CasADi's JIT compiles Phi and its reverse derivative, small, in the process). Without the
library (a folder that cannot be written) CasADi's JIT compiles them in each process (4 to 6 s);
without a C compiler they run on the virtual machine (one warning line per process): the same
plans, slower.

The variables, the constraints and their order are those of the Opti formulation the planner had
(T first in the free-time solve; the states column by column, then the inputs; the dynamics, the
start, the end, the input bound, the theta bound, T's bound). The free-time solve has IPOPT's
default options, so IPOPT takes the same path from the same guess to the same optimum (which
matters: the free-time problem has more than one local optimum, see ``trajectory``); the grid
solve starts its barrier at ``GRID_MU_INIT``.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from functools import cache, lru_cache
from pathlib import Path

import numpy as np

from ..files import user_cache_dir
from ..model.params import Params

__all__ = ["COMPILER", "COMPILE_FLAGS", "GRID_MU_INIT", "LIBRARY_ENV", "T_BOUNDS", "Solver", "eq14", "free_time",
           "grid", "ipopt_options", "library", "library_dir", "library_file", "plant_vector", "rk4_step", "rk4_update",
           "shoot", "solve"]

#: Flags of the C compiler that compiles Phi and its derivatives (None: no compiling, CasADi's
#: virtual machine). -O1: the 40 m grid solve's Hessian evaluates some 7 times faster than
#: uncompiled and twice as fast as at -O0; -O2 and -O3 measured no faster (within the noise of a
#: shared machine). Compiling one RK4 step, not the ``substeps`` steps of an interval at once,
#: keeps the compile at 4 to 6 s: the interval's derivatives compiled at -O1 took 25 s.
COMPILE_FLAGS: tuple[str, ...] | None = ("-O1",)

#: IPOPT's initial barrier parameter in the grid solve (its default: 0.1). The grid solve starts
#: from the free-time optimum, close to its own, and spends its first iterations at a barrier far
#: above what that needs: 1e-3 cut the 40 m solve from 43 to 31 iterations (1 / 20 / -2 m: 13 /
#: 22 / 17 to 13 / 21 / 18); 1e-2, 3e-3 and 3e-4 gave 34, 33 and 37. The plans move by up to
#: 2e-5 N (the grid's rate cost is tiny: IPOPT's tolerance leaves u that loose).
GRID_MU_INIT = 1e-3

#: Bounds on the free final time [s], as the planner has had them: they keep T positive and
#: finite in the solve and are active at no optimum of the study (T* 0.6 to 5.2 s).
T_BOUNDS = (0.05, 60.0)  # [s]

#: The C compiler of the library on disk (CasADi's JIT calls the same).
COMPILER = "gcc"

#: Environment variable naming the folder of the compiled library (``library_dir``).
LIBRARY_ENV = "GSMPC_COMPILED"

#: Why the compile failed, once it has in this process (then the virtual machine, warned once).
_WARNED: list[str] = []

#: Why the library on disk could not be had, when it could not (then CasADi's JIT in the process).
_LIBRARY_MISS: list[str] = []


def ipopt_options(tol: float, max_iter: int) -> dict:
    """The planner's IPOPT options: silent, to ``tol``, at most ``max_iter`` iterations."""
    return {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol,
            "ipopt.max_iter": max_iter}


def eq14(X, u, M, m, l, eta, g):  # noqa: E741 - the paper's l
    """Eq. 14 with f_m = f_M = 0 on CasADi symbols: the state's derivative."""
    import casadi as ca

    xd, th, thd = X[1], X[2], X[3]
    s, c = ca.sin(th), ca.cos(th)
    D = M + m * s * s
    N = u - eta * xd - m * l * thd * thd * s + m * g * s * c
    xdd = N / D
    thdd = c / l * xdd + g * s / l
    return ca.vertcat(xd, xdd, thd, thdd)


def plant_vector(p: Params) -> list[float]:
    """The P input of ``rk4_step``: the parameters eq. 14 uses."""
    return [p.M, p.m, p.l, p.eta, p.g]


def rk4_update(f, X, u, h):
    """X after one RK4 step of dX/dt = f(X, u) over h, u held (the planner's one formula)."""
    k1 = f(X, u)
    k2 = f(X + h / 2 * k1, u)
    k3 = f(X + h / 2 * k2, u)
    k4 = f(X + h * k3, u)
    return X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@cache
def rk4_step(flags: tuple[str, ...] | None = None):
    """Phi(X, u, h, P): one RK4 step of eq. 14 over h with u held, for the plant P. With
    ``flags``, its derivatives compiled with them: from the library on disk (``library``) when it
    can be had, else by CasADi's JIT in this process, Phi too, as the NLPs ask for them. None:
    nothing compiled."""
    import casadi as ca

    X, u, h, P = ca.SX.sym("X", 4), ca.SX.sym("u"), ca.SX.sym("h"), ca.SX.sym("P", 5)
    plain = ca.Function("rk4", [X, u, h, P], [rk4_update(lambda X, u: eq14(X, u, *ca.vertsplit(P)), X, u, h)])
    if flags is None:
        return plain
    jit = {"jit": True, "compiler": "shell",
           "jit_options": {"flags": list(flags), "directory": tempfile.gettempdir() + os.sep}}  # not the working folder
    try:
        derivatives = library(plain, flags, jit)
    except (OSError, RuntimeError, subprocess.SubprocessError) as e:  # no library: CasADi's JIT, in this process
        _LIBRARY_MISS.append(f"{type(e).__name__}: {(str(e).splitlines() or [''])[0]}"[:200])
        derivatives = {}
    return _remade(plain, {**jit, "cache": derivatives})


def _remade(f, opts: dict):
    """f (an SX function) again, with ``opts``."""
    import casadi as ca

    ins = f.sx_in()
    return ca.Function(f.name(), ins, f.call(ins), f.name_in(), f.name_out(), opts)


def library_dir() -> Path:
    """$GSMPC_COMPILED, else $XDG_CACHE_HOME/gsmpc/compiled, else ~/.cache/gsmpc/compiled."""
    return user_cache_dir(LIBRARY_ENV, "compiled")


def library(plain, flags: tuple[str, ...], jit: dict) -> dict:
    """The derivatives of Phi (``plain``, uncompiled) the NLPs ask for, as functions of the
    compiled library on disk: {name: function}, to prepopulate Phi's derivative cache (the
    reverse derivative an SX function, compiled with ``jit``, whose own cache holds its forward
    derivatives from the library).

    The library is named by a hash of Phi's C code, ``flags``, COMPILER and CasADi's version, and
    lists its functions beside it (``plan-KEY.json``). Which derivatives the NLPs ask for (their
    Jacobians' and Hessians' numbers of directions) is found, when it is compiled, by building a
    free-time and a grid NLP on ``plain``. It is compiled once (under a temporary name in its
    folder, then renamed: the list first, the library last), and on every load its functions are
    checked against the same derivatives of ``plain`` at a random point. One that cannot be
    loaded or read (truncated, garbage) is compiled again; one that loads but fails the check is
    removed (the next process compiles it again) and raises. A derivative the library lacks (an
    NLP of another shape asking for another number of directions) is compiled by CasADi's JIT."""
    import casadi as ca

    so = library_file(plain, flags)
    for attempt in range(2):
        try:
            if attempt or not so.is_file():
                _compile(plain, flags, so)
            names = json.loads(so.with_suffix(".json").read_text())
            ext = {k: ca.external(k, str(so)) for k in names}
        except (RuntimeError, ValueError, OSError):  # not a library (truncated, garbage, no list): compiled again
            if attempt:
                raise
            continue
        if all(_agrees(f, _derivative(plain, k)) for k, f in ext.items()):
            break
        so.unlink(missing_ok=True)  # not these functions: the next process compiles it again
        raise RuntimeError(f"the compiled planner library {so} does not agree with its functions")
    adj = f"adj1_{plain.name()}"
    out = {k: f for k, f in ext.items() if not k.endswith(adj)}
    if adj in ext:
        out[adj] = _remade(_derivative(plain, adj), {**jit, "cache": {k: f for k, f in ext.items()
                                                                       if k.endswith("_" + adj)}})
    return out


def library_file(plain, flags: tuple[str, ...]) -> Path:
    """Where the library of ``plain``'s derivatives compiled with ``flags`` is (or goes)."""
    import casadi as ca

    cg = ca.CodeGenerator("gsmpc_plan.c")
    cg.add(plain)
    key = hashlib.sha256("\n".join((cg.dump(), " ".join(flags), COMPILER, ca.__version__)).encode()).hexdigest()[:24]
    return library_dir() / f"plan-{key}.so"


def _derivative(plain, name: str):
    """The derivative of ``plain`` a library function's name names: fwdK_rk4, adj1_rk4, fwdK_adj1_rk4."""
    f = plain
    for part in reversed(name.split("_")[:-1]):
        f = f.reverse(int(part[3:])) if part.startswith("adj") else f.forward(int(part[3:]))
    return f


def _compile(plain, flags: tuple[str, ...], so: Path) -> None:
    """Find the derivatives of ``plain`` the NLPs ask for and compile them into ``so``, listed in
    ``so`` .json; both built under temporary names, then renamed (the list first)."""
    import casadi as ca

    # a free-time and a grid NLP of two steps an interval (a chain of steps asks for more than one)
    keep = [_build(12, h, 2, 1.0, 1e-8, 10, False, True, plain) for h in (None, 0.02)]  # noqa: F841
    found = {k: f for k, f in plain.cache().items() if not k.startswith("map")}
    adj = found.get(f"adj1_{plain.name()}")
    found.update({k: f for k, f in (adj.cache() if adj is not None else {}).items() if not k.startswith("map")})
    cg = ca.CodeGenerator("gsmpc_plan.c")
    for f in found.values():
        cg.add(f)
    so.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
        c, out, names = Path(tmp) / "plan.c", Path(tmp) / "plan.so", Path(tmp) / "plan.json"
        c.write_text(cg.dump())
        subprocess.run([COMPILER, *flags, "-fPIC", "-shared", str(c), "-o", str(out), "-lm"], check=True,
                       capture_output=True, timeout=600)
        names.write_text(json.dumps(sorted(found)))
        os.replace(names, so.with_suffix(".json"))
        os.replace(out, so)


def _agrees(ext, f) -> bool:
    """ext (from the library) gives what f gives, at a random point."""
    rng = np.random.default_rng(0)
    args = [rng.uniform(0.1, 1.0, f.size_in(i)) for i in range(f.n_in())]
    return all(np.allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)
               for a, b in zip(ext.call(args), f.call(args), strict=True))


def shoot(X, U, h, P, substeps: int, step=None):
    """The ends of n intervals from their starts X (4, n) with inputs U (1, n) over h (scalar or
    (1, n)): ``substeps`` RK4 steps each, every step one mapped call of ``step`` (default: the
    compiled Phi) over the n intervals."""
    step = (step or _step_or_vm()).map(X.shape[1])
    for _ in range(substeps):
        X = step(X, U, h / substeps, P)
    return X


class Solver:
    """One built NLP: ``fn`` (an nlpsol) with the variables' layout. Parameter vector: distance,
    start (4), P (5)."""

    def __init__(self, fn, n: int, free: bool, from_start: bool, theta: bool):
        self.fn, self.n, self.free, self.from_start, self.theta = fn, n, free, from_start, theta

    def bounds(self, u_lim: float, theta_limit: float | None) -> tuple[np.ndarray, np.ndarray]:
        """lbg, ubg: the dynamics, the start and the end are equalities; the input, theta (and T) bounds."""
        n, zero = self.n, np.zeros(4 * self.n + 8)
        nth = (n if self.from_start else n + 1) if self.theta else 0
        lo = [zero, np.full(n, -u_lim), np.full(nth, -(theta_limit or 0.0))]
        hi = [zero, np.full(n, u_lim), np.full(nth, theta_limit or 0.0)]
        if self.free:
            lo.append([T_BOUNDS[0]])
            hi.append([T_BOUNDS[1]])
        return np.concatenate(lo), np.concatenate(hi)

    def split(self, w) -> tuple[float | None, np.ndarray, np.ndarray]:
        """T (None on the grid), X (n+1, 4), u (n,) of a solution vector."""
        w = np.asarray(w, dtype=float).ravel()
        o = 1 if self.free else 0
        X = w[o:o + 4 * (self.n + 1)].reshape(self.n + 1, 4)
        return (float(w[0]) if self.free else None), X, w[o + 4 * (self.n + 1):]


def _build(n: int, h: float | None, substeps: int, rate_weight: float, tol: float, max_iter: int,
           from_start: bool, theta: bool, step=None) -> Solver:
    """The NLP on n intervals: of length h, minimising the rate sum; or (h None) of length T / n,
    minimising T."""
    import casadi as ca

    free = h is None
    o = 1 if free else 0
    w = ca.MX.sym("w", o + 5 * n + 4)
    par = ca.MX.sym("par", 10)
    X = ca.reshape(w[o:o + 4 * (n + 1)], 4, n + 1)
    U = ca.reshape(w[o + 4 * (n + 1):], 1, n)
    dt = w[0] / n if free else h
    g = [ca.vec(shoot(X[:, :-1], U, dt, par[5:], substeps, step) - X[:, 1:]), X[:, 0] - par[1:5],
         X[:, -1] - ca.vertcat(par[0], 0, 0, 0), U.T]
    if theta:  # from a given start, on what follows it (the start is as it is)
        g.append(X[2, 1:].T if from_start else X[2, :].T)
    if free:
        g.append(w[0])
        f = w[0]
    else:
        f = rate_weight * ca.sumsqr(U[1:] - U[:-1]) + rate_weight * (U[0] ** 2 + U[-1] ** 2)
    opts = ipopt_options(tol, max_iter) if free else {**ipopt_options(tol, max_iter), "ipopt.mu_init": GRID_MU_INIT}
    fn = ca.nlpsol("plan", "ipopt", {"x": w, "p": par, "f": f, "g": ca.vertcat(*g)}, opts)
    return Solver(fn, n, free, from_start, theta)


def _step_or_vm():
    """``rk4_step`` compiled with COMPILE_FLAGS, or uncompiled when that fails (warned once)."""
    if COMPILE_FLAGS is not None and not _WARNED:
        try:
            return rk4_step(COMPILE_FLAGS)
        except RuntimeError as e:
            why = [ln for ln in str(e).splitlines() if "failed" in ln.lower()] or str(e).splitlines() or [""]
            _WARNED.append(why[-1][-160:])
            print(f"gsmpc: warning: the planner's dynamics could not be compiled ({_WARNED[0]}); "
                  "planning on CasADi's virtual machine", file=sys.stderr, flush=True)
    return rk4_step(None)


@lru_cache(maxsize=16)
def free_time(N: int, substeps: int, tol: float, max_iter: int, from_start: bool, theta: bool) -> Solver:
    """The free-final-time NLP on N intervals (built once per shape in a process)."""
    return _build(N, None, substeps, 0.0, tol, max_iter, from_start, theta)


@lru_cache(maxsize=64)
def grid(n: int, Ts: float, substeps: int, rate_weight: float, tol: float, max_iter: int, from_start: bool,
         theta: bool) -> Solver:
    """The grid NLP on n intervals of Ts (built once per shape in a process)."""
    return _build(n, Ts, substeps, rate_weight, tol, max_iter, from_start, theta)


def solve(S: Solver, w0: np.ndarray, distance: float, start, p: Params, u_lim: float, theta_limit: float | None):
    """Solve S from w0: (T, X, u, IPOPT's stats); RuntimeError when IPOPT does not succeed."""
    lbg, ubg = S.bounds(u_lim, theta_limit)
    par = np.concatenate(([distance], np.zeros(4) if start is None else start, plant_vector(p)))
    r = S.fn(x0=w0, p=par, lbg=lbg, ubg=ubg)
    stats = S.fn.stats()
    if not stats["success"]:
        raise RuntimeError(f"IPOPT: {stats['return_status']} after {stats['iter_count']} iterations")
    return (*S.split(r["x"]), stats)
