"""The linear MPC: its QP against independent formulations and solvers, bounds, fallbacks, settings;
its edges: the LQR fallback's clip on both sides, the plan-age boundary, the validators at their
edge values, MPCSettings' defaults pinned to the values its docstring documents; and the
disturbance estimate d in its prediction and target."""

import math

import daqp
import numpy as np
import pytest
import scipy.linalg as sla

from gsmpc.control.mpc import DISTURBANCE_COLUMNS, LinearMPC, MPCSettings, MPCSettingsError, Terminal, dlqr
from gsmpc.model.linearize import linearize
from gsmpc.model.params import PARAMS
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


def mpc_of(**kw):
    s = MPCSettings(**kw)
    return LinearMPC(linearize(0.0, s.Ts), s)


def failing(mpc):
    mpc.qp.set_max_iter(1)  # the QP solver stops before it has solved: every step falls back
    return mpc


def lqr(mpc, X, x_t):
    e = np.asarray(X, dtype=float) - [x_t, 0.0, 0.0, 0.0]
    return float(-mpc.K[0] @ e)


# -- the LQR fallback -----------------------------------------------------------------------------

@pytest.mark.parametrize("X", [[0.0, 0.0, 0.02, 0.0], [0.0, 0.0, -0.02, 0.0], [0.01, 0.0, 0.0, 0.01]])
def test_fallback_without_a_plan_is_the_lqr_law_unclipped_when_small(X):
    mpc = failing(mpc_of(horizon=8))
    r = mpc.solve(np.array(X), 0.0, 0.0)
    assert r.fallback and r.status.startswith("fallback: osqp")
    want = lqr(mpc, X, 0.0)
    assert abs(want) < 100.0
    assert r.u == pytest.approx(want, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(r.plan, np.full(8, want))  # held over the horizon


@pytest.mark.parametrize("sign", [+1, -1])
def test_fallback_clips_the_lqr_law_on_each_side(sign):
    mpc = failing(mpc_of(horizon=8, u_max=30.0))
    X = np.array([0.0, 0.0, sign * 0.5, 0.0])
    assert abs(lqr(mpc, X, 0.0)) > 30.0 and np.sign(lqr(mpc, X, 0.0)) == sign * np.sign(lqr(mpc, [0, 0, 1, 0], 0))
    r = mpc.solve(X, 0.0, 0.0)
    assert r.u == np.sign(lqr(mpc, X, 0.0)) * 30.0
    assert np.all(r.plan == r.u)


def test_fallback_lqr_uses_the_target():
    mpc = failing(mpc_of(horizon=8))
    X = np.array([1.0, 0.0, 0.0, 0.0])
    r = mpc.solve(X, 1.05, 0.0)  # 5 cm short of the target
    assert r.u == pytest.approx(lqr(mpc, X, 1.05))
    assert r.u != pytest.approx(lqr(mpc, X, 0.0))


# -- the plan-age boundary ------------------------------------------------------------------------

P = 6


def good_then_failing():
    mpc = mpc_of(horizon=P)
    X = np.array([0.0, 0.0, 0.1, 0.0])
    good = mpc.solve(X, 0.5, 0.0)
    assert not good.fallback
    return failing(mpc), good.plan.copy(), X


def test_the_previous_plan_is_used_while_it_lasts_then_the_lqr_law():
    mpc, plan, X = good_then_failing()
    X2 = X + [0.1, 0.2, 0.05, -0.1]
    us = [mpc.solve(X2, 0.5, 0.0) for _ in range(P + 2)]
    for k in range(1, P):  # failures 1 .. p-1: plan[k], its step of the good plan
        r = us[k - 1]
        assert r.fallback and r.u == pytest.approx(plan[k], abs=1e-12)
        np.testing.assert_allclose(r.plan, np.concatenate([plan[k:], np.zeros(k)]), atol=1e-12)
    for r in us[P - 1:]:  # failure p: the plan is used up
        assert r.u == pytest.approx(lqr(mpc, X2, 0.5), abs=1e-12)


def test_a_good_solve_renews_the_plan():
    mpc, plan, X = good_then_failing()
    for _ in range(P):
        mpc.solve(X, 0.5, 0.0)
    mpc.qp.set_max_iter(4000)
    fresh = mpc.solve(X, 0.5, 0.0)
    assert not fresh.fallback
    fresh_plan = fresh.plan.copy()
    mpc.qp.set_max_iter(1)
    r = mpc.solve(X + [0.1, 0.2, 0.05, -0.1], 0.5, 0.0)  # another state: one iteration is not enough
    assert r.fallback and r.u == pytest.approx(fresh_plan[1], abs=1e-12)


def test_reset_forgets_the_plan():
    mpc, plan, X = good_then_failing()
    mpc.reset()
    mpc.qp.set_max_iter(1)
    assert mpc.last_solution is None
    assert mpc.solve(X, 0.5, 0.0).u == pytest.approx(lqr(mpc, X, 0.5), abs=1e-12)


def test_a_shifted_plan_is_clipped_to_the_bound():
    s = MPCSettings(horizon=P, u_max=5.0)
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    X = np.array([0.0, 0.0, 0.3, 0.0])
    good = mpc.solve(X, 3.0, 0.0)
    assert np.all(np.abs(good.plan) <= 5.0) and np.any(np.abs(good.plan) == 5.0)
    failing(mpc)
    for _ in range(P - 1):
        r = mpc.solve(X, 3.0, 0.0)
        assert np.all(np.abs(r.plan) <= 5.0)


def test_a_solved_step_respects_the_bound_exactly():
    mpc = mpc_of(horizon=20, u_max=2.0)
    r = mpc.solve(np.array([0.0, 0.0, 0.4, 0.0]), 0.0, 0.0)
    assert not r.fallback and abs(r.u) <= 2.0
    assert abs(r.u) == pytest.approx(2.0, abs=1e-6)  # the bound is active here
    assert mpc.last_solution is not None and len(mpc.last_solution[0]) == 20


# -- validators at their edge values ---------------------------------------------------------------

@pytest.mark.parametrize("change", [
    {"horizon": 1}, {"control_horizon": 1}, {"horizon": 7, "control_horizon": 7}, {"Ts": 1e-6},
    {"w_x": 0.0}, {"w_theta": 0.0}, {"w_u": 0.0}, {"w_du": 0.0}, {"terminal_weight": 0.0},
    {"prestab_r": 1e-12}, {"eps_abs": 1e-15}, {"eps_rel": 1e-15}, {"max_iter": 1}, {"u_max": 1e-9},
    {"solver": "daqp"}, {"terminal": "dare"}, {"terminal": Terminal.SOFT}, {"horizon": np.int64(5)},
])
def test_edge_values_are_accepted(change):
    s = MPCSettings(**change)
    for k, v in change.items():
        assert getattr(s, k) == v


@pytest.mark.parametrize("change, name", [
    ({"horizon": 0}, "horizon"), ({"horizon": 5.0}, "horizon"),
    ({"control_horizon": 0}, "control_horizon"), ({"horizon": 7, "control_horizon": 8}, "control_horizon"),
    ({"control_horizon": 2.0}, "control_horizon"),
    ({"Ts": 0.0}, "Ts"), ({"Ts": float("inf")}, "Ts"), ({"Ts": float("nan")}, "Ts"),
    ({"w_x": -1e-12}, "w_x"), ({"w_theta": -1e-12}, "w_theta"), ({"w_u": -1e-12}, "w_u"),
    ({"w_du": float("inf")}, "w_du"), ({"terminal_weight": -1.0}, "terminal_weight"),
    ({"w_x": 0.0, "w_theta": 0.0}, "both be 0"),
    ({"prestab_r": 0.0}, "prestab_r"), ({"prestab_r": float("inf")}, "prestab_r"),
    ({"eps_abs": 0.0}, "eps_abs"), ({"eps_rel": 0.0}, "eps_rel"),
    ({"max_iter": 0}, "max_iter"), ({"max_iter": 10.0}, "max_iter"),
    ({"u_max": 0.0}, "u_max"), ({"u_max": float("inf")}, "u_max"),
    ({"solver": "gurobi"}, "solver"), ({"terminal": "equality"}, "terminal"),
])
def test_edge_values_are_refused_by_name(change, name):
    with pytest.raises(MPCSettingsError, match=name):
        MPCSettings(**change)


def test_validation_message_names_the_rule_and_value():
    with pytest.raises(MPCSettingsError, match=r"MPCSettings.control_horizon must be None or an integer in "
                                               r"1..horizon=7, got 8"):
        MPCSettings(horizon=7, control_horizon=8)
    with pytest.raises(MPCSettingsError, match=r"one of \['osqp', 'daqp'"):
        MPCSettings(solver="x")


def test_control_horizon_and_with():
    assert MPCSettings().m == 50
    assert MPCSettings(control_horizon=3).m == 3
    s = MPCSettings().with_(horizon=10)
    assert s.horizon == 10 and s.Ts == 0.02
    with pytest.raises(MPCSettingsError, match="horizon"):
        MPCSettings().with_(horizon=0)


def test_settings_must_be_settings():
    with pytest.raises(MPCSettingsError, match="settings must be an MPCSettings"):
        LinearMPC(linearize(0.0, 0.02), {"horizon": 5})


# -- the defaults, pinned to the values the docstring's table gives (and why) ----------------------

def test_defaults_are_the_documented_ones():
    s = MPCSettings()
    assert s.Ts == 0.02  # the tuning study (docs/tuning.md)
    assert s.horizon == 50 and s.control_horizon is None and s.m == 50
    assert (s.w_x, s.w_theta) == (1.0, 1.0)  # the paper's eq. 28
    assert s.w_u == 0.0  # MATLAB's MV weight
    assert s.w_du == 0.01  # the tuning study
    assert s.terminal is Terminal.NONE and s.terminal_weight == 100.0
    assert s.prestab_r == 0.01
    assert s.eps_abs == 1e-8 and s.eps_rel == 1e-8  # u to < 1e-6 N of a dense KKT solve
    assert s.polish is False  # osqp/osqp#785, #790
    assert s.max_iter == 4000
    assert s.solver == "osqp"
    assert s.u_max == PARAMS.u_max == 100.0  # Table 1


def test_defaults_match_the_docstring_table():
    doc = MPCSettings.__doc__
    lines = doc.splitlines()
    rules = [i for i, line in enumerate(lines) if line.strip() and set(line.strip()) <= {"=", " "}]
    assert len(rules) == 3
    rows = {}
    for line in lines[rules[1] + 1:rules[2]]:  # the rows between the header rule and the closing rule
        parts = line.split()
        key = parts[0].rstrip(",")
        if key in MPCSettings.__dataclass_fields__:
            rows[key] = parts[2] if parts[0].endswith(",") else parts[1]  # "eps_abs, eps_rel  1e-8"
    s = MPCSettings()
    assert float(rows["Ts"]) == s.Ts and int(rows["horizon"]) == s.horizon
    assert rows["control_horizon"] == "None" and s.control_horizon is None
    for k in ("w_x", "w_theta", "w_u", "w_du", "terminal_weight", "prestab_r"):
        assert float(rows[k]) == getattr(s, k), k
    assert float(rows["eps_abs"]) == s.eps_abs == s.eps_rel
    assert rows["terminal"] == s.terminal.value and rows["polish"] == str(s.polish)
    assert int(rows["max_iter"]) == s.max_iter and rows["solver"].strip('"') == s.solver
    assert float(rows["u_max"]) == s.u_max


# -- the validators' messages, whole: each names the setting, its rule and the value ---------------

@pytest.mark.parametrize("change, message", [
    ({"horizon": 0}, "MPCSettings.horizon must be a positive integer (the prediction horizon p), got 0"),
    ({"Ts": -0.5}, "MPCSettings.Ts must be > 0 [s], got -0.5"),
    ({"w_theta": -2.0}, "MPCSettings.w_theta must be >= 0 (weights cannot be negative), got -2.0"),
    ({"terminal_weight": float("nan")},
     "MPCSettings.terminal_weight must be >= 0 (weights cannot be negative), got nan"),
    ({"w_x": 0.0, "w_theta": 0.0}, "MPCSettings.w_x and w_theta cannot both be 0: nothing would be regulated"),
    ({"prestab_r": -1.0}, "MPCSettings.prestab_r must be > 0, got -1.0"),
    ({"eps_rel": 0.0}, "MPCSettings.eps_rel must be > 0, got 0.0"),
    ({"eps_abs": -1e-9}, "MPCSettings.eps_abs must be > 0, got -1e-09"),
    ({"max_iter": 2.5}, "MPCSettings.max_iter must be a positive integer, got 2.5"),
    ({"u_max": -3.0}, "MPCSettings.u_max must be > 0 [N], got -3.0"),
    ({"solver": "cplex"}, "MPCSettings.solver must be one of ['osqp', 'daqp'], got 'cplex'"),
    ({"terminal": "hard"}, "MPCSettings.terminal must be one of ['none', 'dare', 'soft'], got 'hard'"),
    ({"control_horizon": 51}, "MPCSettings.control_horizon must be None or an integer in 1..horizon=50, got 51"),
])
def test_validation_messages_in_full(change, message):
    with pytest.raises(MPCSettingsError) as err:
        MPCSettings(**change)
    assert str(err.value) == message


@pytest.mark.parametrize("name", ["none", "dare", "soft"])
def test_terminal_given_by_name_becomes_the_enum(name):
    s = MPCSettings(terminal=name)
    assert s.terminal is Terminal(name) and type(s.terminal) is Terminal


# -- construction: what the MPC is built from --------------------------------------------------------

def test_construction_errors_name_the_problem():
    with pytest.raises(MPCSettingsError) as err:
        LinearMPC(linearize(0.0, 0.02), {"horizon": 5})
    assert str(err.value) == "settings must be an MPCSettings, got dict"
    with pytest.raises(MPCSettingsError) as err:
        LinearMPC(linearize(0.0, 0.05), MPCSettings(Ts=0.02))
    assert str(err.value) == "model Ts=0.05 differs from MPCSettings.Ts=0.02"


def test_model_ts_may_differ_by_the_tolerance_only():
    # 2e-12 - 1e-12 is exactly 1e-12 in binary floating point: the tolerance itself is accepted
    assert 2e-12 - 1e-12 == 1e-12
    LinearMPC(linearize(0.0, 2e-12), MPCSettings(Ts=1e-12, horizon=1))
    with pytest.raises(MPCSettingsError, match="differs"):
        LinearMPC(linearize(0.0, 2.5e-12), MPCSettings(Ts=1e-12, horizon=1))


def test_a_fresh_mpc_knows_its_model_and_has_no_solution_yet():
    model = linearize(np.pi / 6, 0.02)
    mpc = LinearMPC(model, MPCSettings(horizon=6))
    assert mpc.theta_o == model.theta_o == pytest.approx(np.pi / 6) and mpc.model is model
    assert mpc.last_solution is None


def test_prestabilizing_gain_is_the_lqr_of_the_output_weights():
    """K is the discrete LQR gain of Q = C' diag(w_x, w_theta) C (+ 1e-9 I, which keeps the
    zero-weighted rates positive definite) and R = prestab_r, solved here by scipy directly."""
    import scipy.linalg as sla

    s = MPCSettings(horizon=6, w_x=2.0, w_theta=3.0, prestab_r=0.05)
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    Ad, B = mpc.model.Ad, mpc.model.Bu.reshape(4, 1)
    Q = np.diag([2.0, 0.0, 3.0, 0.0]) + 1e-9 * np.eye(4)
    P_ = sla.solve_discrete_are(Ad, B, Q, np.array([[0.05]]))
    K = np.linalg.solve(0.05 + B.T @ P_ @ B, B.T @ P_ @ Ad)
    np.testing.assert_allclose(mpc.K, K, rtol=1e-12, atol=0)


def test_dlqr_takes_several_inputs():
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005, 0.0], [0.1, 0.2]])  # two inputs: B stays 2 x 2
    K, P_ = dlqr(A, B, np.eye(2), np.diag([0.5, 2.0]))
    assert K.shape == (2, 2)
    np.testing.assert_allclose(K, np.linalg.solve(np.diag([0.5, 2.0]) + B.T @ P_ @ B, B.T @ P_ @ A))
    np.testing.assert_allclose(A.T @ P_ @ A - A.T @ P_ @ B @ K + np.eye(2), P_, atol=1e-10)


def test_solver_settings_reach_the_backend():
    mpc = mpc_of(horizon=6, polish=True, eps_abs=1e-7, max_iter=77)
    st = mpc.qp.solver.settings
    assert st.polishing == 1 and st.eps_abs == 1e-7 and st.max_iter == 77
    assert mpc_of(horizon=6).qp.solver.settings.polishing == 0


@pytest.mark.parametrize("theta_o", [0.0, np.pi / 6])
def test_daqp_gets_the_control_horizon_rows_as_equalities(theta_o):
    """Away from upright the model drifts (cd != 0): the equality rows are still l = u at setup."""
    s = MPCSettings(horizon=8, control_horizon=3, solver="daqp")
    mpc = LinearMPC(linearize(theta_o, s.Ts), s)
    assert mpc.equality_rows.sum() == 8 - 3
    assert np.all(mpc.qp._sense[mpc.equality_rows] == 5) and np.all(mpc.qp._sense[~mpc.equality_rows] == 0)


# -- a step's result ------------------------------------------------------------------------------

def test_result_fields_of_a_solved_and_a_failed_step():
    import time

    mpc = mpc_of(horizon=8)
    X = np.array([0.0, 0.0, 0.05, 0.0])
    t0 = time.perf_counter()
    r = mpc.solve(X, 0.2, 0.0)
    t1 = time.perf_counter()
    assert r.fallback is False and r.status == "solved"
    assert 0.0 <= r.solve_time <= t1 - t0
    assert isinstance(r.iterations, int) and r.iterations >= 1
    assert repr(r) == (f"MPCResult(u={r.u!r}, status='solved', solve_time={r.solve_time!r}, "
                       f"iterations={r.iterations!r}, fallback=False)")
    failing(mpc)
    t0 = time.perf_counter()
    f = mpc.solve(X + [0.3, 0.0, 0.1, 0.0], 0.2, 0.0)
    t1 = time.perf_counter()
    assert f.fallback is True and f.status == "fallback: osqp maximum iterations reached"
    assert 0.0 <= f.solve_time <= t1 - t0
    assert f.iterations == 1


def test_u_prev_defaults_to_zero():
    X = np.array([0.1, 0.0, 0.03, 0.0])
    a, b = mpc_of(horizon=8), mpc_of(horizon=8)
    assert a.solve(X, 0.5).u == b.solve(X, 0.5, 0.0).u
    assert mpc_of(horizon=8).solve(X, 0.5, 1.0).u != a.solve(X, 0.5, 0.0).u  # and u_prev matters (w_du)


@pytest.mark.parametrize("args, message", [
    (([0.0, 0.0, 0.0], 0.0, 0.0),
     "MPC state X must be 4 finite numbers [x, x_dot, theta, theta_dot], got array([0., 0., 0.])"),
    ((np.zeros(5), 0.0, 0.0),
     "MPC state X must be 4 finite numbers [x, x_dot, theta, theta_dot], got array([0., 0., 0., 0., 0.])"),
    (([0.0, float("inf"), 0.0, 0.0], 0.0, 0.0),
     "MPC state X must be 4 finite numbers [x, x_dot, theta, theta_dot], got array([ 0., inf,  0.,  0.])"),
    ((np.zeros(4), float("nan"), 0.0), "MPC x_target and u_prev must be finite, got nan, 0.0"),
    ((np.zeros(4), 1.0, float("-inf")), "MPC x_target and u_prev must be finite, got 1.0, -inf"),
])
def test_bad_inputs_are_named(args, message):
    mpc = mpc_of(horizon=6)
    with pytest.raises(ValueError) as err:
        mpc.solve(*args)
    assert str(err.value) == message
    with pytest.raises(ValueError) as err:
        mpc.state_vector(*args)
    assert str(err.value) == message


@pytest.mark.parametrize("d", [[1.0, 2.0, 3.0], [float("nan"), 0.0], [0.0, float("inf")], 5.0])
def test_bad_disturbance_is_named(d):
    mpc = mpc_of(horizon=6)
    message = "MPC disturbance d must be 2 finite numbers [d_cart, d_pole] [N], got "
    with pytest.raises(ValueError) as err:
        mpc.solve(np.zeros(4), 0.0, 0.0, d)
    assert str(err.value) == message + repr(np.asarray(d, dtype=float))  # solve names it as an array
    with pytest.raises(ValueError) as err:
        mpc.qp_vectors(np.zeros(4), 0.0, 0.0, d)
    assert str(err.value) == message + repr(d)


# -- the accessors the tools use (tools/bench) --------------------------------------------------------

def test_state_vector_and_the_qp_data_matrix():
    s = MPCSettings(horizon=8, control_horizon=5)
    mpc = LinearMPC(linearize(np.pi / 6, s.Ts), s)  # away from upright: cd != 0, the constant 1 matters
    X, xt, up = np.array([0.3, -0.2, 0.5, 0.1]), 1.5, 7.0
    w = mpc.state_vector(X, xt, up)
    np.testing.assert_array_equal(w, [0.3 - 1.5, -0.2, 0.5, 0.1, 7.0, 1.5, 1.0, 0.0, 0.0])
    M = mpc.qp_data_matrix
    assert not M.flags.writeable and M.shape == (8 + 8 + 3 + 8 + 3, 7)
    q, lo, hi = mpc.split_qp_data(M @ w[:7])
    q2, lo2, hi2, w2 = mpc.qp_vectors(X, xt, up)
    np.testing.assert_array_equal(w2, w)
    np.testing.assert_allclose(q, q2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lo, lo2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(hi, hi2, rtol=1e-12, atol=1e-12)
    assert len(q) == 8 and len(lo) == len(hi) == 8 + 3
    np.testing.assert_array_equal(mpc.equality_rows, [False] * 8 + [True] * 3)
    # the control-horizon rows are equalities, the bound rows u_max apart in u = Uw w + Uv v
    np.testing.assert_array_equal(lo[8:], hi[8:])
    np.testing.assert_allclose(hi[:8] - lo[:8], 2 * s.u_max)


def test_first_move_is_what_solve_applies():
    mpc = mpc_of(horizon=10, u_max=3.0)
    us = []
    for X, xt in (([0.0, 0.0, 0.02, 0.0], 0.0), ([0.0, 0.0, 0.0, 0.0], 30.0), ([0.0, 0.0, 0.0, 0.0], -30.0)):
        r = mpc.solve(np.array(X), xt, 0.0)
        v, _ = mpc.last_solution
        assert mpc.first_move(mpc.state_vector(X, xt, 0.0)[:7], v) == r.u
        us.append(r.u)
    assert us[1:] == [3.0, -3.0]  # far targets: at the bound, on each side


def test_warm_start_from_the_solution_takes_fewer_iterations():
    """Primal and dual: with the bound active (a 30 m target) the dual matters; from both, OSQP
    stops at its first termination check."""
    from gsmpc.control.qp import CHECK_TERMINATION

    for X, xt in ((np.array([0.2, 0.0, 0.1, 0.0]), 1.0), (np.zeros(4), 30.0)):
        cold = mpc_of(horizon=10).solve(X, xt, 0.0)
        mpc = mpc_of(horizon=10)
        mpc.solve(X, xt, 0.0)
        x, y = mpc.last_solution
        mpc.reset()  # a fresh workspace, then warm-started from the answer
        mpc.warm_start(x, y)
        r = mpc.solve(X, xt, 0.0)
        assert r.iterations <= CHECK_TERMINATION < cold.iterations
        assert r.u == pytest.approx(cold.u, abs=1e-6)


# -- the constant input disturbances d = [d_cart, d_pole] (offset-free prediction) ------------------

def equilibrium_angle(d_pole, p=PARAMS):
    """The pole pushed by a constant f_m rests leaning, tan theta = -f_m / (m g): to first order."""
    return -d_pole / (p.m * p.g)


def test_target_shift_is_the_leaning_equilibrium():
    mpc = mpc_of(horizon=6)
    want = np.zeros((4, 2))
    want[2, 1] = equilibrium_angle(1.0)  # only theta moves, and only with d_pole
    np.testing.assert_allclose(mpc.T, want, atol=1e-12)


def reference_with_d(model, s, X, xt, u_prev, d):
    """The MPC problem with d, written from its definition (bounds inactive: least squares)."""
    p = s.horizon
    Bdist = model.Bd[:, [2, 1]]  # d_cart acts like f_M (column 2), d_pole like f_m (column 1)
    th_s = equilibrium_angle(d[1])

    def residual(u):
        Xj, r, prev = np.asarray(X, float), [], u_prev
        for j in range(p):
            r += [np.sqrt(s.w_u) * u[j], np.sqrt(s.w_du) * (u[j] - prev)]
            prev = u[j]
            Xj = model.Ad @ Xj + model.Bu * u[j] + Bdist @ d + model.cd
            r += [np.sqrt(s.w_x) * (Xj[0] - xt), np.sqrt(s.w_theta) * (Xj[2] - th_s)]
        return np.array(r)

    r0 = residual(np.zeros(p))
    R = np.column_stack([residual(e) - r0 for e in np.eye(p)])
    return np.linalg.lstsq(R, -r0, rcond=None)[0]


D = np.array([3.0, -1.5])


@pytest.mark.parametrize("X, xt, up", [([0.0, 0.0, 0.02, 0.0], 0.1, 0.0), ([0.1, -0.2, -0.03, 0.1], -0.2, 4.0)])
def test_a_step_with_d_is_the_problem_with_d(X, xt, up):
    s = MPCSettings(horizon=12)
    mpc = LinearMPC(linearize(0.0, s.Ts), s)
    z = reference_with_d(mpc.model, s, X, xt, up, D)
    assert np.abs(z).max() < s.u_max
    r = mpc.solve(np.array(X), xt, up, D)
    assert not r.fallback
    assert r.u == pytest.approx(z[0], abs=1e-6)
    np.testing.assert_allclose(r.plan, z, atol=1e-5)
    # the same QP through qp_vectors, solved by DAQP
    import daqp

    q, lo, hi, w = mpc.qp_vectors(X, xt, up, D)
    np.testing.assert_array_equal(w[7:], D)
    v, _, flag, _ = daqp.solve(mpc.H, q, mpc.Acon, hi, lo, np.zeros(len(lo), dtype=np.int32), primal_tol=1e-12)
    assert flag == 1
    assert (mpc.Uw @ w + mpc.Uv @ v)[0] == pytest.approx(z[0], abs=1e-6)
    # and d changes the answer
    assert abs(mpc_of(horizon=12).solve(np.array(X), xt, up).u - r.u) > 1e-3


def test_fallback_with_d_regulates_to_the_leaning_equilibrium():
    mpc = failing(mpc_of(horizon=8))
    X = np.array([0.1, 0.0, 0.01, 0.0])
    r = mpc.solve(X, 0.0, 0.0, D)
    e = X - [0.0, 0.0, equilibrium_angle(D[1]), 0.0]
    assert r.fallback and r.u == pytest.approx(float(-mpc.K[0] @ e), rel=1e-9)
    assert r.u != pytest.approx(lqr(mpc, X, 0.0), rel=1e-3)


def test_fallback_shifts_the_plan_made_with_d():
    mpc = mpc_of(horizon=P)
    X = np.array([0.0, 0.0, 0.02, 0.0])
    good = mpc.solve(X, 0.1, 0.0, D)
    plan = good.plan.copy()
    failing(mpc)
    r = mpc.solve(X + [0.1, 0.2, 0.05, -0.1], 0.1, 0.0, D)
    assert r.fallback and r.u == pytest.approx(plan[1], abs=1e-12)


TS = 0.02  # [s]


def test_mpc_without_d_and_with_zero_d_is_the_same_qp():
    mpc = LinearMPC(linearize(math.pi / 6, TS), MPCSettings())
    X = np.array([0.1, 0.2, 0.3, -0.1])
    q0, l0, u0, _ = mpc.qp_vectors(X, 1.0, 2.0)
    q1, l1, u1, _ = mpc.qp_vectors(X, 1.0, 2.0, np.zeros(2))
    assert np.array_equal(q0, q1) and np.array_equal(l0, l1) and np.array_equal(u0, u1)
    a = mpc.solve(X, 1.0, 2.0).u
    mpc.reset()
    b = mpc.solve(X, 1.0, 2.0, np.zeros(2)).u
    assert b == pytest.approx(a, rel=1e-12, abs=1e-12)  # d's columns join the same mat-vec: rounding
    mpc.reset()
    assert mpc.solve(X, 1.0, 2.0, np.array([3.0, 0.0])).u != a  # ... and d does enter


def test_mpc_target_is_the_model_equilibrium_under_d():
    mdl = linearize(0.0, TS)
    mpc = LinearMPC(mdl, MPCSettings())
    d = np.array([2.0, 0.7])
    Xs = np.array([1.0, 0.0, 0.0, 0.0]) + mpc.T @ d
    assert Xs[2] == pytest.approx(-0.7 / (PARAMS.m * PARAMS.g), rel=1e-6)  # small-angle rest lean
    # some u_s holds the model still there: X_s = Ad X_s + Bu u_s + Bd d + cd
    resid = (mdl.Ad - np.eye(4)) @ Xs + mdl.Bd[:, DISTURBANCE_COLUMNS] @ d + mdl.cd
    u_s = -np.linalg.lstsq(mdl.Bu[:, None], resid, rcond=None)[0][0]
    assert np.abs(resid + mdl.Bu * u_s).max() < 1e-12
    assert u_s == pytest.approx(2.0 + 0.7, rel=1e-6)  # u = f_M + f_m at rest
