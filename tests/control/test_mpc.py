"""The linear MPC: its QP against independent formulations and solvers, bounds, fallbacks, settings."""

import daqp
import numpy as np
import pytest
import scipy.linalg as sla

from gsmpc.model.linearize import linearize
from gsmpc.control.mpc import LinearMPC, MPCSettings, MPCSettingsError, Terminal
from gsmpc.plant.ode import OdePlant

C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])


def reference_qp(model, s, X, xt, u_prev):
    """The MPC problem written from its definition, independently of LinearMPC's algebra: plain
    condensing in u-space, the affine map z -> residuals found by simulating the model."""
    p, m = s.horizon, s.m
    T = np.zeros((p, m))
    T[np.arange(p), np.minimum(np.arange(p), m - 1)] = 1.0
    Xref = np.array([xt, 0.0, 0.0, 0.0])
    if s.terminal is Terminal.DARE:
        Q = C.T @ np.diag([s.w_x, s.w_theta]) @ C + 1e-9 * np.eye(4)
        P = sla.solve_discrete_are(model.Ad, model.Bu[:, None], Q, np.atleast_2d(max(s.w_u + s.w_du, 1e-9)))
        Lp = np.linalg.cholesky(P).T

    def residual(z):
        u = T @ z
        Xj, r, prev = np.asarray(X, float), [], u_prev
        for j in range(p):
            r += [np.sqrt(s.w_u) * u[j], np.sqrt(s.w_du) * (u[j] - prev)]
            prev = u[j]
            Xj = model.Ad @ Xj + model.Bu * u[j] + model.cd
            r += [np.sqrt(s.w_x) * (Xj[0] - xt), np.sqrt(s.w_theta) * Xj[2]]
        if s.terminal is Terminal.DARE:
            r += list(Lp @ (Xj - Xref))
        elif s.terminal is Terminal.SOFT:
            r += list(np.sqrt(s.terminal_weight) * (C @ (Xj - Xref)))
        return np.array(r)

    r0 = residual(np.zeros(m))
    R = np.column_stack([residual(e) - r0 for e in np.eye(m)])
    return 2 * R.T @ R, 2 * R.T @ r0  # min 0.5 z'Hz + g'z,  |z| <= u_max


def daqp_bounds(H, g, u_max):
    n = len(g)
    x, _, flag, _ = daqp.solve(H, g, np.zeros((0, n)), u_max * np.ones(n), -u_max * np.ones(n),
                               np.zeros(n, dtype=np.int32), primal_tol=1e-12)
    assert flag == 1
    return x


SETTINGS = [
    MPCSettings(horizon=20),
    MPCSettings(horizon=20, solver="daqp"),
    MPCSettings(horizon=20, control_horizon=4),
    MPCSettings(horizon=15, w_u=1e-3, w_du=0.1, terminal="dare"),
    MPCSettings(horizon=25, terminal="soft", terminal_weight=50.0, Ts=0.05),
]
STATES = [
    (np.array([0.0, 0.0, 0.02, 0.0]), 0.1, 0.0),  # small: bounds inactive
    (np.array([0.0, 0.0, 0.0, 0.0]), 30.0, 0.0),  # a 30 m step: bounds active
    (np.array([1.0, 2.0, 0.6, -1.0]), 2.0, 40.0),  # off upright, fast
]


@pytest.mark.parametrize("s", SETTINGS, ids=lambda s: f"p{s.horizon}m{s.m}{s.terminal.value}-{s.solver}")
@pytest.mark.parametrize("theta_o, kind", [(0.0, "affine"), (np.pi / 6, "affine"), (np.pi / 3, "paper")])
def test_formulation_matches_an_independent_condensing(s, theta_o, kind):
    model = linearize(theta_o, s.Ts, kind)
    mpc = LinearMPC(model, s)
    n_active = 0
    for X, xt, u_prev in STATES:
        H, g = reference_qp(model, s, X, xt, u_prev)
        z = daqp_bounds(H, g, s.u_max)
        r = mpc.solve(X, xt, u_prev)
        assert r.status == "solved" and not r.fallback
        assert abs(r.u - z[0]) <= 1e-4
        n_active += np.any(np.abs(z) >= s.u_max - 1e-9)
    assert 0 < n_active < len(STATES)  # the cases cover bounds both active and inactive


def closed_loop_qps(mpc, x_d, steps, X0=(0.0, 0.0, 0.0, 0.0), governor=3.0):
    """Yield (mpc result, q, l, u) along a closed loop on the ODE plant."""
    plant = OdePlant()
    X = plant.reset(X0)
    u = 0.0
    n_sub = round(mpc.settings.Ts / plant.dt)
    for _ in range(steps):
        xt = X[0] + np.clip(x_d - X[0], -governor, governor)
        q, lo, hi, w = mpc.qp_vectors(X, xt, u)
        r = mpc.solve(X, xt, u)
        yield r, q, lo, hi, w
        u = r.u
        for _ in range(n_sub):
            X = plant.step(u)


@pytest.mark.parametrize("s", [MPCSettings(), MPCSettings(Ts=0.05, horizon=80),
                               MPCSettings(solver="daqp"), MPCSettings(Ts=0.05, horizon=80, solver="daqp")],
                         ids=["osqp", "osqp-p80", "daqp", "daqp-p80"])
def test_backend_against_kkt_and_daqp(s, rng):
    """OSQP's u against a dense KKT solve (no bound active) or DAQP (a bound active), on random
    states in the recoverable region and targets up to 12 m away, in one warm-started sequence."""
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    seen = {"active": 0, "inactive": 0}
    for _ in range(60):
        X = rng.uniform([-1, -3, -0.5, -3], [1, 3, 0.5, 3])
        xt, u_prev = rng.uniform(-12, 12), rng.uniform(-50, 50)
        q, lo, hi, w = mpc.qp_vectors(X, xt, u_prev)
        r = mpc.solve(X, xt, u_prev)
        assert r.status == "solved" and abs(r.u) <= s.u_max
        v_kkt = np.linalg.solve(mpc.H, -q)  # the unconstrained optimum
        if np.all(mpc.Acon @ v_kkt <= hi) and np.all(mpc.Acon @ v_kkt >= lo):
            v = v_kkt
            seen["inactive"] += 1
        else:
            v, _, flag, _ = daqp.solve(mpc.H, q, mpc.Acon, hi, lo, np.zeros(len(lo), dtype=np.int32),
                                       primal_tol=1e-12)
            assert flag == 1
            seen["active"] += 1
        ref = (mpc.Uw @ w + mpc.Uv @ v)[0]
        assert abs(r.u - ref) <= 1e-4, (r.u, ref, r.status)
    assert seen["active"] >= 5 and seen["inactive"] >= 5, seen


def test_prestabilization_keeps_long_horizons_well_conditioned():
    s = MPCSettings(Ts=0.05, horizon=80)
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    assert np.linalg.cond(mpc.H) < 1e6
    # the plain condensed Hessian of the same problem (built independently) is hopeless
    H_plain, _ = reference_qp(mpc.model, s, np.zeros(4), 0.0, 0.0)
    assert np.linalg.cond(H_plain) > 1e14


def test_p80_matches_the_sparse_formulation():
    """p = 80 at Ts = 0.05 against the sparse QP (states as variables), solved as one KKT system."""
    s = MPCSettings(Ts=0.05, horizon=80)
    model = linearize(0.0, s.Ts)
    mpc = LinearMPC(model, s)
    X0, xt, u_prev = np.array([0.0, 0.0, 0.01, 0.0]), 0.05, 0.0
    p, n = s.horizon, 4
    nv = p + n * p  # u_0..u_{p-1}, X_1..X_p
    iu, ix = np.arange(p), lambda j: p + n * (j - 1) + np.arange(n)  # noqa: E731
    Hs, gs = np.zeros((nv, nv)), np.zeros(nv)
    for j in range(p):  # w_du (u_j - u_{j-1})^2
        a = np.zeros(nv)
        a[j] = 1.0
        if j:
            a[j - 1] = -1.0
        Hs += 2 * s.w_du * np.outer(a, a)
        if j == 0:
            gs += -2 * s.w_du * u_prev * a
    for j in range(1, p + 1):
        for k, w in ((0, s.w_x), (2, s.w_theta)):
            Hs[ix(j)[k], ix(j)[k]] += 2 * w
        gs[ix(j)[0]] += -2 * s.w_x * xt
    Aeq, beq = np.zeros((n * p, nv)), np.zeros(n * p)
    for j in range(p):
        rows = slice(n * j, n * j + n)
        Aeq[rows, ix(j + 1)] = np.eye(n)
        Aeq[rows, iu[j]] = -model.Bu
        if j:
            Aeq[rows, ix(j)] = -model.Ad
            beq[rows] = model.cd
        else:
            beq[rows] = model.Ad @ X0 + model.cd
    K = np.block([[Hs, Aeq.T], [Aeq, np.zeros((n * p, n * p))]])
    sol = np.linalg.solve(K, np.concatenate([-gs, beq]))
    assert np.abs(sol[:p]).max() < s.u_max  # bounds inactive: the KKT solve is the QP's optimum
    r = mpc.solve(X0, xt, u_prev)
    assert r.status == "solved"
    assert abs(r.u - sol[0]) <= 1e-6
    np.testing.assert_allclose(r.plan, sol[:p], atol=1e-5)


def test_input_bound_is_hard_even_far_from_the_target():
    s = MPCSettings()
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    for r, *_ in closed_loop_qps(mpc, x_d=40.0, steps=100, governor=1e9):
        assert abs(r.u) <= s.u_max
        assert np.all(np.abs(r.plan) <= s.u_max)


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_failed_solve_falls_back_to_a_defined_answer(solver):
    s = MPCSettings(solver=solver)
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    X = np.array([0.0, 0.0, 0.05, 0.0])
    mpc.qp.set_max_iter(1)
    r = mpc.solve(X, 0.0, 0.0)  # no plan yet: the clipped prestabilizing LQR law
    assert r.fallback and r.status.startswith("fallback")
    assert r.u == pytest.approx(float(np.clip(-mpc.K[0] @ X, -100, 100)))
    mpc.qp.set_max_iter(s.max_iter)
    good = mpc.solve(X, 0.0, r.u)
    assert not good.fallback
    mpc.qp.set_max_iter(1)
    for k in (1, 2, 3):  # the good plan, shifted by the steps since it was made
        r = mpc.solve(X + 0.3, 0.0, 0.0)
        assert r.fallback and r.u == pytest.approx(good.plan[k])
        assert abs(r.u) <= s.u_max


@pytest.mark.parametrize(
    "change, name",
    [
        ({"solver": "gurobi"}, "solver"),
        ({"horizon": 0}, "horizon"),
        ({"horizon": -3}, "horizon"),
        ({"Ts": 0.0}, "Ts"),
        ({"Ts": -0.01}, "Ts"),
        ({"w_x": -1.0}, "w_x"),
        ({"w_du": -0.1}, "w_du"),
        ({"u_max": 0.0}, "u_max"),
        ({"control_horizon": 99}, "control_horizon"),
        ({"terminal": "equality"}, "terminal"),
    ],
)
def test_bad_settings_name_the_setting(change, name):
    with pytest.raises(MPCSettingsError, match=name):
        MPCSettings(**change)


def test_nan_state_is_refused():
    s = MPCSettings(horizon=10)
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    with pytest.raises(ValueError, match="state"):
        mpc.solve([0.0, np.nan, 0.0, 0.0], 0.0, 0.0)


def test_model_and_settings_must_share_ts():
    with pytest.raises(MPCSettingsError, match="Ts"):
        LinearMPC(linearize(0.0, 0.05), MPCSettings(Ts=0.02))
