"""Parameters other than Table 1's: eq. 14, its Jacobians, the ZOH models and both plants with
M != m != 1 kg, l != 0.5 m, eta != 10 kg/s and g != 9.81 m/s^2, checked against a model derived
here from the Lagrangian (not from gsmpc's own formula), and MuJoCo from an MJCF edited here."""

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gsmpc.control import Controller
from gsmpc.control.schedule import build_gsmpc, build_single
from gsmpc.model.dynamics import f, jacobians
from gsmpc.model.linearize import OPERATING_ANGLES, ModelKind, linearize, model_bank
from gsmpc.model.params import PARAMS, Params, model_path
from gsmpc.plant import make_plant
from gsmpc.plant.mujoco import MujocoPlant
from gsmpc.plant.ode import OdePlant

P = Params(M=2.3, m=0.4, l=0.8, eta=3.7, g=9.5, u_max=60.0)  # every value differs from Table 1 and from 1


def lagrange(X, U, p):
    """Eq. 14 from the Lagrangian of the cart (x) and the point-mass pole at (x - l sin, l cos):
    [[M + m, -m l c], [-m l c, m l^2]] [x_dd, th_dd] = [u - eta x_d - f_M - f_m - m l s th_d^2,
    m g l s + f_m l c] (f_m acts at the pole's centre of mass along -x, f_M on the cart)."""
    _, xd, th, thd = X
    u, fm, fM = U
    s, c = np.sin(th), np.cos(th)
    Mass = np.array([[p.M + p.m, -p.m * p.l * c], [-p.m * p.l * c, p.m * p.l ** 2]])
    rhs = np.array([u - p.eta * xd - fM - fm - p.m * p.l * s * thd ** 2, p.m * p.g * p.l * s + fm * p.l * c])
    xdd, thdd = np.linalg.solve(Mass, rhs)
    return np.array([xd, xdd, thd, thdd])


def points(rng, n):
    X = rng.uniform([-5, -4, -np.pi, -8], [5, 4, np.pi, 8], size=(n, 4))
    U = rng.uniform([-60, -5, -5], [60, 5, 5], size=(n, 3))
    return X, U


def test_eq14_matches_the_lagrangian_at_other_parameters(rng):
    for X, U in zip(*points(rng, 300)):
        np.testing.assert_allclose(f(X, U, P), lagrange(X, U, P), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("name, value", [("M", 3.0), ("m", 0.25), ("l", 1.7), ("eta", 0.5), ("g", 3.0)])
def test_each_parameter_enters_eq14(name, value, rng):
    p = PARAMS.replace(**{name: value})
    X, U = points(rng, 20)
    for x, u in zip(X, U):
        np.testing.assert_allclose(f(x, u, p), lagrange(x, u, p), rtol=1e-10, atol=1e-10)
    assert not np.allclose(f(X[0], U[0], p), f(X[0], U[0]))


def fd_jacobians(X, U, p, h=1e-6):
    A, B = np.zeros((4, 4)), np.zeros((4, 3))
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        A[:, k] = (lagrange(X + e, U, p) - lagrange(X - e, U, p)) / (2 * h)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        B[:, k] = (lagrange(X, U + e, p) - lagrange(X, U - e, p)) / (2 * h)
    return A, B


def test_jacobians_against_finite_differences_at_other_parameters(rng):
    for X, U in zip(*points(rng, 100)):
        A, B = jacobians(X, U, P)
        Af, Bf = fd_jacobians(X, U, P)
        np.testing.assert_allclose(A, Af, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B, Bf, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("theta_o", [0.0, np.pi / 6, -4 * np.pi / 9])
@pytest.mark.parametrize("kind", list(ModelKind))
def test_linear_models_use_the_parameters(theta_o, kind):
    Ts = 0.02
    mdl = linearize(theta_o, Ts, kind, P)
    assert mdl.kind is kind and mdl.theta_o == theta_o and mdl.Ts == Ts
    Xo = np.array([0.0, 0.0, theta_o, 0.0])
    Af, Bf = fd_jacobians(Xo, np.zeros(3), P)
    np.testing.assert_allclose(mdl.A, Af, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(mdl.B, Bf, rtol=1e-6, atol=1e-6)
    drift = {ModelKind.AFFINE: lagrange(Xo, np.zeros(3), P) - Af @ Xo, ModelKind.PAPER: np.zeros(4),
             ModelKind.DELTA: -Af @ Xo}[kind]
    np.testing.assert_allclose(mdl.c, drift, rtol=1e-6, atol=1e-6)
    # ZOH: one held step of the continuous model, integrated numerically
    X0, U = np.array([0.3, -0.2, theta_o + 0.05, 0.4]), np.array([7.0, 0.5, -1.0])
    sol = solve_ivp(lambda t, x: Af @ x + Bf @ U + drift, (0.0, Ts), X0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mdl.Ad @ X0 + mdl.Bd @ U + mdl.cd, sol.y[:, -1], rtol=1e-6, atol=1e-8)


def test_model_bank_and_controllers_carry_the_parameters():
    Ts = 0.02
    bank = model_bank(Ts, p=P)
    for th, mdl in zip(OPERATING_ANGLES, bank):
        np.testing.assert_array_equal(mdl.A, linearize(th, Ts, p=P).A)
    assert not np.allclose(bank[3].A, linearize(0.0, Ts).A)
    for sched in (build_gsmpc(p=P), build_single(p=P)):
        np.testing.assert_array_equal(sched.controllers[-1].model.A,
                                      linearize(sched.points[-1], Ts, p=P).A)
    ctrl = Controller(p=P)
    np.testing.assert_array_equal(ctrl.schedule.controllers[3].model.A, linearize(0.0, Ts, p=P).A)


def test_ode_plant_integrates_the_given_parameters():
    plant = OdePlant(params=P)
    X0, U = np.array([0.0, 0.5, 0.3, -0.2]), (5.0, 0.3, -0.4)
    plant.reset(X0)
    for _ in range(200):
        X = plant.step(*U)
    sol = solve_ivp(lambda t, x: lagrange(x, U, P), (0.0, 200 * plant.dt), X0, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(X, sol.y[:, -1], rtol=1e-8, atol=1e-9)
    assert make_plant("ode", P).params == P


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


def test_mujoco_and_ode_agree_open_loop_at_other_parameters():
    mj, ode = MujocoPlant(params=P), OdePlant(params=P)
    X0 = np.array([0.0, 0.0, 0.1, 0.0])
    mj.reset(X0), ode.reset(X0)
    for k in range(1000):  # 1 s, the pole falling through large angles
        u = 10.0 * np.cos(0.005 * k)
        xm, xo = mj.step(u, 0.2, 0.1), ode.step(u, 0.2, 0.1)
    np.testing.assert_allclose(xm, xo, rtol=1e-5, atol=1e-5)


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


# -- the plants' own edges ---------------------------------------------------------------------------

def test_ode_plant_step_size_and_initial_state():
    assert OdePlant(dt=0.002).dt == 0.002 and OdePlant().dt == 0.001  # default: the MJCF's timestep
    for bad in (0.0, -0.001):
        with pytest.raises(ValueError, match=r"plant step dt must be > 0 \[s\], got "):
            OdePlant(dt=bad)
    fresh = OdePlant().state
    assert fresh.shape == (4,) and fresh.dtype == float and not fresh.any()
    assert OdePlant().reset([0, 0, 1, 0]).dtype == float


@pytest.mark.parametrize("cls", [OdePlant, MujocoPlant])
def test_step_without_disturbances_means_none(cls):
    a, b = cls(params=P), cls(params=P)
    X0 = np.array([0.0, 0.0, 0.1, 0.0])
    a.reset(X0), b.reset(X0)
    for _ in range(50):
        xa, xb = a.step(3.0), b.step(3.0, 0.0, 0.0)
    np.testing.assert_array_equal(xa, xb)
    assert a.params == P
