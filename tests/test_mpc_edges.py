"""MPC edges: the LQR fallback's clip on both sides, the plan-age boundary, the validators at
their edge values, and MPCSettings' defaults pinned to the values its docstring documents."""

import numpy as np
import pytest

from gsmpc.control.mpc import LinearMPC, MPCSettings, MPCSettingsError, Terminal, dlqr
from gsmpc.model.linearize import linearize
from gsmpc.model.params import PARAMS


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


def test_dlqr_is_the_riccati_gain():
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([0.005, 0.1])
    K, P_ = dlqr(A, B, np.eye(2), 0.5)
    # P solves the DARE and K is its gain
    Bc = B.reshape(2, 1)
    np.testing.assert_allclose(K, np.linalg.solve(0.5 + Bc.T @ P_ @ Bc, Bc.T @ P_ @ A))
    np.testing.assert_allclose(A.T @ P_ @ A - A.T @ P_ @ Bc @ K + np.eye(2), P_, atol=1e-10)
    assert np.all(np.abs(np.linalg.eigvals(A - Bc @ K)) < 1)
