"""The gain schedule (eq. 26): nearest point, ties to the lower index, banks of identical MPCs."""

import numpy as np
import pytest

from gsmpc.model.linearize import OPERATING_ANGLES, linearize
from gsmpc.control.mpc import LinearMPC, MPCSettings
from gsmpc.plant.ode import OdePlant
from gsmpc.control.schedule import GainSchedule, build_gsmpc, build_single, nearest_index


@pytest.mark.parametrize("i", range(7))
def test_grid_point_selects_itself(i):
    assert nearest_index(OPERATING_ANGLES[i], OPERATING_ANGLES) == i


def test_tie_selects_the_lower_index():
    pts = np.array([-1.0, 0.0, 1.0, 2.0])  # exact binary fractions: the midpoints tie exactly
    assert nearest_index(0.5, pts) == 1
    assert nearest_index(-0.5, pts) == 0
    assert nearest_index(1.5, pts) == 2
    # on the paper's grid: a point whose two distances are equal in floating point
    a, b = OPERATING_ANGLES[3], OPERATING_ANGLES[4]
    mid = (a + b) / 2
    if abs(mid - a) == abs(b - mid):
        assert nearest_index(mid, OPERATING_ANGLES) == 3


def test_nearest_rule_on_the_papers_grid(rng):
    for th in rng.uniform(-np.pi, np.pi, 500):
        i = nearest_index(th, OPERATING_ANGLES)
        assert np.all(np.abs(th - OPERATING_ANGLES[i]) <= np.abs(th - OPERATING_ANGLES))
    assert nearest_index(np.pi, OPERATING_ANGLES) == 6
    assert nearest_index(-np.pi, OPERATING_ANGLES) == 0


def test_hysteresis_keeps_the_active_controller():
    pts = np.array([0.0, 1.0])
    sched = GainSchedule(pts, [object(), object()], hysteresis=0.2)
    sched.active = 0
    assert sched.select(0.55) == 0  # nearer to 1 by 0.1 < 0.2
    assert sched.select(0.65) == 1  # nearer by 0.3 > 0.2
    assert GainSchedule(pts, [object(), object()]).select(0.55) == 1  # the paper's rule


def run(schedule, T=3.0, X0=(0.0, 0.0, 0.6, 0.0), x_d=2.0):
    s = schedule.controllers[0].settings
    plant = OdePlant()
    X, u, us, idx, xs = plant.reset(X0), 0.0, [], [], []
    for _ in range(round(T / s.Ts)):
        xt = X[0] + np.clip(x_d - X[0], -3, 3)
        i, r = schedule.step(X, xt, u)
        u = r.u
        us.append(u)
        idx.append(i)
        for _ in range(round(s.Ts / plant.dt)):
            X = plant.step(u)
        xs.append(X)
    return np.array(us), np.array(idx), np.array(xs)


def test_a_bank_of_identical_mpcs_behaves_like_one():
    s = MPCSettings()
    model = linearize(0.0, s.Ts)
    single = GainSchedule([0.0], [LinearMPC(model, s)])
    bank = GainSchedule(OPERATING_ANGLES, [LinearMPC(model, s) for _ in OPERATING_ANGLES])
    u1, i1, x1 = run(single)
    u7, i7, x7 = run(bank)
    assert len(set(i7)) >= 3 and np.count_nonzero(np.diff(i7)) >= 2  # it really switched
    # Seven OSQP workspaces differ only in their adaptive-rho history; the answers agree to
    # the QP tolerance, far below anything physical.
    np.testing.assert_allclose(u7, u1, atol=1e-5, rtol=0)
    np.testing.assert_allclose(x7, x1, atol=1e-6, rtol=0)
    # The same MPC object seven times: bit for bit.
    mpc = LinearMPC(model, s)
    same = GainSchedule(OPERATING_ANGLES, [mpc] * 7)
    fresh = GainSchedule([0.0], [LinearMPC(model, s)])
    us, _, xs = run(same)
    uf, _, xf = run(fresh)
    np.testing.assert_array_equal(us, uf)
    np.testing.assert_array_equal(xs, xf)


def test_gsmpc_switches_over_the_bank():
    g = build_gsmpc()
    assert len(g.controllers) == 7
    np.testing.assert_allclose([c.theta_o for c in g.controllers], OPERATING_ANGLES)
    _, idx, xs = run(g, X0=(0.0, 0.0, 0.6, 0.0))
    assert idx[0] == 4  # 0.6 rad is nearest pi/6
    # every later step applied the MPC nearest the angle measured at that step
    assert all(idx[k + 1] == nearest_index(xs[k][2], OPERATING_ANGLES) for k in range(len(xs) - 1))
    assert len(set(idx)) >= 3

def test_bad_schedules():
    with pytest.raises(ValueError, match="one controller per point"):
        GainSchedule([0.0, 1.0], [object()])
    with pytest.raises(ValueError, match="hysteresis"):
        GainSchedule([0.0], [object()], hysteresis=-1.0)
    with pytest.raises(ValueError, match="theta"):
        nearest_index(float("nan"), OPERATING_ANGLES)
    assert len(build_single().controllers) == 1


def test_fast_selection_equals_the_rule(rng):
    sched = build_gsmpc(MPCSettings(horizon=5))
    a, b = OPERATING_ANGLES[:-1], OPERATING_ANGLES[1:]
    thetas = np.concatenate([rng.uniform(-4, 4, 5000), OPERATING_ANGLES, (a + b) / 2,
                             np.nextafter((a + b) / 2, np.inf), np.nextafter((a + b) / 2, -np.inf)])
    for th in thetas:
        assert sched.nearest(th) == nearest_index(th, OPERATING_ANGLES), th
