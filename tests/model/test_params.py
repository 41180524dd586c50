"""The MJCF model and the Params dataclass agree; the model loads and steps without warnings; the
parameters' validation and the model's path."""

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


# -- the parameters' validation and the model's path ---------------------------------------------------

@pytest.mark.parametrize("kw, msg", [
    (dict(M=True), "Params.M must be a number, got True"), (dict(l="0.5"), "Params.l must be a number, got '0.5'"),
    (dict(m=float("inf")), "Params.m must be finite, got inf"), (dict(g=float("nan")), "Params.g must be finite"),
    (dict(eta=-1.0), "Params.eta must be >= 0, got -1.0"), (dict(g=-9.81), "Params.g must be >= 0"),
    (dict(M=0.0), "Params.M must be > 0, got 0.0"), (dict(u_max=-1.0), "Params.u_max must be > 0"),
])
def test_bad_parameters_are_named(kw, msg):
    with pytest.raises(ValueError) as e:
        Params(**kw)
    assert str(e.value).startswith(msg)


def test_zero_friction_and_zero_gravity_are_allowed():
    assert Params(eta=0.0).eta == 0.0 and Params(g=0.0).g == 0.0
    assert type(Params(M=2).M) is float  # ints become floats


def test_replace_refuses_unknown_names():
    with pytest.raises(ValueError) as e:
        PARAMS.replace(mass=2.0, M=1.0)
    assert str(e.value) == "unknown plant parameter(s) ['mass']; valid: M, m, l, eta, g, u_max"
    assert PARAMS.replace(M=2.0) == Params(M=2.0)


def test_model_path_is_the_packaged_copy_or_the_checkouts():
    import gsmpc

    pkg = Path(gsmpc.__file__).resolve().parent
    packaged = pkg / "models" / "cips.xml"  # an installed wheel carries it here
    expected = packaged if packaged.is_file() else pkg.parent / "models" / "cips.xml"
    assert model_path() == expected


def test_model_path_prefers_the_packaged_copy(tmp_path, monkeypatch):
    from importlib import resources

    from gsmpc.model import params as params_module

    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "cips.xml").write_text("<mujoco/>")
    asked = []
    monkeypatch.setattr(resources, "files", lambda pkg: asked.append(pkg) or tmp_path)
    assert params_module.model_path() == tmp_path / "models" / "cips.xml"
    assert isinstance(params_module.model_path(), Path) and asked[0] == "gsmpc"


def test_model_path_names_both_places_when_missing(tmp_path, monkeypatch):
    from importlib import resources

    from gsmpc.model import params as params_module

    monkeypatch.setattr(resources, "files", lambda pkg: tmp_path / "pkg")
    monkeypatch.setattr(params_module, "__file__", str(tmp_path / "src" / "gsmpc" / "model" / "params.py"))
    with pytest.raises(FileNotFoundError) as e:
        params_module.model_path()
    assert str(e.value) == (f"cips.xml not found: looked in the package ({tmp_path / 'pkg' / 'models' / 'cips.xml'}) "
                            f"and the checkout ({tmp_path / 'src' / 'models' / 'cips.xml'})")
