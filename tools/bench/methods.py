"""The same MPC problem by other means, replayed on the recorded states (active model, x_t and
u_prev of each step): bare OSQP (only the solve of the set-up workspace), naive OSQP (new
workspace per step), cvxpy with Parameters (OSQP and CLARABEL), do-mpc with IPOPT, DAQP (Model
update + solve, and daqp.solve; the faster is the floor), and the GSMPC step itself with both
backends, in the same tight loop so that the ratios compare like with like. Also: where the time
of a step goes, and a cProfile of it.
"""

from __future__ import annotations

import cProfile
import io
import math
import os
import pstats
import sys

import numpy as np

from gsmpc import Controller
from gsmpc.control import GOVERNOR_LEAD, Decision, GainSchedule, MPCResult, governed_target

from .common import NOT_INSTALLED, REPO, agreement, ns, optional, stats
from .latency import Recorded, config_of

__all__ = ["Method", "GsmpcStep", "OsqpBare", "OsqpNaive", "Cvxpy", "DoMpc", "DaqpModel", "DaqpSolve", "replay",
           "method_list", "step_breakdown", "profile_step", "pstats_text"]


class Method:
    """A way to solve the recorded MPC problems. ``start()`` resets warm starts (a new pass);
    ``step(k)`` returns (u0, ns): the first move and the timed part's duration."""

    name = ""
    expensive = False  # fewer passes
    reference: str | None = None  # the method whose answers this one's must match (None: the recorded u)

    def __init__(self, rec: Recorded):
        self.rec = rec

    def start(self) -> None:
        pass

    def step(self, k: int):
        raise NotImplementedError


#: [N] The estimated input disturbances [d_cart, d_pole] of the "with d" rows: what an
#: offset-free step predicts with (a step a filter hands over: ``gsmpc.control.estimator``), held
#: for the whole recorded run so that the step and its floor solve the same QPs.
D_EST = np.array([0.8, -0.3])


class GsmpcStep(Method):
    """Controller.step (governor + schedule + vectors + solve + bookkeeping), fresh per pass; with
    ``d``, the step with the estimated input disturbances (an estimator's)."""

    def __init__(self, rec, solver="osqp", d=None):
        super().__init__(rec)
        self.name = f"GSMPC step ({solver})" if d is None else f"GSMPC step with d ({solver})"
        self.ctrl = Controller(config_of(rec.settings.with_(solver=solver)))
        self.d = d
        if d is not None:  # its answers move with d: held against the floor's on the same QPs
            self.reference = "DAQP Model update+solve (with d)"

    def start(self):
        self.ctrl.reset()

    def step(self, k):
        X, xd, dist = self.rec.X[k], self.rec.x_d[k], self.d
        if dist is not None:  # the recorded u_prev (the d step's own u differs): the floor's very QP
            self.ctrl.u_prev = float(self.rec.u_prev[k])
        t0 = ns()
        d = self.ctrl.step(X, xd) if dist is None else self.ctrl.step(X, xd, dist)
        t1 = ns()
        return d.u, t1 - t0


def _bank(rec, d=None):
    """A fresh controller bank of the recorded settings, and the step's QP vectors per step (with
    the disturbances d, or none)."""
    ctrl = Controller(config_of(rec.settings))
    bank = ctrl.schedule.controllers
    vecs = [bank[i].qp_vectors(rec.X[k], rec.x_d[k], rec.u_prev[k], d) for k, i in enumerate(rec.idx)]
    return ctrl, bank, vecs


class OsqpBare(Method):
    """The OSQP workspace of the GSMPC's own backend: update_data_vec (untimed), then only solve()
    is timed. Hand-overs between models warm-start like GainSchedule does, so the iterates are the
    GSMPC's. Also records update time, OSQP's internal solve_time and the iterations."""

    name = "OSQP bare solve()"

    def __init__(self, rec):
        super().__init__(rec)
        self.ctrl, self.bank, self.vecs = _bank(rec)
        self.upd_ns, self.inner_s, self.iters = [], [], []

    def start(self):
        self.ctrl.reset()
        self.prev = None

    def step(self, k):
        i = self.rec.idx[k]
        mpc = self.bank[i]
        if self.prev is not None:
            GainSchedule.hand_over(self.prev, mpc)  # as the schedule does on a switch
        self.prev = mpc
        q, l, u, w = self.vecs[k]
        t0 = ns()
        mpc.qp.update_vectors(q, l, u)
        t1 = ns()
        x, y, info = mpc.qp.solve_only()
        t2 = ns()
        mpc.last_solution = (x, y)
        self.upd_ns.append(t1 - t0)
        self.inner_s.append(info.solve_time)
        self.iters.append(info.iter)
        return mpc.first_move(w, x), t2 - t1


class OsqpNaive(Method):
    """A new osqp.OSQP() + setup + solve per step on the same condensed H (upper triangle, CSC), A,
    q, l, u and the same settings; the CSC matrices are converted once, outside the timing."""

    name = "OSQP naive (setup+solve)"

    def __init__(self, rec):
        import scipy.sparse as sp

        super().__init__(rec)
        self.ctrl, self.bank, self.vecs = _bank(rec)
        self.P = [sp.triu(sp.csc_matrix(m.H), format="csc") for m in self.bank]
        self.A = [sp.csc_matrix(m.Acon) for m in self.bank]
        s = rec.settings
        self.kw = dict(eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter, polishing=bool(s.polish),
                       verbose=False)

    def step(self, k):
        i = self.rec.idx[k]
        q, l, u, w = self.vecs[k]
        t0 = ns()
        solver = optional("osqp").OSQP()
        solver.setup(P=self.P[i], q=q, A=self.A[i], l=l, u=u, **self.kw)
        res = solver.solve(raise_error=False)
        t1 = ns()
        mpc = self.bank[i]
        return mpc.first_move(w, res.x), t1 - t0


class Cvxpy(Method):
    """The same condensed QP in v, written once in cvxpy with Parameters q, l, u (DPP), one Problem
    per model; per step: set the three parameter values and .solve() (both timed)."""

    expensive = True

    def __init__(self, rec, solver):
        super().__init__(rec)
        self.solver = solver
        self.name = f"cvxpy + {solver}"
        self.ctrl, self.bank, self.vecs = _bank(rec)
        s = rec.settings
        self.kw = ({"eps_abs": s.eps_abs, "eps_rel": s.eps_rel, "max_iter": s.max_iter, "polishing": False,
                    "warm_start": True} if solver == "OSQP" else {})
        self.probs = {}
        for i in sorted(set(rec.idx.tolist())):
            m = self.bank[i]
            cp = optional("cvxpy")
            v = cp.Variable(m.H.shape[0])
            q, lo, hi = cp.Parameter(m.H.shape[0]), cp.Parameter(m.Acon.shape[0]), cp.Parameter(m.Acon.shape[0])
            prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(v, cp.psd_wrap(m.H)) + q @ v),
                              [m.Acon @ v >= lo, m.Acon @ v <= hi])
            if not prob.is_dpp():  # pragma: no cover
                raise RuntimeError("the cvxpy problem is not DPP")
            self.probs[i] = (prob, v, q, lo, hi)

    def step(self, k):
        i = self.rec.idx[k]
        prob, v, q, lo, hi = self.probs[i]
        qv, lv, uv, w = self.vecs[k]
        t0 = ns()
        q.value, lo.value, hi.value = qv, lv, uv
        prob.solve(solver=self.solver, **self.kw)
        t1 = ns()
        mpc = self.bank[i]
        if v.value is None:
            return math.nan, t1 - t0
        return mpc.first_move(w, v.value), t1 - t0


class DoMpc(Method):
    """do-mpc's MPC with its default IPOPT on the discrete linear model x+ = Ad x + Bu u + cd of each
    model of the bank: lterm = mterm = w_x (x - x_t)^2 + w_theta theta^2 (so the cost runs over
    x_1..x_p like gsmpc's; the x_0 term is a constant), rterm w_du (u - u_prev)^2, |u| <= u_max,
    x_t a time-varying parameter, n_robust = 0, store_full_solution = False, IPOPT silent.
    Per step: x_t and u0 (= the recorded u_prev, which the rterm uses) are set, make_step(x0) is
    timed. States are fed in order, so IPOPT warm-starts from the previous step's solution."""

    name = "do-mpc + IPOPT"
    expensive = True

    def __init__(self, rec):
        super().__init__(rec)
        self.ctrl, self.bank, _ = _bank(rec)
        s = rec.settings
        self.cur = {"x_t": 0.0}
        casadi = optional("casadi")
        opts = getattr(casadi, "GlobalOptions", None)
        if hasattr(opts, "setNumpyMode"):  # casadi >= 3.8 warns about do-mpc's numpy calls
            opts.setNumpyMode(-1)  # -1: the legacy behaviour do-mpc 5.1 expects, silently
        self.mpcs = {i: self._build(self.bank[i].model, s) for i in sorted(set(rec.idx.tolist()))}

    def _build(self, mdl, s):
        casadi, do_mpc = optional("casadi"), optional("do_mpc")
        model = do_mpc.model.Model("discrete")
        x = model.set_variable("_x", "x", shape=(4, 1))
        u = model.set_variable("_u", "u")
        xt = model.set_variable("_tvp", "x_t")
        model.set_rhs("x", casadi.DM(mdl.Ad) @ x + casadi.DM(mdl.Bu.reshape(4, 1)) * u
                      + casadi.DM(mdl.cd.reshape(4, 1)))
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = s.horizon
        mpc.settings.t_step = s.Ts
        mpc.settings.n_robust = 0
        mpc.settings.store_full_solution = False
        mpc.settings.supress_ipopt_output()
        cost = s.w_x * (x[0] - xt) ** 2 + s.w_theta * x[2] ** 2
        mpc.set_objective(lterm=cost, mterm=cost)
        mpc.set_rterm(u=s.w_du)
        mpc.bounds["lower", "_u", "u"] = -s.u_max
        mpc.bounds["upper", "_u", "u"] = s.u_max
        tvp = mpc.get_tvp_template()
        cur = self.cur

        def tvp_fun(t_now):
            tvp["_tvp", :, "x_t"] = cur["x_t"]
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        return mpc

    def start(self):
        for mpc in self.mpcs.values():
            mpc.reset_history()
            mpc.x0 = self.rec.X[0].reshape(4, 1)
            mpc.u0 = np.zeros((1, 1))
            mpc.set_initial_guess()

    def step(self, k):
        mpc = self.mpcs[self.rec.idx[k]]
        self.cur["x_t"] = float(self.rec.x_d[k])
        mpc.u0 = np.array([[self.rec.u_prev[k]]])
        x0 = self.rec.X[k].reshape(4, 1)
        t0 = ns()
        u = mpc.make_step(x0)
        t1 = ns()
        return float(np.asarray(u).ravel()[0]), t1 - t0


class DaqpModel(Method):
    """daqp.Model per model, set up once like gsmpc's backend (same primal_tol, iter_limit);
    per step update(f, bupper, blower) + solve() timed. It keeps its working set between solves."""

    name = "DAQP Model update+solve"

    def __init__(self, rec, d=None):
        super().__init__(rec)
        self.ctrl, self.bank, self.vecs = _bank(rec, d)
        if d is not None:
            self.name = "DAQP Model update+solve (with d)"
            self.reference = "GSMPC step with d (daqp)"
        s = rec.settings
        self.settings = {"primal_tol": min(1e-6, s.eps_abs * 100), "iter_limit": int(s.max_iter)}

    def start(self):
        self.models = {}
        for i in sorted(set(self.rec.idx.tolist())):
            m = self.bank[i]
            q, l, u, _ = self.vecs[int(np.flatnonzero(self.rec.idx == i)[0])]
            sense = np.zeros(len(l), dtype=np.int32)
            sense[l == u] = 5
            d = optional("daqp").Model()
            d.setup(np.ascontiguousarray(m.H), q, np.ascontiguousarray(m.Acon), u, l, sense)
            d.settings = self.settings
            self.models[i] = d

    def step(self, k):
        i = self.rec.idx[k]
        q, l, u, w = self.vecs[k]
        d = self.models[i]
        t0 = ns()
        d.update(f=q, bupper=u, blower=l)
        x, _, flag, _ = d.solve()
        t1 = ns()
        mpc = self.bank[i]
        return mpc.first_move(w, x), t1 - t0


class DaqpSolve(Method):
    """daqp.solve(H, f, A, bupper, blower, sense) per step: set-up, factorisation and a cold start
    every time."""

    name = "DAQP daqp.solve()"

    def __init__(self, rec):
        super().__init__(rec)
        self.ctrl, self.bank, self.vecs = _bank(rec)
        s = rec.settings
        self.H = [np.ascontiguousarray(m.H) for m in self.bank]
        self.A = [np.ascontiguousarray(m.Acon) for m in self.bank]
        self.sense = [np.where(m.equality_rows, 5, 0).astype(np.int32) for m in self.bank]
        self.kw = {"primal_tol": min(1e-6, s.eps_abs * 100), "iter_limit": int(s.max_iter)}

    def step(self, k):
        i = self.rec.idx[k]
        q, l, u, w = self.vecs[k]
        t0 = ns()
        x, _, flag, _ = optional("daqp").solve(self.H[i], q, self.A[i], u, l, self.sense[i], **self.kw)
        t1 = ns()
        mpc = self.bank[i]
        return mpc.first_move(w, x), t1 - t0


def replay(rec: Recorded, methods: list[Method], passes: int, expensive_passes: int, warmup: int) -> dict:
    """Each method on the recorded sequence: one warm-up (``warmup`` steps), then passes in
    round-robin order (method A pass 1, method B pass 1, ..., A pass 2, ...) so that a slow spell
    of the machine does not land on one method only."""
    n = len(rec.u)
    t_ns = {m.name: [] for m in methods}
    answers = {m.name: None for m in methods}
    for m in methods:
        m.start()
        for k in range(min(warmup, n)):
            m.step(k)
    for p in range(passes):
        for m in methods:
            if m.expensive and p >= expensive_passes:
                continue
            m.start()
            us = np.empty(n)
            for k in range(n):
                us[k], dt = m.step(k)
                t_ns[m.name].append(dt)
            if answers[m.name] is None:
                answers[m.name] = us
    active = rec.plan_active
    out = {}
    for m in methods:
        st = stats(t_ns[m.name])
        ref = answers.get(m.reference) if m.reference is not None else None
        st.update(agreement(answers[m.name], rec.u if ref is None else ref, active))
        st["passes"] = passes if not m.expensive else min(passes, expensive_passes)
        if isinstance(m, OsqpBare):
            st["update_us_median"] = float(np.median(m.upd_ns) / 1e3)
            st["inside_osqp_us_median"] = float(np.median(m.inner_s) * 1e6)
            st["iterations_median"] = float(np.median(m.iters))
        out[m.name] = st
    return out


def method_list(rec: Recorded, heavy: bool) -> tuple[list[Method], dict]:
    """The methods to run (heavy: also cvxpy and do-mpc), and the rows that cannot run."""
    methods, missing = [GsmpcStep(rec, "osqp")], {}
    methods.append(OsqpBare(rec))
    methods.append(OsqpNaive(rec))
    if optional("daqp") is not None:
        methods += [GsmpcStep(rec, "daqp"), DaqpModel(rec), DaqpSolve(rec), GsmpcStep(rec, "daqp", D_EST),
                    DaqpModel(rec, D_EST)]
    else:
        for name in ("GSMPC step (daqp)", DaqpModel.name, DaqpSolve.name, "GSMPC step with d (daqp)",
                     "DAQP Model update+solve (with d)"):
            missing[name] = NOT_INSTALLED
    if heavy:
        cp = optional("cvxpy")
        if cp is not None:
            for solver in ("OSQP", "CLARABEL"):
                if solver in cp.installed_solvers():
                    methods.append(Cvxpy(rec, solver))
                else:
                    missing[f"cvxpy + {solver}"] = NOT_INSTALLED
        else:
            missing["cvxpy + OSQP"] = missing["cvxpy + CLARABEL"] = NOT_INSTALLED
        if optional("casadi") is not None and optional("do_mpc") is not None:
            methods.append(DoMpc(rec))
        else:
            missing[DoMpc.name] = NOT_INSTALLED
    return methods, missing


def step_breakdown(rec: Recorded, passes: int) -> dict:
    """The OSQP step cut into its parts, timed separately on the recorded sequence, through the
    public pieces Controller.step is made of (governor, GainSchedule.select / hand_over, the QP
    data mat-vec, the backend's solve, first move + MPCResult + Decision)."""
    ctrl = Controller(config_of(rec.settings))
    sched = ctrl.schedule
    points = sched.points.tolist()
    parts = {k: [] for k in ("governor", "schedule", "qp vectors (one mat-vec)", "QP update + solve",
                             "u0 + MPCResult + Decision")}
    for _ in range(passes):
        ctrl.reset()
        u_prev = 0.0
        for k in range(len(rec.u)):
            X, xd = rec.X[k], rec.x_d[k]
            t0 = ns()
            xt = governed_target(X[0], xd, ctrl.config.governor)
            t1 = ns()
            i = sched.select(X[2])
            if sched.active is not None and i != sched.active:
                sched.hand_over(sched.controllers[sched.active], sched.controllers[i])
            sched.active = i
            t2 = ns()
            mpc = sched.controllers[i]
            w = np.array((X[0] - xt, X[1], X[2], X[3], u_prev, xt, 1.0))
            q, l, u = mpc.split_qp_data(mpc.qp_data_matrix @ w)
            t3 = ns()
            v, y, ok, status, iters = mpc.qp.solve(q, l, u)
            t4 = ns()
            u0 = mpc.first_move(w, v)
            mpc.last_solution = (v, y)
            res = MPCResult(u0, status, 0.0, iters, False)
            u_prev = res.u
            Decision(res.u, {"controller": i, "theta_i": points[i], "x_target": xt, "qp_status": res.status,
                             "solve_time": res.solve_time, "qp_iter": res.iterations, "fallback": res.fallback})
            t5 = ns()
            for name, a, b in zip(parts, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5)):
                parts[name].append(b - a)
    out = {name: float(np.median(v) / 1e3) for name, v in parts.items()}
    out["sum of medians"] = float(sum(out.values()))
    g = []  # the loop runs without governor; what the shipped one would add to a step
    for k in range(len(rec.u)):
        X, xd = rec.X[k], rec.x_d[k] + 20.0
        t0 = ns()
        governed_target(X[0], xd, GOVERNOR_LEAD)
        g.append(ns() - t0)
    out["(shipped governor, not in the sum)"] = float(np.median(g) / 1e3)
    return out


def profile_step(rec: Recorded, passes: int, top: int = 25) -> str:
    """cProfile of Controller.step (OSQP) on the recorded sequence, sorted by own time."""
    ctrl = Controller(config_of(rec.settings))
    pr = cProfile.Profile()
    for _ in range(passes):
        ctrl.reset()
        pr.enable()
        for k in range(len(rec.u)):
            ctrl.step(rec.X[k], rec.x_d[k])
        pr.disable()
    return pstats_text(pr, top)


def pstats_text(pr, top) -> str:
    """The profile sorted by own time, with file names relative to the package roots (no machine paths)."""
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(top)
    roots = sorted({str(REPO)} | {str(p) for p in sys.path if p}, key=len, reverse=True)
    out = []
    for line in buf.getvalue().splitlines():
        for root in roots:
            line = line.replace(root + os.sep, "")
        out.append(line)
    return "\n".join(out)
