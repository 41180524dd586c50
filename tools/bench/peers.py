"""Other MPC tools side by side with this project's MPC steps (``--only peers``; docs/bench.md).

Two problems, each replayed on one recorded state sequence that every participant steps through:

(a) **lmpc's cart–pole** (the problem of DAQP's author's lmpc code-generation benchmark): the
    4-state cart–pole with the input in units of 100 N (its B is 100 x eq. 14's at theta = 0),
    ZOH at Ts = 0.01 s, N = 50, |u| <= 2, a soft |theta| <= 0.3, stage weights 1.44 on (x - r)^2 and
    1 on theta^2, 0.01 on (u_k - u_{k-1})^2 and no weight on u, the terminal cost the DARE of the
    state augmented with u_{k-1}. Its states: that benchmark's run, x0 = [0, 0, 0.2, 0], r = 1 m
    for 250 steps then -0.5 m, on the linear model, driven by the reference QP below.
(b) **this project's MPC**: ``LinearMPC`` on ``gsmpc.model.linearize(0, 0.02)`` with the shipped
    MPCSettings (p = 50, |u| <= 100 N, w_x = w_theta = 1, w_du = 0.01, no terminal cost). Its
    states: the latency section's MuJoCo closed loop (the GSMPC, a 0 <-> 3 m square wave, no
    governor), where that MPC's input bound acts in the transients.

Participants: the problem's QP solved by DAQP alone (``daqp.Model`` update + solve of the data of
the step: the floor), this project's ``LinearMPC.solve`` on DAQP and on OSQP, TinyMPC (``pip install
tinympc``: ADMM on the state-space form, its Python API), lmpc (``pip install lmpc``: LinearMPC.jl
through juliacall, whose generated C is compiled with gcc). Each one's first input is checked
against the reference (problem (a): the DAQP reference QP; (b): ``LinearMPC`` on DAQP): the figures
of a participant that solves another problem (TinyMPC has no soft bound and its own terminal cost;
``LinearMPC`` has no state bound) say so beside them.

The packages are the optional extra ``peers`` (pyproject.toml); a missing or unusable one is
reported with the reason, never an error.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from gsmpc.control.mpc import LinearMPC, MPCSettings
from gsmpc.model.linearize import linearize

from .common import ns, optional, stats

__all__ = ["peers", "LMPC_A", "LMPC_B", "lmpc_problem", "ProblemA", "AGREE_FRACTION"]

#: lmpc's continuous cart–pole (its benchmark's problem definition): eq. 14 linearized at theta = 0
#: with the input scaled by 100 (so |u| <= 2 is |F| <= 200 N). The bench checks that gsmpc.model
#: gives the same matrices.
LMPC_A = np.array([[0, 1, 0, 0], [0, -10, 9.81, 0], [0, 0, 0, 1], [0, -20, 39.24, 0]], dtype=float)
LMPC_B = 100.0 * np.array([0, 1.0, 0, 2.0])
#: Two first inputs agree within this fraction of the input bound
AGREE_FRACTION = 1e-2
#: TinyMPC's ADMM settings: those of lmpc's benchmark for TinyMPC (rho 1, tolerances 1e-4, at most
#: 200 iterations, termination checked every 10), and a tiny weight on the state entries that
#: carry none (the benchmark's regularization "for ADMM convergence")
TINY = {"rho": 1.0, "abs_pri_tol": 1e-4, "abs_dua_tol": 1e-4, "max_iter": 200, "check_termination": 10,
        "q_floor": 1e-4}


def lmpc_problem() -> dict:
    """Problem (a)'s data, built from gsmpc.model (and checked against lmpc's matrices)."""
    m = linearize(0.0, 0.01)
    if not (np.allclose(m.A, LMPC_A, atol=1e-12) and np.allclose(100.0 * m.B[:, 0], LMPC_B, atol=1e-12)):
        raise AssertionError("gsmpc.model's linearization at theta = 0 is not lmpc's cart-pole")
    return {"Ad": m.Ad, "Bd": 100.0 * m.Bu, "Ts": 0.01, "N": 50, "q": (1.44, 1.0), "w_du": 0.01, "u_max": 2.0,
            "theta_max": 0.3, "w_soft": 1e3, "x0": np.array([0.0, 0.0, 0.2, 0.0]), "steps": 500,
            "r": np.where(np.arange(500) < 250, 1.0, -0.5)}


def _dare_aug(Ad, Bd, Q4, w_du):
    """P of the DARE of the state augmented with u_{k-1} (input Δu): the terminal of problem (a)."""
    import scipy.linalg as sla

    Aa = np.block([[Ad, Bd[:, None]], [np.zeros((1, 4)), np.ones((1, 1))]])
    Ba = np.concatenate([Bd, [1.0]])[:, None]
    Qa = np.zeros((5, 5))
    Qa[:4, :4] = Q4
    return sla.solve_discrete_are(Aa, Ba, Qa, np.array([[w_du]]))


class ProblemA:
    """Problem (a) as one dense QP over z = [u_0..u_{N-1}, s_1..s_N] (s the soft bound's slacks):
    min sum_{k=1}^{N-1} 1.44 (x_k - r)^2 + theta_k^2 + 0.01 sum_k (u_k - u_{k-1})^2
        + (xi_N - xi_r)' P (xi_N - xi_r) + w_soft sum s_k^2
    s.t. |u_k| <= 2, |theta_k| <= 0.3 + s_k (k = 1..N), xi = [x, u_{k-1}], xi_r = [r, 0, 0, 0, 0].
    Every datum is affine in w = [x0 (4), r, u_prev]: f = F w, the theta rows' bounds c +- E w."""

    def __init__(self, p: dict, like_linear_mpc: bool = False):
        """``like_linear_mpc``: the variant gsmpc's LinearMPC solves (no soft bound, the stage cost
        also at k = N, the terminal the DARE of the 4 states with R = w_du, MPCSettings' "dare")."""
        Ad, Bd, N = p["Ad"], p["Bd"], p["N"]
        self.p, self.N = p, N
        Q4 = np.diag([p["q"][0], 0.0, p["q"][1], 0.0])
        if like_linear_mpc:
            from gsmpc.control.riccati import dlqr

            P = np.zeros((5, 5))
            P[:4, :4] = dlqr(Ad, Bd, Q4 + 1e-9 * np.eye(4), p["w_du"])[1]
        else:
            P = _dare_aug(Ad, Bd, Q4, p["w_du"])
        # x_k = Phi_k x0 + Gam_k u
        Phi, Gam = np.zeros((N + 1, 4, 4)), np.zeros((N + 1, 4, N))
        Phi[0] = np.eye(4)
        for k in range(N):
            Phi[k + 1] = Ad @ Phi[k]
            Gam[k + 1] = Ad @ Gam[k]
            Gam[k + 1][:, k] += Bd
        nz = 2 * N
        # least squares rows over z with offsets affine in w: residual = Rz z + Rw w
        rz, rw = [], []
        sq = np.sqrt(p["q"])
        for k in range(1, N + 1 if like_linear_mpc else N):
            for i, (row, wgt) in enumerate(((0, sq[0]), (2, sq[1]))):
                a = np.zeros(nz)
                a[:N] = wgt * Gam[k][row]
                b = np.zeros(6)
                b[:4] = wgt * Phi[k][row]
                if row == 0:
                    b[4] = -wgt  # - r
                rz.append(a)
                rw.append(b)
        sd = np.sqrt(p["w_du"])
        for k in range(N):
            a, b = np.zeros(nz), np.zeros(6)
            a[k] = sd
            if k:
                a[k - 1] = -sd
            else:
                b[5] = -sd  # - u_prev
            rz.append(a)
            rw.append(b)
        L = np.linalg.cholesky(P + 1e-12 * np.eye(5)).T  # terminal, on xi_N - xi_r
        Xz = np.zeros((5, nz))
        Xz[:4, :N] = Gam[N]
        Xz[4, N - 1] = 1.0
        Xw = np.zeros((5, 6))
        Xw[:4, :4] = Phi[N]
        Xw[0, 4] = -1.0
        rz += list(L @ Xz)
        rw += list(L @ Xw)
        for k in range(N):  # the slacks' cost
            a = np.zeros(nz)
            a[N + k] = np.sqrt(p["w_soft"])
            rz.append(a)
            rw.append(np.zeros(6))
        Rz, Rw = np.array(rz), np.array(rw)
        self.H = 2.0 * Rz.T @ Rz
        self.F = 2.0 * Rz.T @ Rw
        # constraints: simple bounds on u (and s >= 0), then theta_k - s_k <= 0.3, theta_k + s_k >= -0.3
        th = np.array([Gam[k][2] for k in range(1, N + 1)])  # (N, N) theta_k's rows over u
        self.E = np.array([Phi[k][2] for k in range(1, N + 1)])  # theta_k's rows over x0
        A1 = np.hstack([th, -np.eye(N)])
        A2 = np.hstack([th, np.eye(N)])
        self.A = np.ascontiguousarray(np.vstack([A1, A2]))
        um = p["u_max"]
        self.lb_simple = np.concatenate([-um * np.ones(N), np.zeros(N)])
        self.ub_simple = np.concatenate([um * np.ones(N), 1e30 * np.ones(N)])
        self.theta_max = 1e20 if like_linear_mpc else p["theta_max"]  # 1e20: the rows never act

    def data(self, x0, r, u_prev):
        """(f, bupper, blower) of the step (DAQP's layout: the simple bounds first)."""
        w = np.concatenate([x0, [r, u_prev]])
        c = self.E @ x0
        ub = np.concatenate([self.ub_simple, self.theta_max - c, 1e30 * np.ones(self.N)])
        lb = np.concatenate([self.lb_simple, -1e30 * np.ones(self.N), -self.theta_max - c])
        return self.F @ w, ub, lb


class DaqpRef:
    """Problem (a)'s QP by a daqp.Model set up once; a step is update(f, bounds) + solve."""

    def __init__(self, prob: "ProblemA"):
        daqp = optional("daqp")
        self.prob = prob
        f, ub, lb = prob.data(np.zeros(4), 0.0, 0.0)
        self.model = daqp.Model()
        self.model.setup(prob.H, f, prob.A, ub, lb, np.zeros(len(ub), dtype=np.int32))
        self.model.settings = {"primal_tol": 1e-8}

    def solve_data(self, f, ub, lb):
        self.model.update(f=f, bupper=ub, blower=lb)
        z, _, flag, _ = self.model.solve()
        if flag < 1:
            raise RuntimeError(f"DAQP exitflag {flag} on the reference QP")
        return float(z[0])


def record_a(p: dict, prob: ProblemA):
    """Problem (a)'s states: its benchmark's run on the linear model, driven by the reference QP."""
    ref = DaqpRef(prob)
    x, u_prev = p["x0"].copy(), 0.0
    X, R, UP, U = [], [], [], []
    for k in range(p["steps"]):
        r = float(p["r"][k])
        u = ref.solve_data(*prob.data(x, r, u_prev))
        X.append(x.copy()), R.append(r), UP.append(u_prev), U.append(u)
        x = p["Ad"] @ x + p["Bd"] * u
        u_prev = u
    return np.array(X), np.array(R), np.array(UP), np.array(U)


def record_b(duration: float):
    """Problem (b)'s states: the latency section's MuJoCo closed loop at the shipped tuning (the
    GSMPC on DAQP, a 0 <-> 3 m square wave every 3 s, no governor: the input bound acts in the
    transients); the first inputs of the theta = 0 MPC on them are the reference."""
    from .latency import closed_loop

    rec = closed_loop(MPCSettings(), duration, solver="daqp")
    mpc = LinearMPC(linearize(0.0, MPCSettings().Ts), MPCSettings(solver="daqp"))
    U = np.array([mpc.solve(x, r, up).u for x, r, up in zip(rec.X, rec.x_d, rec.u_prev)])
    return rec.X, rec.x_d, rec.u_prev, U


def _time(step, X, R, UP, passes, start=None):
    """Per-step ns of ``step(x, r, u_prev) -> u0`` over the sequence, ``passes`` times (``start``
    before each pass: a fresh warm start); the first inputs of the last pass."""
    out, u0 = [], np.zeros(len(X))
    for _ in range(passes):
        if start is not None:
            start()
        for k in range(len(X)):
            t0 = ns()
            u = step(X[k], R[k], UP[k])
            out.append(ns() - t0)
            u0[k] = u
    return out, u0


def _agree(u, ref, u_max) -> dict:
    d = np.abs(u - ref)
    tol = AGREE_FRACTION * u_max
    return {"max_du": float(d.max()), "median_du": float(np.median(d)), "steps_over_tol": int(np.sum(d > tol)),
            "tol": tol, "agrees": bool(d.max() <= tol)}


@contextlib.contextmanager
def _quiet_stdout():
    """File descriptor 1 to /dev/null: tinympc 0.0.8's solver writes "Solver converged in N
    iterations" to stdout on every solve, unconditionally (the write stays inside its timing)."""
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


#: A tighter TinyMPC beside the benchmark's settings: whether its disagreement is its tolerance
#: or its problem (terminal cost, hard bound)
TINY_TIGHT = {**TINY, "abs_pri_tol": 1e-7, "abs_dua_tol": 1e-7, "max_iter": 5000}


def _tinympc(Ad, Bd, q4, w_du, u_max, N, theta_max=None, cfg=TINY):
    """TinyMPC on the state augmented with u_{k-1} (input Δu, as lmpc's benchmark sets it up):
    a step sets x0 = [x, u_prev] and x_ref = [r, 0, 0, 0, 0], solves, returns u_prev + Δu_0."""
    tinympc = optional("tinympc")
    Aa = np.block([[Ad, Bd[:, None]], [np.zeros((1, 4)), np.ones((1, 1))]])
    Ba = np.concatenate([Bd, [1.0]])[:, None]
    Qa = np.diag(np.maximum(np.concatenate([q4, [0.0]]), cfg["q_floor"]))
    x_min, x_max = np.full(5, -1e6), np.full(5, 1e6)
    x_min[4], x_max[4] = -u_max, u_max
    if theta_max is not None:  # TinyMPC bounds are hard: the soft bound becomes a hard one
        x_min[2], x_max[2] = -theta_max, theta_max
    t = tinympc.TinyMPC()
    t.setup(Aa, Ba, Qa, np.array([[w_du]]), N, rho=cfg["rho"], x_min=x_min, x_max=x_max,
            u_min=np.array([-1e6]), u_max=np.array([1e6]), abs_pri_tol=cfg["abs_pri_tol"],
            abs_dua_tol=cfg["abs_dua_tol"], max_iter=cfg["max_iter"], check_termination=cfg["check_termination"],
            verbose=False)
    xi, ref = np.zeros(5), np.zeros(5)

    def step(x, r, u_prev):
        xi[:4], xi[4] = x, u_prev
        ref[0] = r
        t.set_x0(xi)
        t.set_x_ref(ref)
        du = float(t.solve()["controls"][0])
        return min(u_max, max(-u_max, u_prev + du))

    return step


def _gsmpc_mpc(model, s: MPCSettings):
    mpc = LinearMPC(model, s)
    return (lambda x, r, up: mpc.solve(x, r, up).u), mpc.reset


def _daqp_floor_b(s: MPCSettings, X, R, UP, passes):
    """LinearMPC's own QP data (q, l, u = M w) in a daqp.Model set up once: update + solve timed."""
    daqp = optional("daqp")
    mpc = LinearMPC(linearize(0.0, s.Ts), s.with_(solver="daqp"))
    data = [mpc.qp_vectors(X[k], R[k], UP[k]) for k in range(len(X))]
    out, u0 = [], np.zeros(len(X))
    for _ in range(passes):
        q, lo, hi, _ = data[0]
        model = daqp.Model()
        model.setup(np.ascontiguousarray(mpc.H), q, np.ascontiguousarray(mpc.Acon), hi, lo,
                    np.zeros(len(lo), dtype=np.int32))
        model.settings = {"primal_tol": 1e-6, "iter_limit": 4000}
        for k, (q, lo, hi, w) in enumerate(data):
            t0 = ns()
            model.update(f=q, bupper=hi, blower=lo)
            v, _, _, _ = model.solve()
            out.append(ns() - t0)
            u0[k] = mpc.first_move(w, v)
    return out, u0


def _lmpc_status() -> str:
    """Why lmpc cannot run here, or '' when it can (its Julia side imports)."""
    import importlib.util

    if importlib.util.find_spec("lmpc") is None:
        return "not installed (pip install 'gsmpc[peers]')"
    import subprocess
    import sys

    # lmpc's import starts juliacall, which fetches Julia and LinearMPC.jl on first use: a
    # subprocess with a time limit, so that a machine without that network does not hang the bench
    try:
        p = subprocess.run([sys.executable, "-c", "import lmpc"], capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired:
        return "import lmpc did not finish in 300 s (juliacall installing Julia and LinearMPC.jl)"
    if p.returncode == 0:
        return ""
    lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    where = next((ln for ln in p.stderr.splitlines() if "Querying" in ln or "Downloading" in ln), "")
    return (f"import lmpc failed: {lines[-1] if lines else 'no message'}"
            + (f" (at: {where.strip()})" if where else "")
            + "; lmpc is a juliacall wrapper of the Julia package LinearMPC.jl: its first import downloads "
              "Julia and the Julia packages, outside the Python package index")



def _time_reference(prob, X, R, UP, passes: int):
    """The DAQP reference's update + solve on every recorded step, ``passes`` times: the
    per-solve times [ns] and the first inputs of the last pass."""
    data = [prob.data(X[k], R[k], UP[k]) for k in range(len(X))]
    times, u0 = [], np.zeros(len(X))
    for _ in range(passes):
        ref = DaqpRef(prob)
        for k, d in enumerate(data):
            t0 = ns()
            u0[k] = ref.solve_data(*d)
            times.append(ns() - t0)
    return times, u0

def peers(quick: bool, passes: int) -> dict:
    out: dict = {}
    if optional("daqp") is None:
        return {"missing": "daqp is not installed (pip install 'gsmpc[daqp]'): the reference of both problems"}
    lmpc_why = _lmpc_status()
    has_tiny = optional("tinympc") is not None
    # (a) lmpc's cart-pole
    p = lmpc_problem()
    prob = ProblemA(p)
    X, R, UP, U = record_a(p, prob)
    if quick:
        X, R, UP, U = X[:100], R[:100], UP[:100], U[:100]
    a: dict = {"context": f"{len(X)} steps; the soft bound passed on "
                          f"{int(np.sum(np.abs(X[:, 2]) > p['theta_max'] + 1e-9))}, the input at its bound on "
                          f"{int(np.sum(np.abs(U) >= p['u_max'] - 1e-6))}"}
    ns_, u0 = _time_reference(prob, X, R, UP, passes)
    a["DAQP floor (the QP's update + solve)"] = {**stats(ns_), **_agree(u0, U, p["u_max"]),
                                                "note": "the reference: 100 unknowns (u, slacks), 200 bounds"}
    like = ProblemA(p, like_linear_mpc=True)
    ns_, u_like = _time_reference(like, X, R, UP, passes)
    a["DAQP floor, the variant LinearMPC solves"] = {
        **stats(ns_), **_agree(u_like, U, p["u_max"]),
        "note": "no soft bound, stage cost at k = N too, the 4-state DARE terminal"}
    # this project's LinearMPC on the same model (F/100 in newtons: u_max 200 N, w_du / 100^2)
    sa = MPCSettings(Ts=0.01, horizon=50, w_x=1.44, w_theta=1.0, w_u=0.0, w_du=0.01 / 1e4, terminal="dare",
                     u_max=200.0)
    for solver in ("daqp", "osqp"):
        step, start = _gsmpc_mpc(linearize(0.0, 0.01), sa.with_(solver=solver))
        t, u0 = _time(lambda x, r, up: step(x, r, 100.0 * up) / 100.0, X, R, UP, passes, start)
        a[f"gsmpc LinearMPC ({solver})"] = {
            **stats(t), **_agree(u0, U, p["u_max"]), "against_variant": _agree(u0, u_like, p["u_max"]),
            "note": "the variant (no soft bound, 4-state DARE terminal); against the variant's DAQP: max|du| "
                    f"{np.abs(u0 - u_like).max():.1e}"}
    if has_tiny:
        for label, cfg in (("", TINY), (", tol 1e-7", TINY_TIGHT)):
            step = _tinympc(p["Ad"], p["Bd"], np.array([p["q"][0], 0, p["q"][1], 0]), p["w_du"], p["u_max"], p["N"],
                            p["theta_max"], cfg)
            with _quiet_stdout():
                t, u0 = _time(step, X, R, UP, passes)
            a[f"TinyMPC (Python API{label})"] = {**stats(t), **_agree(u0, U, p["u_max"]),
                                                 "note": "hard theta bound; its terminal: the ADMM cache's Riccati"}
    else:
        a["TinyMPC"] = "not installed (pip install 'gsmpc[peers]')"
    a["lmpc"] = lmpc_why or "importable, but not wired here"
    out["a"] = a
    # (b) this project's MPC
    s = MPCSettings()
    X, R, UP, U = record_b(4.0 if quick else 9.0)
    b: dict = {"context": f"{len(X)} steps; the input at its bound on {int(np.sum(np.abs(U) >= s.u_max - 1e-6))}, "
                          f"peak |theta| {np.degrees(np.abs(X[:, 2]).max()):.0f} deg"}
    t, u0 = _daqp_floor_b(s, X, R, UP, passes)
    b["DAQP floor (LinearMPC's QP, update + solve)"] = {**stats(t), **_agree(u0, U, s.u_max)}
    for solver in ("daqp", "osqp"):
        step, start = _gsmpc_mpc(linearize(0.0, s.Ts), s.with_(solver=solver))
        t, u0 = _time(step, X, R, UP, passes, start)
        b[f"gsmpc LinearMPC ({solver})"] = {**stats(t), **_agree(u0, U, s.u_max),
                                           "note": "the reference (daqp)" if solver == "daqp" else ""}
    if has_tiny:
        m0 = linearize(0.0, s.Ts)
        for label, cfg in (("", TINY), (", tol 1e-7", TINY_TIGHT)):
            step = _tinympc(m0.Ad, m0.Bu, np.array([s.w_x, 0, s.w_theta, 0]), s.w_du, s.u_max, s.horizon, None, cfg)
            with _quiet_stdout():
                t, u0 = _time(step, X, R, UP, passes)
            b[f"TinyMPC (Python API{label})"] = {**stats(t), **_agree(u0, U, s.u_max),
                                                 "note": "its terminal: the ADMM cache's Riccati (the MPC has none)"}
    else:
        b["TinyMPC"] = "not installed (pip install 'gsmpc[peers]')"
    b["lmpc"] = lmpc_why or "importable, but not wired here"
    out["b"] = b
    return out
