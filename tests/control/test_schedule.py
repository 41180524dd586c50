"""The gain schedule (eq. 26): nearest point, ties to the lower index, banks of identical MPCs; and
its memory: the active controller, the warm-start hand-over on a switch, the tie-break
corrections of the fast nearest-point search, the hysteresis margin, and reset()."""

import math

import numpy as np
import pytest

from gsmpc.control.mpc import LinearMPC, MPCSettings
from gsmpc.control.schedule import GainSchedule, NearestPoint, build_gsmpc, build_single, nearest_index
from gsmpc.model.linearize import OPERATING_ANGLES, ModelKind, linearize
from gsmpc.model.params import Params
from gsmpc.plant.ode import OdePlant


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


class FakeMPC:
    """Records what the schedule does to it; each solve leaves a solution tagged with its name."""

    def __init__(self, name):
        self.name, self.last_solution, self.warm, self.resets, self.solves = name, None, [], 0, 0

    def solve(self, X, x_target, u_prev, d=None):
        self.solves += 1
        self.last_solution = (np.array([self.name, self.solves]), np.array([-self.name]))
        return ("result", self.name, x_target, u_prev)

    def warm_start(self, x, y):
        self.warm.append((x, y))

    def reset(self):
        self.resets += 1


def X(theta):
    return np.array([0.0, 0.0, theta, 0.0])


def bank(points=(0.0, 1.0, 2.0), hysteresis=0.0):
    return GainSchedule(np.array(points), [FakeMPC(i) for i in range(len(points))], hysteresis)


def test_step_solves_the_selected_mpc_and_remembers_it():
    s = bank()
    assert s.active is None
    i, res = s.step(X(1.9), 5.0, 0.5)
    assert i == 2 and s.active == 2
    assert res == ("result", 2, 5.0, 0.5)  # the selected MPC's answer, with the target and u_prev given
    assert [c.solves for c in s.controllers] == [0, 0, 1]


def test_no_hand_over_on_the_first_step_or_without_a_switch():
    s = bank()
    s.step(X(0.1), 0.0, 0.0)
    s.step(X(-0.2), 0.0, 0.0)  # the same controller
    assert all(c.warm == [] for c in s.controllers)


def test_a_switch_hands_the_previous_solution_over():
    s = bank()
    s.step(X(0.1), 0.0, 0.0)
    s.step(X(0.2), 0.0, 0.0)
    old = s.controllers[0].last_solution
    i, _ = s.step(X(1.1), 0.0, 0.0)
    assert i == 1
    assert len(s.controllers[1].warm) == 1
    x, y = s.controllers[1].warm[0]
    assert x is old[0] and y is old[1]  # the old controller's latest (x, y), as it was
    assert s.controllers[0].warm == [] and s.controllers[2].warm == []
    s.step(X(2.2), 0.0, 0.0)  # 1 -> 2: the hand-over comes from the controller active just before
    assert s.controllers[2].warm[0][0] is s.controllers[1].last_solution[0]


def test_no_hand_over_from_a_controller_without_a_solution():
    s = bank()
    s.step(X(0.0), 0.0, 0.0)
    s.controllers[0].last_solution = None  # e.g. its QP failed from the start
    s.step(X(1.0), 0.0, 0.0)
    assert s.controllers[1].warm == []


def test_the_same_mpc_twice_is_not_warm_started_from_itself():
    c = FakeMPC(0)
    s = GainSchedule(np.array([0.0, 1.0]), [c, c])
    s.step(X(0.0), 0.0, 0.0)
    i, _ = s.step(X(1.0), 0.0, 0.0)
    assert i == 1 and c.warm == []


def test_reset_forgets_the_active_controller_and_resets_each_mpc_once():
    c = FakeMPC(9)
    s = GainSchedule(np.array([0.0, 1.0, 2.0]), [c, FakeMPC(1), c])
    s.step(X(0.0), 0.0, 0.0)
    s.reset()
    assert s.active is None
    assert c.resets == 1 and s.controllers[1].resets == 1  # a shared MPC is reset once
    # a new run: no hand-over from the previous run's controller on its first step
    s.step(X(1.0), 0.0, 0.0)
    assert s.controllers[1].warm == []


def test_reset_forgets_the_active_controller_for_hysteresis():
    s = bank((0.0, 1.0), hysteresis=0.3)
    s.step(X(0.0), 0.0, 0.0)
    assert s.select(0.6) == 0  # held by the margin
    s.reset()
    assert s.select(0.6) == 1  # a new run starts with the plain rule


def test_a_real_bank_hands_over_a_working_warm_start():
    st = MPCSettings(horizon=10)
    mpcs = [LinearMPC(linearize(a, st.Ts), st) for a in (0.0, 0.3)]
    s = GainSchedule(np.array([0.0, 0.3]), mpcs)
    s.step(X(0.01), 0.5, 0.0)
    v0 = mpcs[0].last_solution[0]
    i, res = s.step(X(0.2), 0.5, 0.0)
    assert i == 1 and not res.fallback
    assert mpcs[1].last_solution is not None and mpcs[1].last_solution[0] is not v0


# -- hysteresis: exactly at the margin, and just beyond -----------------------------------------

H = 0.25  # binary fractions: the distances below are exact


@pytest.mark.parametrize("active, theta, chosen", [
    (0, 0.625, 0),  # 1 is nearer by exactly the margin: kept
    (0, 0.625 + 2 ** -20, 1),  # just beyond: switch
    (0, 0.5, 0),
    (0, 0.25, 0),  # 0 is nearest anyway
    (1, 0.375, 1),  # the other way: 0 nearer by exactly the margin
    (1, 0.375 - 2 ** -20, 0),
    (1, 0.75, 1),
])
def test_hysteresis_margin(active, theta, chosen):
    s = bank((0.0, 1.0), hysteresis=H)
    s.active = active
    assert s.select(theta) == chosen


def test_hysteresis_is_measured_against_the_active_point_not_a_neighbour():
    s = bank((0.0, 1.0, 2.0), hysteresis=H)
    s.active = 0
    assert s.select(1.4) == 1  # 2 is not involved; 0 is 1.4 - 0.6 = 0.8 worse than 1
    s.active = 2
    assert s.select(0.75) == 1  # |0.75 - 2| - |0.75 - 1| = 1 > H


def test_no_hysteresis_is_the_papers_rule_whatever_is_active():
    s = bank((0.0, 1.0))
    s.active = 0
    assert s.select(0.5 + 2 ** -30) == 1
    s.active = 1
    assert s.select(0.5) == 0  # a tie goes to the lower index


def test_hysteresis_without_an_active_controller_is_the_plain_rule():
    s = bank((0.0, 1.0), hysteresis=H)
    assert s.select(0.6) == 1


def test_hysteresis_holds_through_a_stepped_run():
    s = bank((0.0, 1.0), hysteresis=H)
    idx = [s.step(X(th), 0.0, 0.0)[0] for th in (0.0, 0.55, 0.62, 0.6251, 0.55, 0.4, 0.37)]
    assert idx == [0, 0, 0, 1, 1, 1, 0]
    assert s.controllers[1].warm and s.controllers[0].warm  # each switch handed over


def test_zero_hysteresis_is_allowed_and_infinite_is_not():
    assert GainSchedule([0.0, 1.0], [object(), object()], 0.0).hysteresis == 0.0
    with pytest.raises(ValueError, match="hysteresis"):
        GainSchedule([0.0, 1.0], [object(), object()], float("inf"))
    msg = r"^GainSchedule.points must be a non-empty 1-D array of angles \[rad\]$"
    with pytest.raises(ValueError, match=msg):
        GainSchedule([], [])
    with pytest.raises(ValueError, match=msg):
        GainSchedule([[0.0, 1.0]], [object()])


# -- the fast search's corrections: floating-point midpoints disagree with the distances ---------

@pytest.mark.parametrize("points, theta, expected", [
    # the computed midpoint -0.3 is below theta = -0.3 by rounding of the distances; the two
    # distances are equal in floating point: a tie, to the lower index (the "back one" branch)
    ((-0.9, -0.8, 0.2), -0.3, 1),
    ((-0.9, -0.8, 0.5), -0.15, 1),
    # theta at the computed midpoint -0.7, but the upper point is strictly nearer (the "on one" branch)
    ((-0.9, -0.8, -0.6), -0.7, 2),
    ((-0.9, -0.8, -0.2), -0.5, 2),
    ((0.1, 0.2, 0.7), 0.15000000000000002, 1),
    ((-0.9, 0.1, 0.2, 0.3), -0.39999999999999997, 0),  # back one, to the first point
    ((-0.9, -0.8, -0.7, 0.5), -0.09999999999999996, 2),  # back one, from the fourth
])
def test_nearest_corrections_agree_with_the_rule(points, theta, expected):
    s = bank(points)
    assert nearest_index(theta, points) == expected
    assert s.nearest(theta) == expected


def test_nearest_on_the_papers_grid_at_pi_over_4():
    # pi/4 sits between pi/6 and pi/3; the distances decide, not the computed midpoint
    s = GainSchedule(OPERATING_ANGLES, [object()] * 7)
    assert s.nearest(np.pi / 4) == nearest_index(np.pi / 4, OPERATING_ANGLES)


def test_unsorted_points_use_the_plain_rule(rng):
    pts = (1.0, 0.0, 2.0)
    s = bank(pts)
    for th, i in ((0.1, 1), (0.9, 0), (1.9, 2), (0.5, 0)):  # 0.5: a tie, to the lower index 0
        assert s.nearest(th) == i
    pts = (2.0, -1.0, 0.5, 3.0, -2.0)
    s = bank(pts)
    for th in rng.uniform(-4, 4, 300):
        assert s.nearest(th) == nearest_index(th, pts), th


def test_points_are_floats():
    s = GainSchedule([0, 1], [object(), object()])
    assert s.points.dtype == float and s.points.tolist() == [0.0, 1.0]
    assert build_gsmpc(MPCSettings(horizon=3), angles=[0, 1]).points.dtype == float


def test_builders_pass_their_arguments_on():
    st = MPCSettings(horizon=4)
    p = Params(M=2.0, m=0.5, l=0.7)
    g = build_gsmpc(st, "paper", angles=[-0.5, 0.0, 0.5], p=p, hysteresis=0.1)
    assert g.points.tolist() == [-0.5, 0.0, 0.5] and g.hysteresis == 0.1
    for a, c in zip(g.points, g.controllers):
        assert c.settings == st and c.model.kind is ModelKind.PAPER
        np.testing.assert_array_equal(c.model.A, linearize(a, st.Ts, "paper", p).A)
    single = build_single(st, "delta", p)
    assert single.points.tolist() == [0.0] and single.hysteresis == 0.0 and len(single.controllers) == 1
    c = single.controllers[0]
    assert c.settings == st and c.model.kind is ModelKind.DELTA
    np.testing.assert_array_equal(c.model.A, linearize(0.0, st.Ts, "delta", p).A)
    assert build_gsmpc(st).points.tolist() == OPERATING_ANGLES.tolist()


def test_nearest_of_a_single_point_and_the_ends():
    assert bank((0.0,)).nearest(5.0) == 0
    s = bank()
    assert s.nearest(-100.0) == 0 and s.nearest(100.0) == 2
    with pytest.raises(ValueError, match="finite"):
        s.nearest(float("nan"))


def test_the_schedule_hands_d_to_the_active_mpc():
    sched = build_gsmpc(MPCSettings())
    X = np.array([0.2, 0.1, 0.02, 0.0])
    i, plain = sched.step(X, 1.0, 0.0)
    sched.reset()
    j, pushed = sched.step(X, 1.0, 0.0, np.array([3.0, 0.0]))
    assert i == j
    assert pushed.u != pytest.approx(plain.u, abs=0.1)
    sched.reset()
    assert sched.step(X, 1.0, 0.0, np.zeros(2))[1].u == pytest.approx(plain.u, abs=1e-9)


# -- NearestPoint: eq. 26 on Python floats, for the hot path --------------------------------------


def test_nearest_point_equals_nearest_index_everywhere_ties_included():
    near = NearestPoint(OPERATING_ANGLES)
    pts = OPERATING_ANGLES
    rng = np.random.default_rng(3)
    thetas = list(rng.uniform(-3, 3, 5000)) + list(pts) + [-10.0, 10.0]
    mids = (pts[1:] + pts[:-1]) / 2
    for m in mids:  # the midpoints and their float neighbours: where ties and rounding live
        thetas += [m, np.nextafter(m, -np.inf), np.nextafter(m, np.inf)]
    for t in thetas:
        assert near(float(t)) == nearest_index(float(t), pts), t


def test_a_tie_goes_to_the_lower_point():
    near = NearestPoint([0.0, 1.0, 2.0])
    assert near(0.5) == 0 and near(1.5) == 1 and near(0.5000001) == 1 and near(-5) == 0 and near(5) == 2


def test_nearest_point_refuses_a_non_finite_angle_and_unsorted_points():
    near = NearestPoint(OPERATING_ANGLES)
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="must be finite"):
            near(bad)
    for pts in ([], [0.0, 0.0], [1.0, 0.0]):
        with pytest.raises(ValueError, match="strictly increasing"):
            NearestPoint(pts)
    assert NearestPoint([0.3])(-7.0) == 0
