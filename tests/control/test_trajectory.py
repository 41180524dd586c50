"""The planner: its plans satisfy eq. 14 under an independent RK4 and meet their bounds; the cache
is hit on a repeat and missed when anything that shapes a plan changes."""

import math

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the planner needs CasADi (pip install 'gsmpc[plan]')")

from gsmpc.control import trajectory as tj  # noqa: E402
from gsmpc.model.dynamics import f  # noqa: E402
from gsmpc.model.params import PARAMS  # noqa: E402

#: The independent check: RK4 at 1 ms (the MuJoCo step) against the plan's 4 x 5 ms per Ts.
CHECK_DT = 0.001  # [s]
#: Tolerance of the check on every planned state [m, m/s, rad, rad/s]. The open-loop rollout is
#: unstable (the upright pole), so the plan's 5 ms RK4 error grows along the move: measured
#: 1.2e-4 (1 m) and 3.5e-4 (2 m), mostly in theta_dot. 1e-3 holds that and still catches a wrong
#: model: 1 % on the pole mass moves the rollout by more than 1e-2.
STATE_TOL = 1e-3


def rk4_rollout(u, Ts, dt=CHECK_DT, p=PARAMS):
    """Integrate eq. 14 (gsmpc.model.dynamics.f) from rest with u held over each Ts."""
    n_sub = round(Ts / dt)
    X = np.zeros(4)
    out = [X.copy()]
    fine = [X.copy()]
    for uk in u:
        U = np.array([uk, 0.0, 0.0])
        for _ in range(n_sub):
            k1 = f(X, U, p)
            k2 = f(X + dt / 2 * k1, U, p)
            k3 = f(X + dt / 2 * k2, U, p)
            k4 = f(X + dt * k3, U, p)
            X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            fine.append(X.copy())
        out.append(X.copy())
    return np.array(out), np.array(fine)


def test_casadi_model_is_eq_14():
    F = tj.casadi_dynamics(PARAMS)
    rng = np.random.default_rng(1)
    for _ in range(20):
        X = rng.uniform([-5, -10, -1.4, -8], [5, 10, 1.4, 8])
        u = rng.uniform(-100, 100)
        assert np.allclose(np.asarray(F(X, u)).ravel(), f(X, np.array([u, 0.0, 0.0])), rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def plans():
    """The default settings' plans for a 1 m and a -2 m move (planned once for the module)."""
    return {d: tj.plan_move(d, PARAMS, tj.PlanSettings()) for d in (1.0, -2.0)}


@pytest.mark.parametrize("distance", [1.0, -2.0])
def test_plan_follows_eq_14_and_meets_its_bounds(distance, plans):
    s = tj.PlanSettings()
    plan = plans[distance]
    X, fine = rk4_rollout(plan.u, plan.Ts)
    assert np.abs(X - plan.X).max() <= STATE_TOL
    assert np.abs(X[-1] - [distance, 0, 0, 0]).max() <= STATE_TOL  # rest at the target
    assert np.abs(plan.X[0]).max() <= 1e-12  # from rest at 0
    assert np.abs(plan.u).max() <= PARAMS.u_max - s.force_reserve + 1e-6
    assert np.abs(plan.u).max() >= PARAMS.u_max - s.force_reserve - 1e-3  # it uses the authority
    # the theta bound holds at the nodes, and between them within what one Ts can add
    assert np.abs(plan.X[:, 2]).max() <= s.theta_limit + 1e-6
    assert np.abs(fine[:, 2]).max() <= s.theta_limit + math.radians(0.5)
    # the grid plan is the free-time optimum rounded up to whole periods
    assert plan.t_min <= plan.duration < plan.t_min + (tj.GRID_RETRIES + 1) * plan.Ts
    assert 0.3 < plan.t_min < 1.5 * math.sqrt(abs(distance))  # a fast move, not a crawl


def test_the_check_catches_a_wrong_model(plans):
    plan = plans[1.0]
    X, _ = rk4_rollout(plan.u, plan.Ts, p=PARAMS.replace(m=1.01))
    assert np.abs(X - plan.X).max() > 10 * STATE_TOL


@pytest.mark.slow  # long: in the slow suite, which CI runs too
def test_theta_limit_is_met_and_costs_time(plans):
    loose = plans[1.0]  # 55 deg: not reached on a 1 m move
    tight = tj.plan_move(1.0, PARAMS, tj.PlanSettings(theta_limit=math.radians(20.0)))
    assert np.abs(tight.X[:, 2]).max() <= math.radians(20.0) + 1e-6
    assert np.abs(loose.X[:, 2]).max() > math.radians(25.0)
    assert tight.t_min > loose.t_min + 0.05


FAST = tj.PlanSettings(free_intervals=30)  # coarse, for the cache tests


def test_cache_hits_on_a_repeat_and_misses_on_each_key(tmp_path, monkeypatch):
    cache = tj.PlanCache(tmp_path)
    first = cache.get(0.5, PARAMS, FAST)
    assert (cache.hits, cache.misses) == (0, 1) and not first.cached
    assert list(tmp_path.glob("*.npz")) == [cache.path(first.key)]
    assert not list(tmp_path.glob("*.part"))  # nothing half-written left behind
    again = cache.get(0.5, PARAMS, FAST)
    assert (cache.hits, cache.misses) == (1, 1) and again.cached
    assert np.array_equal(again.X, first.X) and np.array_equal(again.u, first.u)
    assert again.t_min == first.t_min

    changes = [(0.6, PARAMS, FAST), (0.5, PARAMS.replace(m=1.1), FAST),
               (0.5, PARAMS, tj.PlanSettings(free_intervals=30, force_reserve=20.0)),
               (0.5, PARAMS, tj.PlanSettings(free_intervals=30, theta_limit=math.radians(30.0)))]
    for i, (d, p, s) in enumerate(changes):
        plan = cache.get(d, p, s)
        assert (cache.hits, cache.misses) == (1, 2 + i), (d, p, s)
        assert not plan.cached
    assert len(list(tmp_path.glob("*.npz"))) == 1 + len(changes)
    # a different planner code version misses too
    monkeypatch.setattr(tj, "CODE_VERSION", "another-version")
    cache.get(0.5, PARAMS, FAST)
    assert (cache.hits, cache.misses) == (1, 1 + len(changes) + 1)


def test_cache_folder_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(tj.CACHE_ENV, str(tmp_path / "plans"))
    assert tj.cache_dir() == tmp_path / "plans"
    monkeypatch.delenv(tj.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert tj.cache_dir() == tmp_path / "gsmpc" / "plans"


def test_unreadable_cache_file_is_planned_again(tmp_path):
    cache = tj.PlanCache(tmp_path)
    key = tj.plan_key(0.5, PARAMS, FAST)
    cache.path(key).write_bytes(b"not a plan")
    plan = cache.get(0.5, PARAMS, FAST)
    assert cache.misses == 1 and plan.n > 0
    assert tj.PlanCache(tmp_path).load(key) is not None
