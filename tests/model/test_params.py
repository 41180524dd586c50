"""The MJCF model and the Params dataclass agree; the model loads and steps without warnings."""

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from gsmpc.model.params import PARAMS, Params, model_path


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(model_path()))


def test_model_path_is_the_one_copy():
    path = model_path()
    assert path.is_file() and path.name == "cips.xml"
    checkout = Path(__file__).resolve().parents[2] / "models" / "cips.xml"
    if checkout.is_file():  # in a checkout the packaged copy (if any) has the same bytes
        assert path.read_bytes() == checkout.read_bytes()


def test_masses_and_centres_of_mass(model):
    assert model.body("cart").mass[0] == pytest.approx(PARAMS.M, abs=1e-12)
    assert model.body("pole").mass[0] == pytest.approx(PARAMS.m, abs=1e-12)
    np.testing.assert_allclose(model.body("cart").ipos, [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(model.body("pole").ipos, [0, 0, PARAMS.l], atol=1e-12)
    # point mass: the inertia about its own centre is negligible against m l^2
    assert model.body("pole").inertia.max() < 1e-8 * PARAMS.m * PARAMS.l**2
    # the pivot sits at the cart's centre (docs/conventions.md §2)
    np.testing.assert_allclose(model.body("pole").pos, [0, 0, 0], atol=1e-12)


def test_visual_geoms_carry_no_mass_and_no_contacts(model):
    # inertiafromgeom=false: body masses come from <inertial> only, so the total equals M + m
    assert model.body_mass.sum() == pytest.approx(PARAMS.M + PARAMS.m, abs=1e-12)
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)


def test_joints_damping_and_actuator(model):
    slider, hinge = model.joint("slider"), model.joint("hinge")
    assert slider.type[0] == mujoco.mjtJoint.mjJNT_SLIDE
    assert hinge.type[0] == mujoco.mjtJoint.mjJNT_HINGE
    np.testing.assert_allclose(model.jnt_axis[slider.id], [1, 0, 0])
    np.testing.assert_allclose(model.jnt_axis[hinge.id], [0, -1, 0])
    assert model.dof_damping[slider.dofadr[0]] == pytest.approx(PARAMS.eta)
    assert model.dof_damping[hinge.dofadr[0]] == 0.0
    act = model.actuator("force")
    assert act.trnid[0] == slider.id
    assert act.gear[0] == pytest.approx(1.0)
    np.testing.assert_allclose(act.ctrlrange, [-PARAMS.u_max, PARAMS.u_max])
    assert model.actuator_ctrllimited[act.id]


def test_gravity_timestep_integrator(model):
    np.testing.assert_allclose(model.opt.gravity, [0, 0, -PARAMS.g])
    assert model.opt.timestep == pytest.approx(0.001)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def test_rail_reaches_far_targets(model):
    rail = model.geom("rail")
    lo, hi = rail.pos[0] - rail.size[0], rail.pos[0] + rail.size[0]
    assert lo <= -10 and hi >= 50  # x_d = 40 and room on both sides


def test_loads_and_steps_without_warnings(model):
    data = mujoco.MjData(model)
    data.qpos[model.joint("hinge").qposadr[0]] = 0.1
    for _ in range(2000):
        data.ctrl[:] = 50.0
        mujoco.mj_step(model, data)
    assert np.all(data.warning.number == 0), data.warning.number
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("name", ["M", "m", "l", "u_max"])
def test_params_reject_nonpositive(name):
    with pytest.raises(ValueError, match=name):
        Params(**{name: 0.0})


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PARAMS.M = 2.0
