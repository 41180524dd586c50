"""The plant interface: hold() is step() repeated, state and reset round-trip, names not indices."""

import numpy as np
import pytest

from gsmpc.plant import PLANTS, MujocoPlant, OdePlant, constant_runs, make_plant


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


def test_disturbances_reach_the_named_bodies():
    p = MujocoPlant()
    p.apply(5.0, 2.0, 3.0)
    assert p.data.ctrl[p.model.actuator("force").id] == 5.0
    np.testing.assert_array_equal(p.data.xfrc_applied[p.model.body("pole").id], [-2.0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(p.data.xfrc_applied[p.model.body("cart").id], [-3.0, 0, 0, 0, 0, 0])


def test_unknown_plant_lists_the_valid_ones():
    with pytest.raises(ValueError, match="valid plants: mujoco, ode"):
        make_plant("bullet")


@pytest.mark.parametrize("changes", [dict(M=1.7, m=0.4, l=0.8, eta=6.5), dict(M=0.6, m=2.5, l=0.3, eta=14.0)])
def test_mujoco_with_changed_parameters_follows_eq14_with_them(changes, rng):
    """A scenario's [scenario.plant] edits the compiled model; MuJoCo then follows eq. 14 with the
    changed parameters (and no longer with Table 1's)."""
    from gsmpc.model.dynamics import f
    from gsmpc.model.params import PARAMS

    p = PARAMS.replace(**changes)
    plant = MujocoPlant(params=p)
    worst, worst_nominal = 0.0, 0.0
    for _ in range(200):
        X = rng.uniform([-5, -3, -1.2, -4], [5, 3, 1.2, 4])
        U = rng.uniform([-100, -5, -5], [100, 5, 5])
        acc = plant.accelerations(X, U)
        ref = f(X, U, p)[[1, 3]]
        worst = max(worst, float(np.max(np.abs(acc - ref))))
        worst_nominal = max(worst_nominal, float(np.max(np.abs(acc - f(X, U, PARAMS)[[1, 3]]))))
    assert worst <= 1e-5
    assert worst_nominal > 0.1  # the change did reach the plant
    # the drawing follows the pole's length too
    assert plant.model.geom("bob").pos[2] == pytest.approx(p.l)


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
