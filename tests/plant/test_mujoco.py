"""The MuJoCo plant (plant/mujoco.py): its accelerations follow eq. 14, with Table 1's parameters and
others (from MujocoPlant(params=...) and from an MJCF edited here, against the Lagrangian's
model, tests/lagrangian.py); the disturbances reach the named bodies; a divergence is not hidden."""

import re

import numpy as np
import pytest

from gsmpc.model.dynamics import f
from gsmpc.model.params import PARAMS, model_path
from gsmpc.plant import make_plant
from gsmpc.plant.mujoco import MujocoPlant
from gsmpc.study.loop import DIVERGED_STATE

from lagrangian import P, lagrange, points, random_points


def test_disturbances_reach_the_named_bodies():
    p = MujocoPlant()
    p.apply(5.0, 2.0, 3.0)
    assert p.data.ctrl[p.model.actuator("force").id] == 5.0
    np.testing.assert_array_equal(p.data.xfrc_applied[p.model.body("pole").id], [-2.0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(p.data.xfrc_applied[p.model.body("cart").id], [-3.0, 0, 0, 0, 0, 0])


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


STIFF = PARAMS.replace(eta=1e12)  # eta / M = 1e12 1/s: RK4 at 1 ms diverges in its first step



def test_mujoco_qacc_matches_eq14(mujoco_plant, rng):
    X, U = random_points(rng, 1000)
    err = max(np.abs(mujoco_plant.accelerations(x, u) - f(x, u)[[1, 3]]).max() for x, u in zip(X, U))
    assert err <= 1e-5


def check_mujoco(plant, p, rng):
    X, U = points(rng, 200)
    for x, u in zip(X, U):
        np.testing.assert_allclose(plant.accelerations(x, u), lagrange(x, u, p)[[1, 3]], rtol=1e-5, atol=1e-5)


def test_mujoco_plant_with_other_parameters_follows_eq14(rng):
    plant = MujocoPlant(params=P)
    check_mujoco(plant, P, rng)
    assert plant.model.actuator("force").ctrlrange.tolist() == [-60.0, 60.0]
    check_mujoco(make_plant("mujoco", P), P, rng)


def edited_mjcf(tmp_path, p):
    """models/cips.xml with Table 1's numbers replaced by those of ``p``, written to tmp_path."""
    xml = model_path().read_text()
    subs = [
        (r'damping="10"', f'damping="{p.eta!r}"'),
        (r'<inertial pos="0 0 0" mass="1"', f'<inertial pos="0 0 0" mass="{p.M!r}"'),
        (r'<inertial pos="0 0 0.5" mass="1"', f'<inertial pos="0 0 {p.l!r}" mass="{p.m!r}"'),
        (r'gravity="0 0 -9.81"', f'gravity="0 0 {-p.g!r}"'),
        (r'ctrlrange="-100 100"', f'ctrlrange="{-p.u_max!r} {p.u_max!r}"'),
        # the drawing: the rod from the pivot to 2 l, the bob at the centre of mass
        (r'fromto="0 0 0 0 0 1"', f'fromto="0 0 0 0 0 {2 * p.l!r}"'),
        (r'type="sphere" pos="0 0 0.5"', f'type="sphere" pos="0 0 {p.l!r}"'),
    ]
    for old, new in subs:
        xml, n = re.subn(old, new, xml)
        assert n == 1, old  # the MJCF still has the line this test edits
    path = tmp_path / "cips_edited.xml"
    path.write_text(xml)
    return path


def test_mujoco_from_an_edited_mjcf_follows_eq14(tmp_path, rng):
    plant = MujocoPlant(path=edited_mjcf(tmp_path, P))
    check_mujoco(plant, P, rng)


def test_edited_mjcf_and_edited_model_agree(tmp_path):
    a, b = MujocoPlant(path=edited_mjcf(tmp_path, P)), MujocoPlant(params=P)
    X0 = np.array([0.0, 0.0, 0.2, 0.0])
    a.reset(X0), b.reset(X0)
    for k in range(500):
        u = 20.0 * np.sin(0.01 * k)
        xa, xb = a.step(u, 0.3, -0.2), b.step(u, 0.3, -0.2)
    np.testing.assert_allclose(xa, xb, rtol=1e-9, atol=1e-9)


def test_edited_model_is_the_edited_mjcf_compiled(tmp_path):
    """``MujocoPlant(params=p)`` compiles to the model of the MJCF with p's numbers written in:
    masses, centres of mass, damping, gravity, force range and the drawing (the rod and bob that
    the video renders from the compiled model), every component."""
    a, b = MujocoPlant(path=edited_mjcf(tmp_path, P)).model, MujocoPlant(params=P).model
    for name in ("body_mass", "body_ipos", "body_iquat", "body_inertia", "dof_damping", "actuator_ctrlrange",
                 "geom_type", "geom_pos", "geom_quat", "geom_size"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(b.opt.gravity, a.opt.gravity, rtol=1e-12, atol=1e-12)
    rod = b.geom("pole")
    assert rod.size[1] == pytest.approx(P.l) and rod.pos.tolist() == [0.0, 0.0, P.l]  # pivot to 2 l
    assert b.geom("bob").pos.tolist() == [0.0, 0.0, P.l] and b.body("pole").ipos.tolist() == [0.0, 0.0, P.l]


def test_mujoco_does_not_hide_a_divergence_by_resetting_the_state():
    plant = MujocoPlant(STIFF)
    plant.reset([0.0, 0.0, 0.3, 0.0])
    plant.hold(0.0, [(20, 0.0, 0.0)])
    X = plant.state
    assert not (np.isfinite(X).all() and np.abs(X).max() < DIVERGED_STATE)  # not the reset state [0, 0, 0, 0]
