"""QP backends for the MPC: min 0.5 v'Hv + q'v  s.t.  l <= A v <= u, with H and A fixed at setup.

``osqp`` (the default, a runtime dependency) and ``daqp`` (optional: ``pip install "gsmpc[daqp]"``),
a dense dual active-set solver made for small MPC QPs. Both keep their workspace between solves
and warm-start from the previous solution.
"""

from __future__ import annotations

import math
import signal

import numpy as np

from ..registry import Entry, Registry

__all__ = ["QP_SOLVERS", "make_qp_solver", "OsqpQP", "DaqpQP"]

# solve(q, l, u) returns a plain tuple (x, y, ok, status, iterations): primal, dual (constraint
# multipliers), solved to the requested tolerance, the solver's status text, its iterations.
# (A tuple, not an object: this is the innermost call of the closed loop.)


#: OSQP checks its termination criteria every this many iterations (its default: 25). Warm-started
#: MPC solves converge in 10-50 iterations, so checking every 25 overshoots by up to 24; every 10
#: cut the solve at p = 40 from 50 to 30 iterations (140 -> 101 us, python -m tools.bench) with u the
#: same to 1e-6 N. Every iteration (1) was seen to stop too early at p = 80.
CHECK_TERMINATION = 10


class OsqpQP:
    """OSQP, set up once; each solve updates q, l, u and warm-starts from the last solution."""

    name = "osqp"

    def __init__(self, H, q, A, l, u, *, eps_abs: float, eps_rel: float, max_iter: int, polish: bool):
        import osqp
        import scipy.sparse as sp  # here, not at the top: only OSQP needs it (import cost)

        self.solver = osqp.OSQP()
        self.solver.setup(P=sp.triu(sp.csc_matrix(H), format="csc"), q=q, A=sp.csc_matrix(A), l=l, u=u,
                          eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter, polishing=bool(polish),
                          warm_starting=True, verbose=False, check_termination=CHECK_TERMINATION)
        # The wrapper's update()/solve() rebuild dicts and namespaces on every call (~15 us); the
        # extension object underneath takes the vectors directly. Fall back if it moves.
        self._ext = getattr(self.solver, "_solver", None)
        if not all(hasattr(self._ext, a) for a in ("update_data_vec", "solve", "info", "solution")):
            self._ext = None
        self._solved = osqp.SolverStatus.OSQP_SOLVED
        self._sigint = osqp.SolverStatus.OSQP_SIGINT

    def solve(self, q, l, u):
        self.update_vectors(q, l, u)
        x, y, info = self.solve_only()
        if info.status_val == self._sigint:
            # OSQP listens for Ctrl-C during a solve and stops: hand the signal on to whatever
            # handler the program has (the sim stops at the next control step).
            signal.raise_signal(signal.SIGINT)
        ok = info.status_val == self._solved and math.isfinite(x.dot(x))  # NaN/inf anywhere shows in x.x
        return x, y, ok, info.status, info.iter

    def update_vectors(self, q, l, u) -> None:
        """Set the step's q, l, u in the workspace (no solve)."""
        if self._ext is not None:
            self._ext.update_data_vec(q=q, l=l, u=u)
        else:  # only with a future OSQP wrapper (tests force this path)
            self.solver.update(q=q, l=l, u=u)

    def solve_only(self):
        """The bare OSQP solve of the data already set: (x, y, info), info with OSQP's own
        ``status``, ``status_val``, ``iter`` and ``solve_time`` [s]. (The benchmark's floor.)"""
        if self._ext is not None:
            self._ext.solve()
            sol = self._ext.solution
            return sol.x, sol.y, self._ext.info  # fresh arrays on each access (osqp 1.x)
        res = self.solver.solve(raise_error=False)  # only with a future OSQP wrapper (tests force it)
        return res.x, res.y, res.info

    def warm_start(self, x, y) -> None:
        self.solver.warm_start(x=x, y=y)

    def set_max_iter(self, n: int) -> None:
        self.solver.update_settings(max_iter=int(n))


class DaqpQP:
    """DAQP on the same dense QP; its workspace keeps the working set between solves."""

    name = "daqp"

    def __init__(self, H, q, A, l, u, *, eps_abs: float, eps_rel: float, max_iter: int, polish: bool):
        try:
            import daqp
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("the daqp QP backend needs the daqp package: pip install 'gsmpc[daqp]'") from None
        self.model = daqp.Model()
        self._sense = np.zeros(len(l), dtype=np.int32)
        eq = np.asarray(l) == np.asarray(u)
        self._sense[eq] = 5  # DAQP's equality constraints
        flag, _ = self.model.setup(np.ascontiguousarray(H), np.ascontiguousarray(q), np.ascontiguousarray(A),
                                   np.ascontiguousarray(u), np.ascontiguousarray(l), self._sense)
        if flag < 0:
            raise RuntimeError(f"DAQP setup failed (exitflag {flag})")
        self.model.settings = {"primal_tol": min(1e-6, eps_abs * 100), "iter_limit": int(max_iter)}

    def solve(self, q, l, u):
        model = self.model
        model.update(f=q, bupper=u, blower=l)
        x, _, flag, info = model.solve()
        if flag >= 1 and math.isfinite(x.dot(x)):  # NaN/inf anywhere shows in x.x
            return x, info["lam"], True, "solved", info["iterations"]
        return x, info["lam"], False, f"exitflag {flag}", info["iterations"]

    def warm_start(self, x, y) -> None:
        pass  # DAQP warm-starts from its own working set

    def set_max_iter(self, n: int) -> None:
        self.model.settings = {"iter_limit": int(n)}


#: name -> Entry("module:class", one line of help): MPCSettings.solver and the CLI's --qp-solver.
QP_SOLVERS: Registry[Entry] = Registry("QP solver", {
    "osqp": Entry(f"{__name__}:OsqpQP", "OSQP, an ADMM solver (the default)"),
    "daqp": Entry(f"{__name__}:DaqpQP", "DAQP, a dual active-set solver (pip install 'gsmpc[daqp]')"),
})


def make_qp_solver(name: str, H, q, A, l, u, **settings):
    cls = QP_SOLVERS.load(name)
    return cls(H, q, A, l, u, **settings)
