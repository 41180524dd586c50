"""The plant interface (plant/__init__.py) and what every plant must do: hold() is step() repeated,
state and reset round-trip, names not indices, the sign conventions, no disturbance means none;
and the two plants agree open loop."""

import numpy as np
import pytest

from gsmpc.model.dynamics import f
from gsmpc.plant import PLANTS, MujocoPlant, OdePlant, constant_runs, make_plant

from lagrangian import P


@pytest.mark.parametrize("cls", [MujocoPlant, OdePlant])
def test_hold_equals_repeated_steps(cls, rng):
    f_m = np.repeat(rng.normal(size=5), 4)  # runs of equal values, then changes
    f_M = np.concatenate([np.zeros(10), np.linspace(0, 3, 10)])
    a, b = cls(), cls()
    X0 = [0.1, -0.2, 0.05, 0.3]
    a.reset(X0)
    b.reset(X0)
    for period in constant_runs(f_m, f_M, 10):
        a.hold(7.0, period)
    for fm, fM in zip(f_m, f_M):
        b.step(7.0, fm, fM)
    assert np.array_equal(a.state, b.state)


def test_constant_runs_cover_every_step_with_its_values(rng):
    f_m = np.concatenate([np.zeros(25), np.repeat(rng.normal(size=5), 3), np.linspace(0, 1, 15)])
    f_M = np.concatenate([np.zeros(30), np.ones(25)])
    periods = constant_runs(f_m, f_M, 5)
    assert len(periods) == 11 and all(sum(n for n, _, _ in p) == 5 for p in periods)
    flat_m = np.concatenate([np.full(n, a) for p in periods for n, a, _ in p])
    flat_M = np.concatenate([np.full(n, b) for p in periods for n, _, b in p])
    assert np.array_equal(flat_m, f_m) and np.array_equal(flat_M, f_M)
    assert periods[0] == [(5, 0.0, 0.0)]  # a zero stretch is one run per period
    with pytest.raises(ValueError, match="whole control periods"):
        constant_runs(f_m[:-1], f_M[:-1], 5)


def test_constant_runs_are_the_longest_constant_stretches_within_each_period():
    """A stretch of equal values is one run per period whatever its value, and a change in
    either disturbance starts a new run (f_m and f_M both change away from their first value)."""
    f_m = np.array([0.0, 0, 0, 2, 2, 2, 2, 2, 2, 2])
    f_M = np.array([1.0, 1, 1, 1, 1, 3, 3, 3, 3, 3])
    assert constant_runs(f_m, f_M, 5) == [[(3, 0.0, 1.0), (2, 2.0, 1.0)], [(5, 2.0, 3.0)]]
    assert constant_runs(f_M, f_m, 5) == [[(3, 1.0, 0.0), (2, 1.0, 2.0)], [(5, 3.0, 2.0)]]


def test_constant_runs_with_one_step_per_period():
    """n_hold = 1 (control period = physics step): one period per step, each one run."""
    f_m = np.array([0.0, 4.0, 4.0])
    f_M = np.array([0.0, 0.0, -1.0])
    assert constant_runs(f_m, f_M, 1) == [[(1, 0.0, 0.0)], [(1, 4.0, 0.0)], [(1, 4.0, -1.0)]]


@pytest.mark.parametrize("name", list(PLANTS))
def test_reset_and_state_round_trip(name):
    p = make_plant(name)
    X0 = np.array([1.5, -0.5, 0.2, 0.7])
    np.testing.assert_array_equal(p.reset(X0), X0)
    np.testing.assert_array_equal(p.state, X0)
    assert p.dt == pytest.approx(0.001)


def test_unknown_plant_lists_the_valid_ones():
    with pytest.raises(ValueError, match="valid plants: mujoco, ode"):
        make_plant("bullet")


def test_lazy_plant_names_are_the_plant_classes():
    """``gsmpc.plant.MujocoPlant`` and ``.OdePlant`` are the classes of the registry's modules,
    looked up on access; any other missing name is an AttributeError naming it."""
    import gsmpc.plant as plant
    from gsmpc.plant.mujoco import MujocoPlant as Mujoco
    from gsmpc.plant.ode import OdePlant as Ode

    assert plant.MujocoPlant is Mujoco and plant.OdePlant is Ode
    assert plant.plant_class("mujoco") is Mujoco and plant.plant_class("ode") is Ode
    with pytest.raises(AttributeError, match="^BulletPlant$"):
        plant.BulletPlant
    assert not hasattr(plant, "mujocoplant")


@pytest.mark.parametrize(
    "U, sign_xdd, sign_thdd",
    [
        ([10.0, 0, 0], +1, +1),  # u > 0 pushes the cart to +x; the pole falls back toward -x
        ([0, 0, 3.0], -1, -1),  # f_M > 0 pushes the cart to -x; the pole falls toward +x
    ],
)
def test_signs_of_cart_forces_on_both_plants(any_plant, U, sign_xdd, sign_thdd):
    any_plant.reset(np.zeros(4))
    X1 = any_plant.step(*U)
    assert np.sign(X1[1]) == sign_xdd and np.sign(X1[3]) == sign_thdd
    Xdot = f(np.zeros(4), U)
    assert np.sign(Xdot[1]) == sign_xdd and np.sign(Xdot[3]) == sign_thdd


def test_sign_of_pole_disturbance_on_both_plants(any_plant):
    # f_m > 0 pushes the pole's centre along -x: theta_ddot > 0 (it leans toward -x). At theta = 0
    # the pivot passes none of it to the cart: x_ddot = -f_m sin^2(theta) / D = 0.
    any_plant.reset(np.zeros(4))
    X1 = any_plant.step(0.0, 2.0, 0.0)
    assert X1[3] > 0 and abs(X1[1]) < 1e-3 * X1[3]  # second order in the step
    Xdot = f(np.zeros(4), [0, 2.0, 0])
    assert Xdot[3] > 0 and Xdot[1] == 0.0
    # tilted, f_m drags the cart toward -x relative to the undisturbed motion
    tilted = [0, 0, 0.2, 0]
    any_plant.reset(tilted)
    pushed = any_plant.step(0.0, 2.0, 0.0)
    any_plant.reset(tilted)
    free = any_plant.step(0.0, 0.0, 0.0)
    assert pushed[1] < free[1] and pushed[3] > free[3]


def test_sign_of_tilt_on_both_plants(any_plant):
    # a small tilt toward -x (theta > 0) keeps falling toward -x and pulls the cart toward +x
    any_plant.reset([0, 0, 0.05, 0])
    X1 = any_plant.step(0.0)
    assert X1[3] > 0 and X1[1] > 0
    assert f([0, 0, 0.05, 0], [0, 0, 0])[3] > 0


def test_open_loop_mujoco_vs_ode(mujoco_plant, ode_plant):
    X0 = [0.0, 0.0, 0.05, 0.0]
    mujoco_plant.reset(X0)
    ode_plant.reset(X0)
    dth = 0.0
    for _ in range(round(1.0 / mujoco_plant.dt)):
        a = mujoco_plant.step(1.0, 0.3, -0.5)
        b = ode_plant.step(1.0, 0.3, -0.5)
        dth = max(dth, abs(a[2] - b[2]))
    assert dth <= 1e-4
    assert abs(a[2]) > 0.5  # it really fell: the comparison covers a large motion


def test_mujoco_and_ode_agree_open_loop_at_other_parameters():
    mj, ode = MujocoPlant(params=P), OdePlant(params=P)
    X0 = np.array([0.0, 0.0, 0.1, 0.0])
    mj.reset(X0), ode.reset(X0)
    for k in range(1000):  # 1 s, the pole falling through large angles
        u = 10.0 * np.cos(0.005 * k)
        xm, xo = mj.step(u, 0.2, 0.1), ode.step(u, 0.2, 0.1)
    np.testing.assert_allclose(xm, xo, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("cls", [OdePlant, MujocoPlant])
def test_step_without_disturbances_means_none(cls):
    a, b = cls(params=P), cls(params=P)
    X0 = np.array([0.0, 0.0, 0.1, 0.0])
    a.reset(X0), b.reset(X0)
    for _ in range(50):
        xa, xb = a.step(3.0), b.step(3.0, 0.0, 0.0)
    np.testing.assert_array_equal(xa, xb)
    assert a.params == P
