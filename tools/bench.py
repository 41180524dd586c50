"""Benchmark of gsmpc: controller step latency, the same MPC solved by other means, closed-loop
throughput on MuJoCo and the wall time of the whole paper. A benchmark, not a timed unit test:
it measures, prints a table and writes the figures as JSON; the goals are printed PASS/MISS and
never fail the run.

Usage (from the repository root)::

    python tools/bench.py                     # full run, a few minutes
    python tools/bench.py --quick             # smoke run (< 1 min): shorter loops, fewer repeats
    python tools/bench.py --skip-paper        # without the two 24-case subprocess runs
    python tools/bench.py --profile           # also cProfile the OSQP step at p = 40
    python tools/bench.py --out docs/bench_results.json

What is measured (one run, one machine; compare only figures of the same run):

1. Controller step latency: ``Controller.step`` (governor + schedule + QP update + solve +
   bookkeeping) timed around the call with ``time.perf_counter_ns`` on a MuJoCo closed loop, at
   p = 20, 40, 80 with Ts = 0.05 s and at the shipped default Ts = 0.02 s, p = 50. The loop has
   no governor and follows a square-wave reference (0 <-> A every 3 s; A = 4 m at Ts = 0.05,
   3 m at Ts = 0.02, where 4 m drops the pole), so that the input bound is active during the
   transients and inactive the rest. The shipped governor (3 m lead) keeps |u| < u_max
   throughout the paper's cases, which is why it is switched off here. The loop is run twice
   from the same start: the first run warms up and records the states, the second is timed
   (it must give the same inputs).
2. The same MPC problem by other means, replayed on the recorded states (the active model, x_t
   and u_prev of each step): bare OSQP (only ``solve()`` of the set-up workspace, vectors
   already updated), naive OSQP (new ``osqp.OSQP()`` + setup + solve per step), cvxpy with
   Parameters (OSQP and CLARABEL), do-mpc with IPOPT, DAQP (``daqp.Model`` update + solve, and
   ``daqp.solve``; the faster is the floor), and the GSMPC step itself with both backends,
   replayed in the same tight loop so that the ratios compare like with like.
3. Throughput: real-time factor of one 30 s case (pulse_xd20 D, shipped controller) via
   ``gsmpc.sim.run_case``, logs off and logs on (MCAP + CSV during/after the case, Rerun replay as
   the study does), beside pure MuJoCo stepping of the same physics steps (Python loop with ctrl
   and xfrc writes: the floor; ``mj_step(nstep=N)``: the C-loop floor).
4. The whole paper: ``python -m gsmpc.sim --scenario all --jobs 2 --quiet --no-figure`` as a
   subprocess, logs off and on, against 24 x 30000 pure mj_step calls divided by 2.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from gsmpc.controller import Controller, ControllerConfig, governed_target
from gsmpc.mpc import MPCSettings
from gsmpc.plant import MujocoPlant

ns = time.perf_counter_ns
TOL_U = 1e-4  # [N] answers agree when their first moves differ by at most this
REPO = Path(__file__).resolve().parent.parent

# -- optional dependencies -------------------------------------------------------------------------


def _try_import(name):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return __import__(name)
    except Exception:  # ImportError, or a broken install
        return None


osqp = daqp = cp = casadi = do_mpc = None  # set by load_optional(): a spawned worker does not need them


def load_optional() -> None:
    """Import the solvers the comparison uses; a missing one stays None ("not installed")."""
    global osqp, daqp, cp, casadi, do_mpc
    osqp = _try_import("osqp")
    daqp = _try_import("daqp")
    cp = _try_import("cvxpy")
    casadi = _try_import("casadi")
    do_mpc = _try_import("do_mpc") if casadi is not None else None

NOT_INSTALLED = "not installed"

# -- machine ------------------------------------------------------------------------------------------

PACKAGES = ("gsmpc", "numpy", "scipy", "osqp", "daqp", "cvxpy", "clarabel", "do-mpc", "casadi", "mujoco",
            "mcap", "rerun-sdk")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = NOT_INSTALLED
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "python": platform.python_version(),
        "platform": f"{platform.system()} {platform.release()} {platform.machine()}",
        "versions": versions,
        "blas_threads_env": {k: os.environ.get(k, "unset") for k in
                             ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
        "loadavg_start": _loadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


# -- statistics ---------------------------------------------------------------------------------------


def stats(samples_ns) -> dict:
    a = np.asarray(samples_ns, dtype=float) / 1e3  # -> us
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "median_us": float(np.median(a)), "p90_us": float(np.percentile(a, 90)),
            "p99_us": float(np.percentile(a, 99)), "min_us": float(a.min())}


def agreement(u, u_ref, active) -> dict:
    """First moves of a method against the GSMPC's (OSQP) answers."""
    d = np.abs(np.asarray(u, dtype=float) - u_ref)
    k = int(np.nanargmax(d)) if np.any(np.isfinite(d)) else 0
    return {"max_du": float(np.nanmax(d)), "n_over_tol": int(np.sum(~(d <= TOL_U))), "worst_step": k,
            "worst_step_bound_active": bool(active[k])}


# -- 1. the closed loop ---------------------------------------------------------------------------------

SQUARE_HALF_PERIOD = 3.0  # [s] the reference toggles 0 <-> A this often


def square_amplitude(Ts: float) -> float:
    """Step size of the square-wave reference [m]: large enough that the bound is active in the
    transients, small enough that the pole stays up (at Ts = 0.02 a 4 m step drops it)."""
    return 4.0 if Ts >= 0.04 else 3.0


def x_ref(t: float, amp: float) -> float:
    return amp if int(t // SQUARE_HALF_PERIOD) % 2 == 0 else 0.0


@dataclass
class Recorded:
    """The closed loop's states and the GSMPC's answers, step by step."""

    settings: MPCSettings
    X: np.ndarray  # (n, 4)
    x_d: np.ndarray  # reference
    x_t: np.ndarray  # what the MPC saw (no governor: = x_d)
    u_prev: np.ndarray
    idx: np.ndarray  # active MPC
    u: np.ndarray  # the GSMPC's first move (OSQP)
    plan_active: np.ndarray  # some planned input at the bound (the QP's bound constraints active)
    u_active: np.ndarray  # the first move at the bound
    iters: np.ndarray
    lat_ns: np.ndarray  # Controller.step, timed on the closed loop
    peak_theta_deg: float


def config_of(settings: MPCSettings) -> ControllerConfig:
    return ControllerConfig(mpc=settings, governor=None)


def closed_loop(settings: MPCSettings, duration: float, solver: str = "osqp") -> Recorded:
    """MuJoCo closed loop with the GSMPC on the square-wave reference; run twice, the second timed."""
    s = settings.with_(solver=solver)
    ctrl = Controller(config_of(s))
    plant = MujocoPlant()
    n_hold = round(s.Ts / plant.dt)
    n = round(duration / s.Ts)
    hold_run = [(n_hold, 0.0, 0.0)]  # no disturbance: one run per control period
    amp = square_amplitude(s.Ts)
    u_max = s.u_max
    out = None
    for rep in range(2):  # rep 0: warm-up; rep 1: timed
        plant.reset(np.zeros(4))
        ctrl.reset()
        X_, xd_, up_, u_ = np.zeros((n, 4)), np.zeros(n), np.zeros(n), np.zeros(n)
        idx_, pa_, it_, lat = np.zeros(n, int), np.zeros(n, bool), np.zeros(n, int), np.zeros(n, np.int64)
        for k in range(n):
            X = plant.state
            xd = x_ref(k * s.Ts, amp)
            up = ctrl.u_prev
            t0 = ns()
            d = ctrl.step(X, xd)
            lat[k] = ns() - t0
            plant.hold(d.u, hold_run)
            X_[k], xd_[k], up_[k], idx_[k], u_[k] = X, xd, up, d.index, d.u
            pa_[k] = np.max(np.abs(d.result.plan)) >= u_max - 1e-6
            it_[k] = d.result.iterations
        if out is not None and not np.array_equal(out[4], u_):
            print(f"warning: the timed closed loop differs from the warm-up one by "
                  f"{np.max(np.abs(out[4] - u_)):.2e} N", file=sys.stderr)
        out = (X_, xd_, up_, idx_, u_, pa_, it_, lat)
    X_, xd_, up_, idx_, u_, pa_, it_, lat = out
    return Recorded(s, X_, xd_, xd_.copy(), up_, idx_, u_, pa_, np.abs(u_) >= u_max - 1e-6, it_, lat,
                    float(np.degrees(np.max(np.abs(X_[:, 2])))))


# -- 2. the methods, replayed on the recorded states -----------------------------------------------------


class Method:
    """A way to solve the recorded MPC problems. ``start()`` resets warm starts (a new pass);
    ``step(k)`` returns (u0, ns): the first move and the timed part's duration."""

    name = ""
    expensive = False  # fewer passes

    def __init__(self, rec: Recorded):
        self.rec = rec

    def start(self) -> None:
        pass

    def step(self, k: int):
        raise NotImplementedError


class GsmpcStep(Method):
    """Controller.step (governor + schedule + vectors + solve + bookkeeping), fresh per pass."""

    def __init__(self, rec, solver="osqp"):
        super().__init__(rec)
        self.name = f"GSMPC step ({solver})"
        self.ctrl = Controller(config_of(rec.settings.with_(solver=solver)))

    def start(self):
        self.ctrl.reset()

    def step(self, k):
        X, xd = self.rec.X[k], self.rec.x_d[k]
        t0 = ns()
        d = self.ctrl.step(X, xd)
        t1 = ns()
        return d.u, t1 - t0


def _bank(rec):
    """A fresh controller bank of the recorded settings, and the step's QP vectors per step."""
    ctrl = Controller(config_of(rec.settings))
    bank = ctrl.schedule.controllers
    vecs = [bank[i].qp_vectors(rec.X[k], rec.x_t[k], rec.u_prev[k]) for k, i in enumerate(rec.idx)]
    return ctrl, bank, vecs


def _first_move(mpc, w, v, u_max):
    return float(np.clip(mpc.Uw[0] @ w + mpc.Uv[0] @ v, -u_max, u_max))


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
        if self.prev is not None and self.prev is not mpc and self.prev.last_solution is not None:
            mpc.warm_start(*self.prev.last_solution)
        self.prev = mpc
        q, l, u, w = self.vecs[k]
        ext = mpc.qp._ext
        t0 = ns()
        ext.update_data_vec(q=q, l=l, u=u)
        t1 = ns()
        ext.solve()
        t2 = ns()
        sol, info = ext.solution, ext.info
        mpc.last_solution = (np.array(sol.x), np.array(sol.y))
        self.upd_ns.append(t1 - t0)
        self.inner_s.append(info.solve_time)
        self.iters.append(info.iter)
        return _first_move(mpc, w, sol.x, mpc.settings.u_max), t2 - t1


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
        solver = osqp.OSQP()
        solver.setup(P=self.P[i], q=q, A=self.A[i], l=l, u=u, **self.kw)
        res = solver.solve(raise_error=False)
        t1 = ns()
        mpc = self.bank[i]
        return _first_move(mpc, w, res.x, mpc.settings.u_max), t1 - t0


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
        return _first_move(mpc, w, v.value, mpc.settings.u_max), t1 - t0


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
        opts = getattr(casadi, "GlobalOptions", None)
        if hasattr(opts, "setNumpyMode"):  # casadi >= 3.8 warns about do-mpc's numpy calls
            opts.setNumpyMode(-1)  # -1: the legacy behaviour do-mpc 5.1 expects, silently
        self.mpcs = {i: self._build(self.bank[i].model, s) for i in sorted(set(rec.idx.tolist()))}

    def _build(self, mdl, s):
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
        self.cur["x_t"] = float(self.rec.x_t[k])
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

    def __init__(self, rec):
        super().__init__(rec)
        self.ctrl, self.bank, self.vecs = _bank(rec)
        s = rec.settings
        self.settings = {"primal_tol": min(1e-6, s.eps_abs * 100), "iter_limit": int(s.max_iter)}

    def start(self):
        self.models = {}
        for i in sorted(set(self.rec.idx.tolist())):
            m = self.bank[i]
            q, l, u, _ = self.vecs[int(np.flatnonzero(self.rec.idx == i)[0])]
            sense = np.zeros(len(l), dtype=np.int32)
            sense[l == u] = 5
            d = daqp.Model()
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
        return _first_move(mpc, w, x, mpc.settings.u_max), t1 - t0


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
        self.sense = [np.where(m._lo == m._hi, 5, 0).astype(np.int32) for m in self.bank]
        self.kw = {"primal_tol": min(1e-6, s.eps_abs * 100), "iter_limit": int(s.max_iter)}

    def step(self, k):
        i = self.rec.idx[k]
        q, l, u, w = self.vecs[k]
        t0 = ns()
        x, _, flag, _ = daqp.solve(self.H[i], q, self.A[i], u, l, self.sense[i], **self.kw)
        t1 = ns()
        mpc = self.bank[i]
        return _first_move(mpc, w, x, mpc.settings.u_max), t1 - t0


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
        st.update(agreement(answers[m.name], rec.u, active))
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
    if daqp is not None:
        methods += [GsmpcStep(rec, "daqp"), DaqpModel(rec), DaqpSolve(rec)]
    else:
        for name in ("GSMPC step (daqp)", DaqpModel.name, DaqpSolve.name):
            missing[name] = NOT_INSTALLED
    if heavy:
        if cp is not None:
            for solver in ("OSQP", "CLARABEL"):
                if solver in cp.installed_solvers():
                    methods.append(Cvxpy(rec, solver))
                else:
                    missing[f"cvxpy + {solver}"] = NOT_INSTALLED
        else:
            missing["cvxpy + OSQP"] = missing["cvxpy + CLARABEL"] = NOT_INSTALLED
        if do_mpc is not None:
            methods.append(DoMpc(rec))
        else:
            missing[DoMpc.name] = NOT_INSTALLED
    return methods, missing


# -- where the time of a step goes ----------------------------------------------------------------------


def step_breakdown(rec: Recorded, passes: int) -> dict | None:
    """The OSQP step cut into its parts, timed separately on the recorded sequence. It re-does what
    Controller.step / GainSchedule.step / LinearMPC.solve / OsqpQP.solve do, through their
    attributes; if those move, it returns None."""
    try:
        from gsmpc.controller import Decision
        from gsmpc.mpc import MPCResult

        ctrl = Controller(config_of(rec.settings))
        sched = ctrl.schedule
        parts = {k: [] for k in ("governor", "schedule", "qp vectors (one mat-vec)", "QP update + solve",
                                 "u0 + MPCResult + Decision")}
        for _ in range(passes):
            ctrl.reset()
            for k in range(len(rec.u)):
                X, xd = rec.X[k], rec.x_d[k]
                t0 = ns()
                xt = governed_target(X[0], xd, ctrl.config.governor)
                t1 = ns()
                i = sched.select(X[2])
                if sched.active is not None and i != sched.active:
                    sched._hand_over(sched.controllers[sched.active], sched.controllers[i])
                sched.active = i
                t2 = ns()
                mpc = sched.controllers[i]
                w = np.array((X[0] - xt, X[1], X[2], X[3], ctrl.u_prev, xt, 1.0))
                r = mpc._M @ w
                nq, nc = mpc._nq, mpc._nc
                t3 = ns()
                v, y, ok, status, iters = mpc.qp.solve(r[:nq], r[nq:nq + nc], r[nq + nc:])
                t4 = ns()
                u = min(mpc.settings.u_max, max(-mpc.settings.u_max, float(mpc._Uw0 @ w) + float(v[0])))
                mpc.last_solution = (v, y)
                res = MPCResult(u, status, 0.0, iters, False)
                ctrl.u_prev = res.u
                Decision(res.u, i, ctrl._points[i], xt, res)
                t5 = ns()
                for name, a, b in zip(parts, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5)):
                    parts[name].append(b - a)
        out = {name: float(np.median(v) / 1e3) for name, v in parts.items()}
        out["sum of medians"] = float(sum(out.values()))
        # the loop runs without governor; what the shipped one (3 m lead) would add to a step
        from gsmpc.controller import GOVERNOR_LEAD

        g = []
        for k in range(len(rec.u)):
            X, xd = rec.X[k], rec.x_d[k] + 20.0
            t0 = ns()
            governed_target(X[0], xd, GOVERNOR_LEAD)
            g.append(ns() - t0)
        out["(shipped governor, not in the sum)"] = float(np.median(g) / 1e3)
        return out
    except Exception as exc:  # private attributes moved: the breakdown is informative only
        print(f"note: step breakdown unavailable ({type(exc).__name__}: {exc})", file=sys.stderr)
        return None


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
    return _pstats_text(pr, top)


def profile_closed_loop(top: int = 25) -> str:
    """cProfile of one throughput case (run_case, logs off, shipped controller), after a warm-up."""
    from gsmpc.scenarios import get_scenario
    from gsmpc.sim import run_case

    sc = get_scenario(THROUGHPUT_SCENARIO)
    plant, ctrl = MujocoPlant(), Controller(ControllerConfig())
    run_case(sc, THROUGHPUT_CASE, plant, ctrl, THROUGHPUT_DURATION)
    pr = cProfile.Profile()
    pr.enable()
    run_case(sc, THROUGHPUT_CASE, plant, ctrl, THROUGHPUT_DURATION)
    pr.disable()
    return _pstats_text(pr, top)


def _pstats_text(pr, top) -> str:
    buf = io.StringIO()
    st = pstats.Stats(pr, stream=buf)
    st.sort_stats("tottime").print_stats(top)
    text = buf.getvalue()
    # keep it free of this machine's paths: show files relative to the package roots
    out = []
    for line in text.splitlines():
        for root in sorted({str(REPO)} | {str(Path(p)) for p in sys.path if p}, key=len, reverse=True):
            line = line.replace(root + os.sep, "")
        out.append(line)
    return "\n".join(out)


# -- 3. throughput ----------------------------------------------------------------------------------------

THROUGHPUT_SCENARIO, THROUGHPUT_CASE, THROUGHPUT_DURATION = "pulse_xd20", "D", 30.0


class PhysicsFloor:
    """Pure MuJoCo on the same physics steps as the throughput case: a Python loop of mj_step with
    the ctrl and xfrc writes (the floor), and mj_step(m, d, nstep=N) (the C-loop floor). Sampled
    between the closed-loop runs (``sample()``), pooled over both backends, so that one slow spell
    of the machine does not decide a ratio."""

    def __init__(self, u_trace, n_hold, fm, fM):
        import mujoco

        self.plant = MujocoPlant()
        self.N = len(fm)
        self.u = np.repeat(np.asarray(u_trace, dtype=float), n_hold)[: self.N].tolist()
        self.fm, self.fM = (-np.asarray(fm)).tolist(), (-np.asarray(fM)).tolist()
        self.step = mujoco.mj_step
        self.py, self.c = [], []

    def sample(self) -> None:
        plant, step, N = self.plant, self.step, self.N
        m, d = plant.model, plant.data
        act, pole, cart = plant._act, plant._pole, plant._cart
        ctrl, xf, u, fm, fM = d.ctrl, d.xfrc_applied, self.u, self.fm, self.fM
        plant.reset(np.zeros(4))
        t0 = ns()
        for k in range(N):
            ctrl[act] = u[k]
            xf[pole, 0] = fm[k]
            xf[cart, 0] = fM[k]
            step(m, d)
        self.py.append((ns() - t0) / 1e9)
        plant.reset(np.zeros(4))
        t0 = ns()
        step(m, d, N)
        self.c.append((ns() - t0) / 1e9)

    def figures(self) -> dict:
        py, c = float(np.median(self.py)), float(np.median(self.c))
        return {"steps": self.N, "samples": len(self.py), "python_loop_s": py, "c_loop_s": c,
                "python_loop_us_per_step": py * 1e6 / self.N, "c_loop_us_per_step": c * 1e6 / self.N,
                "python_loop_runs_s": list(self.py), "c_loop_runs_s": list(self.c)}


def make_floor() -> PhysicsFloor:
    """The floor's physics steps: the throughput case's disturbances and a recorded input sequence."""
    from gsmpc.scenarios import get_scenario
    from gsmpc.sim import run_case

    sc = get_scenario(THROUGHPUT_SCENARIO)
    config = ControllerConfig()
    plant = MujocoPlant()
    res = run_case(sc, THROUGHPUT_CASE, plant, Controller(config), THROUGHPUT_DURATION)
    f_m, f_M = sc.disturbances(THROUGHPUT_CASE, None, THROUGHPUT_DURATION)
    n_hold = round(config.mpc.Ts / plant.dt)
    t_phys = np.arange(round(THROUGHPUT_DURATION / config.mpc.Ts) * n_hold) * plant.dt
    return PhysicsFloor(res.trace["u"], n_hold, f_m(t_phys), f_M(t_phys))


def throughput(solver: str, repeats: int, logs_repeats: int, floor: PhysicsFloor) -> dict:
    """One case with the shipped controller on ``solver``, logs off (``repeats`` runs after a
    warm-up, a floor sample after each) and logs on. Ratios are set by ``throughput_ratios``."""
    from gsmpc.scenarios import get_scenario
    from gsmpc.sim import run_case

    sc = get_scenario(THROUGHPUT_SCENARIO)
    config = ControllerConfig(mpc=MPCSettings(solver=solver))  # the shipped controller
    duration = THROUGHPUT_DURATION
    t0 = ns()
    plant, ctrl = MujocoPlant(), Controller(config)
    build_s = (ns() - t0) / 1e9
    off = []
    res = None
    for r in range(repeats + 1):  # the first is a warm-up
        t0 = ns()
        res = run_case(sc, THROUGHPUT_CASE, plant, ctrl, duration)
        off.append((ns() - t0) / 1e9)
        if r:
            floor.sample()
    off = off[1:]
    out = {"scenario": sc.name, "case": THROUGHPUT_CASE, "duration_s": duration, "solver": solver,
           "build_s": build_s, "logs_off_s": float(np.median(off)), "logs_off_runs_s": off,
           "passed": res.passed, "step_median_us": float(np.median(res.trace["solve_time"]) * 1e6)}
    out["rtf_logs_off"] = duration / out["logs_off_s"]
    out.update(_logs_on(sc, plant, ctrl, config, duration, logs_repeats))
    if "logs_on_s" in out:
        out["rtf_logs_on"] = duration / out["logs_on_s"]
    return out


def throughput_ratios(t: dict, floor: PhysicsFloor) -> None:
    t["physics"] = floor.figures()
    t["ratio_logs_off"] = t["logs_off_s"] / t["physics"]["python_loop_s"]
    t["ratio_logs_off_c"] = t["logs_off_s"] / t["physics"]["c_loop_s"]
    if "logs_on_s" in t:
        t["ratio_logs_on"] = t["logs_on_s"] / t["physics"]["python_loop_s"]


def _logs_on(sc, plant, ctrl, config, duration, repeats) -> dict:
    """The case with the study's logs: MCAP recorder (and the EventLog) during the loop, the CSV
    after it, the scenario's Rerun recording fed by replay, as run_unit / finish_scenario do."""
    try:
        from gsmpc.mcap_log import McapRecorder
        from gsmpc.rerun_log import RerunRecorder
        from gsmpc.sim import EventLog, case_info, replay, run_case, write_csv
    except ImportError as exc:
        return {"logs_on": f"{NOT_INSTALLED} ({exc.name})"}
    tot, loop, csv_t, rrd = [], [], [], []
    for _ in range(repeats + 1):  # the first pays the one-time start of the Rerun SDK in this process
        with tempfile.TemporaryDirectory(prefix="gsmpc-bench-") as tmp:
            out_dir = Path(tmp) / sc.name
            t0 = ns()
            events = EventLog()
            mc = McapRecorder(out_dir)
            info = case_info(sc, THROUGHPUT_CASE, "mujoco", config, None, duration)
            try:
                res = run_case(sc, THROUGHPUT_CASE, plant, ctrl, duration, None, [events, mc], info)
            finally:
                mc.close()
            res.events = events.events
            t1 = ns()
            write_csv(out_dir / f"{THROUGHPUT_CASE}.csv", res.trace)
            t2 = ns()
            rec = RerunRecorder(out_dir / f"{sc.name}.rrd", sc.name)
            try:
                replay(rec, res, info)
            finally:
                rec.close()
            t3 = ns()
        tot.append((t3 - t0) / 1e9)
        loop.append((t1 - t0) / 1e9)
        csv_t.append((t2 - t1) / 1e9)
        rrd.append((t3 - t2) / 1e9)
    first = {"logs_on_first_s": tot[0], "logs_on_first_rerun_s": rrd[0]}
    tot, loop, csv_t, rrd = tot[1:], loop[1:], csv_t[1:], rrd[1:]
    return {"logs_on_s": float(np.median(tot)), "logs_on_loop_with_mcap_s": float(np.median(loop)),
            "logs_on_csv_s": float(np.median(csv_t)), "logs_on_rerun_s": float(np.median(rrd)), **first}


# -- 4. the whole paper --------------------------------------------------------------------------------------


def _physics_worker(n_steps: int) -> float:
    """In a worker process: n_steps pure mj_step calls (Python loop with the writes) [s]."""
    import mujoco

    plant = MujocoPlant()
    m, d = plant.model, plant.data
    act, pole, cart = plant._act, plant._pole, plant._cart
    ctrl, xf = d.ctrl, d.xfrc_applied
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for k in range(n_steps):
        if k % 30000 == 0:
            plant.reset(np.zeros(4))
        ctrl[act] = 0.0
        xf[pole, 0] = 0.0
        xf[cart, 0] = 0.0
        step(m, d)
    return time.perf_counter() - t0


def paper(duration: float | None, physics_py_s_per_case: float, jobs: int = 2, measure_procs: bool = True) -> dict:
    """The 24 cases as the user runs them, logs off and on, in a subprocess each; and 24 cases'
    physics steps run for real in ``jobs`` worker processes (informative)."""
    from gsmpc.scenarios import CASES, SCENARIOS

    n_cases = len(SCENARIOS) * len(CASES)
    dur = duration or 30.0
    out = {"cases": n_cases, "duration_s": dur, "jobs": jobs}
    # overheads the physics floor does not have: interpreter + imports, and building a controller
    starts = []
    for _ in range(3 if measure_procs else 2):  # the first one warms the file cache
        t0 = ns()
        subprocess.run([sys.executable, "-c", "import gsmpc.sim"], check=True, cwd=REPO)
        starts.append((ns() - t0) / 1e9)
    out["startup_import_s"] = float(np.median(starts[1:]))
    builds = []
    for _ in range(3):
        t0 = ns()
        Controller(ControllerConfig())
        MujocoPlant()
        builds.append((ns() - t0) / 1e9)
    out["controller_plant_build_s"] = float(np.median(builds))
    base = [sys.executable, "-m", "gsmpc.sim", "--scenario", "all", "--jobs", str(jobs), "--quiet", "--no-figure"]
    if duration is not None:
        base += ["--duration", f"{duration:g}"]
    for label, extra in (("logs_off", ["--no-mcap", "--no-rerun"]), ("logs_on", [])):
        with tempfile.TemporaryDirectory(prefix="gsmpc-bench-paper-") as tmp:
            cmd = base + extra + ["--out", tmp]
            t0 = ns()
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
            wall = (ns() - t0) / 1e9
        passed = None
        for line in p.stdout.splitlines():
            if "cases pass" in line:
                passed = line.split(" cases pass")[0].strip()
        out[label] = {"wall_s": wall, "returncode": p.returncode, "passed": passed,
                      "command": "python -m gsmpc.sim " + " ".join(cmd[3:-2])}
        if p.returncode != 0:
            out[label]["stderr_tail"] = p.stderr[-2000:]
    # the floor: 24 x (30000 pure mj_step calls) / 2 cores, from this run's single-core loop
    out["physics_two_cores_s"] = n_cases * physics_py_s_per_case * (dur / THROUGHPUT_DURATION) / jobs
    out["ratio_logs_off"] = out["logs_off"]["wall_s"] / out["physics_two_cores_s"]
    out["ratio_logs_on"] = out["logs_on"]["wall_s"] / out["physics_two_cores_s"]
    if not measure_procs:
        return out
    # informative: the same physics really run in `jobs` spawned processes
    import concurrent.futures as cf
    import multiprocessing as mp

    n_steps = round(dur / 0.001)
    per_worker = [n_steps * (n_cases // jobs + (1 if w < n_cases % jobs else 0)) for w in range(jobs)]
    t0 = ns()
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        inner = list(pool.map(_physics_worker, per_worker))
    out["physics_measured_two_procs"] = {"wall_with_startup_s": (ns() - t0) / 1e9, "slowest_worker_s": max(inner)}
    return out


# -- the run ---------------------------------------------------------------------------------------------------


@dataclass
class Plan:
    quick: bool
    duration: float  # closed-loop seconds for latency / replay
    passes: int
    expensive_passes: int
    warmup: int
    throughput_repeats: int
    logs_repeats: int
    paper_duration: float | None
    heavy_all_p: bool  # cvxpy / do-mpc at every p (else only p = 40)


CONFIGS = (("p=20", MPCSettings(Ts=0.05, horizon=20)), ("p=40", MPCSettings(Ts=0.05, horizon=40)),
           ("p=80", MPCSettings(Ts=0.05, horizon=80)), ("default p=50 Ts=0.02", MPCSettings()))
MAIN = "p=40"


_T0 = time.perf_counter()


def _stage(text: str) -> None:
    print(f"[bench {time.perf_counter() - _T0:5.0f} s] {text}", file=sys.stderr, flush=True)


def run(plan: Plan, skip_paper: bool, profile: bool) -> dict:
    doc = {"machine": machine(), "plan": plan.__dict__.copy(), "tolerance_u_N": TOL_U, "latency": {},
           "methods": {}, "breakdown": {}}
    recs = {}
    for label, s in CONFIGS:
        _stage(f"closed loop {label}")
        rec = closed_loop(s, plan.duration)
        recs[label] = rec
        entry = {"Ts": s.Ts, "horizon": s.horizon, "steps": len(rec.u),
                 "bound_active_frac": float(rec.plan_active.mean()),
                 "first_move_at_bound_frac": float(rec.u_active.mean()),
                 "models_used": sorted(set(rec.idx.tolist())), "peak_theta_deg": rec.peak_theta_deg,
                 "iterations_median": float(np.median(rec.iters)), "iterations_max": int(rec.iters.max()),
                 "osqp": stats(rec.lat_ns),
                 "osqp_bound_active": stats(rec.lat_ns[rec.plan_active]),
                 "osqp_bound_inactive": stats(rec.lat_ns[~rec.plan_active])}
        if daqp is not None:
            rd = closed_loop(s, plan.duration, solver="daqp")
            entry["daqp"] = stats(rd.lat_ns)
            entry["daqp_closed_loop_max_du_vs_osqp"] = float(np.max(np.abs(rd.u - rec.u)))
        else:
            entry["daqp"] = NOT_INSTALLED
        doc["latency"][label] = entry
    for label, _ in CONFIGS:
        rec = recs[label]
        heavy = plan.heavy_all_p or label == MAIN
        _stage(f"methods {label} ({'all' if heavy else 'cheap'})")
        methods, missing = method_list(rec, heavy)
        res = replay(rec, methods, plan.passes, plan.expensive_passes, plan.warmup)
        res.update({k: v for k, v in missing.items()})
        doc["methods"][label] = res
        if label in (MAIN, "default p=50 Ts=0.02"):
            doc["breakdown"][label] = step_breakdown(rec, max(1, plan.passes // 2))
    if profile:
        doc["profile"] = profile_step(recs[MAIN], max(1, plan.passes // 2))
        doc["profile_closed_loop"] = profile_closed_loop()
    _stage("throughput")
    floor = make_floor()
    floor.sample()  # warm-up, not kept
    floor.py.clear()
    floor.c.clear()
    doc["throughput"] = {"osqp": throughput("osqp", plan.throughput_repeats, plan.logs_repeats, floor)}
    doc["throughput"]["daqp"] = (throughput("daqp", plan.throughput_repeats, plan.logs_repeats, floor)
                                 if daqp is not None else NOT_INSTALLED)
    for t in doc["throughput"].values():
        if isinstance(t, dict):
            throughput_ratios(t, floor)
    if not skip_paper:
        _stage("the whole paper (2 subprocess runs)")
        doc["paper"] = paper(plan.paper_duration, doc["throughput"]["osqp"]["physics"]["python_loop_s"],
                             measure_procs=not plan.quick)
    doc["machine"]["loadavg_end"] = _loadavg()
    doc["goals"] = goals(doc)
    return doc


# -- goals -------------------------------------------------------------------------------------------------------


def _med(doc, label, name):
    r = doc["methods"].get(label, {}).get(name)
    return r["median_us"] if isinstance(r, dict) and "median_us" in r else None


def goals(doc) -> list[dict]:
    g = []

    def add(goal, value, limit, ok, detail=""):
        g.append({"goal": goal, "value": value, "limit": limit,
                  "status": "n/a" if ok is None else ("PASS" if ok else "MISS"), "detail": detail})

    for label, _ in CONFIGS:
        step, bare = _med(doc, label, "GSMPC step (osqp)"), _med(doc, label, OsqpBare.name)
        r = step / bare if step and bare else None
        add(f"OSQP step <= 1.5x bare OSQP solve() [{label}]", r, 1.5, None if r is None else r <= 1.5,
            f"step {step:.1f} us, bare {bare:.1f} us" if r else "")
    step = _med(doc, MAIN, "GSMPC step (osqp)")
    cvx = [(n, _med(doc, MAIN, n)) for n in ("cvxpy + OSQP", "cvxpy + CLARABEL")]
    cvx = [(n, v) for n, v in cvx if v]
    if cvx and step:
        n, v = min(cvx, key=lambda t: t[1])
        add(f"p=40: >= 30x faster than cvxpy (the faster: {n})", v / step, 30, v / step >= 30,
            f"{n} {v:.0f} us vs step {step:.1f} us")
    else:
        add("p=40: >= 30x faster than cvxpy", None, 30, None, NOT_INSTALLED)
    dm = _med(doc, MAIN, DoMpc.name)
    add("p=40: >= 90x faster than do-mpc", dm / step if dm and step else None, 90,
        (dm / step >= 90) if dm and step else None,
        f"do-mpc {dm:.0f} us vs step {step:.1f} us" if dm else NOT_INSTALLED)
    for label, _ in CONFIGS:
        dstep = _med(doc, label, "GSMPC step (daqp)")
        floors = [(n, _med(doc, label, n)) for n in (DaqpModel.name, DaqpSolve.name)]
        floors = [(n, v) for n, v in floors if v]
        if dstep and floors:
            n, v = min(floors, key=lambda t: t[1])
            du = doc["methods"][label]["GSMPC step (daqp)"]["max_du"]
            r = dstep / v
            add(f"DAQP step <= 2x DAQP floor, |du| <= 1e-4 vs OSQP [{label}]", r, 2.0, r <= 2.0 and du <= TOL_U,
                f"step {dstep:.1f} us, floor ({n}) {v:.1f} us, max|du| {du:.1e} N")
        else:
            add(f"DAQP step <= 2x DAQP floor [{label}]", None, 2.0, None, NOT_INSTALLED)
    for solver in ("osqp", "daqp"):
        t = doc["throughput"].get(solver)
        if not isinstance(t, dict):
            add(f"closed loop ({solver}) logs off <= 1.3x pure physics", None, 1.3, None, NOT_INSTALLED)
            continue
        add(f"closed loop ({solver}) logs off <= 1.3x pure physics", t["ratio_logs_off"], 1.3,
            t["ratio_logs_off"] <= 1.3, f"{t['logs_off_s']:.3f} s vs {t['physics']['python_loop_s']:.3f} s")
        r = t.get("ratio_logs_on")
        add(f"closed loop ({solver}) logs on <= 2x pure physics", r, 2.0, None if r is None else r <= 2.0,
            f"{t['logs_on_s']:.3f} s vs {t['physics']['python_loop_s']:.3f} s" if r else t.get("logs_on", ""))
    p = doc.get("paper")
    if p:
        ok = p["logs_off"]["returncode"] == 0
        add("whole paper (logs off) <= 1.2x pure physics on two cores", p["ratio_logs_off"], 1.2,
            ok and p["ratio_logs_off"] <= 1.2,
            f"{p['logs_off']['wall_s']:.2f} s vs {p['physics_two_cores_s']:.2f} s" + ("" if ok else " (run failed)"))
    else:
        add("whole paper (logs off) <= 1.2x pure physics on two cores", None, 1.2, None, "skipped")
    return g


# -- report -------------------------------------------------------------------------------------------------------


def fmt_table(head, rows) -> str:
    rows = [[str(c) for c in r] for r in rows]
    w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.rjust(x) if i else c.ljust(x) for i, (c, x) in enumerate(zip(cells, w)))  # noqa
    return "\n".join([line(head), line(["-" * x for x in w])] + [line(r) for r in rows])


def _f(v, d=1):
    return "-" if v is None else f"{v:.{d}f}"


def report(doc) -> str:
    m = doc["machine"]
    out = [f"gsmpc benchmark  {m['date']}",
           f"machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), {m['platform']}, "
           f"Python {m['python']}",
           f"load average: start {m['loadavg_start']}, end {m.get('loadavg_end')}; BLAS threads env: "
           + ", ".join(f"{k}={v}" for k, v in m["blas_threads_env"].items()),
           "versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()),
           f"mode: {'quick' if doc['plan']['quick'] else 'full'}; closed loops of {doc['plan']['duration']:g} s; "
           f"{doc['plan']['passes']} passes per cheap method, {doc['plan']['expensive_passes']} for cvxpy/do-mpc", ""]

    out.append("1. Controller.step latency on the MuJoCo closed loop [us] (square-wave reference, no governor)")
    rows = []
    for label, e in doc["latency"].items():
        o = e["osqp"]
        dq = e["daqp"] if isinstance(e["daqp"], dict) else None
        rows.append([label, f"{e['Ts']:g}", e["steps"], f"{100 * e['bound_active_frac']:.1f}%",
                     f"{100 * e['first_move_at_bound_frac']:.1f}%", _f(o["median_us"]), _f(o["p90_us"]),
                     _f(o["p99_us"]), _f(e["osqp_bound_active"].get("median_us")),
                     _f(e["osqp_bound_inactive"].get("median_us")),
                     f"{e['iterations_median']:.0f}/{e['iterations_max']}",
                     _f(dq["median_us"]) if dq else e["daqp"], _f(dq["p90_us"]) if dq else "-",
                     _f(dq["p99_us"]) if dq else "-", f"{e['peak_theta_deg']:.0f}"])
    out.append(fmt_table(["config", "Ts", "steps", "bound act", "u0 at bound", "OSQP med", "p90", "p99",
                          "med act", "med inact", "iter med/max", "DAQP med", "p90", "p99", "peak|θ|°"], rows))
    out.append("   bound act: some planned input at ±u_max (the QP's bound constraints active); u0 at bound: the "
               "applied input.\n")

    out.append("2. The same MPC problems replayed on the recorded states: median / p90 [us], and first move vs "
               "the GSMPC (OSQP) closed loop")
    for label, res in doc["methods"].items():
        base = _med(doc, label, "GSMPC step (osqp)")
        rows = []
        for name, r in res.items():
            if not isinstance(r, dict):
                rows.append([name, r, "", "", "", "", "", ""])
                continue
            extra = ""
            if "inside_osqp_us_median" in r:
                extra = (f"update {r['update_us_median']:.1f} us, inside OSQP {r['inside_osqp_us_median']:.1f} us, "
                         f"{r['iterations_median']:.0f} it")
            rows.append([name, _f(r["median_us"]), _f(r["p90_us"]), _f(r["p99_us"]), r["n"],
                         f"{r['median_us'] / base:.2f}x" if base else "-",
                         f"{r['max_du']:.1e}" + ("" if r["n_over_tol"] == 0 else
                                                 f" ({r['n_over_tol']} > 1e-4, worst k={r['worst_step']}"
                                                 f"{', bound active' if r['worst_step_bound_active'] else ''})"),
                         extra])
        out.append(f"  {label}")
        out.append(fmt_table(["method", "median", "p90", "p99", "n", "vs step", "max|Δu| [N]", "note"], rows))
        out.append("")
    for label, b in doc["breakdown"].items():
        if b:
            out.append(f"  where the OSQP step's time goes, {label} (medians of each part) [us]: " +
                       ", ".join(f"{k} {v:.1f}" for k, v in b.items()))
    out.append("")

    out.append(f"3. Throughput: {THROUGHPUT_SCENARIO} case {THROUGHPUT_CASE}, {THROUGHPUT_DURATION:g} s, shipped "
               "controller (Ts 0.02, p 50, governor 3 m), MuJoCo RK4 1 ms")
    rows = []
    for solver, t in doc["throughput"].items():
        if not isinstance(t, dict):
            rows.append([solver, t] + [""] * 7)
            continue
        ph = t["physics"]
        rows.append([solver, f"{t['logs_off_s']:.3f}", f"{t['rtf_logs_off']:.0f}",
                     f"{t['logs_on_s']:.3f}" if "logs_on_s" in t else t.get("logs_on", "-"),
                     f"{t['rtf_logs_on']:.0f}" if "rtf_logs_on" in t else "-",
                     f"{ph['python_loop_s']:.3f} ({ph['python_loop_us_per_step']:.2f} us/step)",
                     f"{ph['c_loop_s']:.3f} ({ph['c_loop_us_per_step']:.2f} us/step)",
                     f"{t['ratio_logs_off']:.2f} / {t['ratio_logs_off_c']:.2f}",
                     f"{t['ratio_logs_on']:.2f}" if "ratio_logs_on" in t else "-"])
    out.append(fmt_table(["backend", "logs off [s]", "RTF", "logs on [s]", "RTF", "physics Python loop [s]",
                          "physics C loop [s]", "off / py / C", "on / py"], rows))
    ph = doc["throughput"]["osqp"]["physics"]
    out.append(f"   physics floors: medians of {ph['samples']} samples taken between the closed-loop runs of both "
               f"backends (Python loop runs: {', '.join(f'{x:.3f}' for x in ph['python_loop_runs_s'])} s)")
    t = doc["throughput"]["osqp"]
    if "logs_on_s" in t:
        out.append(f"   logs on (osqp) = loop with MCAP {t['logs_on_loop_with_mcap_s']:.3f} s + CSV "
                   f"{t['logs_on_csv_s']:.3f} s + Rerun recorder/replay/close {t['logs_on_rerun_s']:.3f} s (medians "
                   f"after a first run of {t['logs_on_first_s']:.3f} s, whose Rerun part "
                   f"{t['logs_on_first_rerun_s']:.3f} s "
                   f"includes the SDK's one-time start); controller + plant build {t['build_s'] * 1e3:.0f} ms (not in "
                   "the loop time)")
    out.append("")

    p = doc.get("paper")
    if p:
        out.append(f"4. The whole paper: {p['cases']} cases x {p['duration_s']:g} s, --jobs {p['jobs']}")
        rows = [[lbl, f"{p[lbl]['wall_s']:.2f}", f"{p['ratio_' + lbl]:.2f}", p[lbl]["passed"] or "-",
                 p[lbl]["returncode"]] for lbl in ("logs_off", "logs_on")]
        out.append(fmt_table(["run", "wall [s]", "/ physics 2 cores", "cases passed", "rc"], rows))
        pm = p.get("physics_measured_two_procs")
        out.append(f"   pure physics on two cores (24 x {round(p['duration_s'] / 0.001)} Python-loop mj_step / 2, "
                   f"from section 3): {p['physics_two_cores_s']:.2f} s" +
                   (f"; measured in 2 spawned processes: slowest worker {pm['slowest_worker_s']:.2f} s, "
                    f"{pm['wall_with_startup_s']:.2f} s with start-up" if pm else ""))
        out.append(f"   overheads: python -c 'import gsmpc.sim' {p['startup_import_s']:.2f} s; Controller() + "
                   f"MujocoPlant() {1e3 * p['controller_plant_build_s']:.0f} ms per case")
        out.append(f"   command: {p['logs_off']['command']}  (logs on: without --no-mcap --no-rerun)")
        out.append("")

    out.append("Goals (ratios from this run)")
    rows = [[x["status"], x["goal"], _f(x["value"], 2), x["limit"], x["detail"]] for x in doc["goals"]]
    out.append(fmt_table(["", "goal", "value", "limit", "detail"], rows))
    if doc.get("profile"):
        out += ["", f"cProfile of Controller.step (OSQP), {MAIN}:", doc["profile"]]
        out += ["", f"cProfile of run_case({THROUGHPUT_SCENARIO} {THROUGHPUT_CASE}, shipped controller, logs off):",
                doc["profile_closed_loop"]]
    return "\n".join(out)


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python tools/bench.py", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short smoke run (< 1 min)")
    ap.add_argument("--skip-paper", action="store_true", help="do not run the 24-case study twice")
    ap.add_argument("--profile", action="store_true", help="cProfile the OSQP step at p = 40 and print it")
    ap.add_argument("--out", type=Path, default=Path("docs") / "bench_results.json",
                    help="JSON of all figures (default: docs/bench_results.json)")
    a = ap.parse_args(argv)
    load_optional()
    if osqp is None:  # a runtime dependency of gsmpc; without it nothing here runs
        print("osqp is not installed", file=sys.stderr)
        return 1
    if a.quick:
        plan = Plan(True, 9.0, 2, 1, 10, 1, 1, 2.0, False)
    else:
        plan = Plan(False, 30.0, 5, 1, 20, 3, 3, None, True)
    t0 = time.perf_counter()
    doc = run(plan, a.skip_paper, a.profile)
    doc["bench_wall_s"] = time.perf_counter() - t0
    print(report(doc))
    print(f"\nbench wall time {doc['bench_wall_s']:.0f} s")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(_jsonable(doc), indent=2) + "\n")
    print(f"-> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
