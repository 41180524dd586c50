"""Eq. 14 against MuJoCo, the sign conventions, and the analytic Jacobians (eqs. 22-25)."""

import math

import numpy as np
import pytest

from gsmpc.model.dynamics import f, jacobians, rest_angle

LO = np.array([-50.0, -15.0, -np.pi, -20.0])
HI = -LO


def random_points(rng, n):
    X = rng.uniform(LO, HI, size=(n, 4))
    U = np.column_stack([rng.uniform(-100, 100, n), rng.uniform(-10, 10, n), rng.uniform(-10, 10, n)])
    return X, U


def test_mujoco_qacc_matches_eq14(mujoco_plant, rng):
    X, U = random_points(rng, 1000)
    err = max(np.abs(mujoco_plant.accelerations(x, u) - f(x, u)[[1, 3]]).max() for x, u in zip(X, U))
    assert err <= 1e-5


def test_upright_and_hanging_are_equilibria():
    for th in (0.0, np.pi):
        np.testing.assert_allclose(f([3.0, 0, th, 0], [0, 0, 0]), 0, atol=1e-12)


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


def test_jacobians_against_central_differences(rng):
    X, U = random_points(rng, 200)
    worst = 0.0
    for x, u in zip(X, U):
        A, B = jacobians(x, u)
        for M, arg, n in ((A, 0, 4), (B, 1, 3)):
            for k in range(n):
                h = 1e-6 * max(1.0, abs((x, u)[arg][k]))
                up, dn = [x.copy(), u.copy()], [x.copy(), u.copy()]
                up[arg][k] += h
                dn[arg][k] -= h
                fd = (f(*up) - f(*dn)) / (2 * h)
                scale = max(1.0, np.abs(fd).max())
                worst = max(worst, np.abs(M[:, k] - fd).max() / scale)
    assert worst <= 1e-6


def test_spec_check_values():
    A, B = jacobians(np.zeros(4), np.zeros(3))
    np.testing.assert_allclose(A, [[0, 1, 0, 0], [0, -10, 9.81, 0], [0, 0, 0, 1], [0, -20, 39.24, 0]], atol=1e-12)
    np.testing.assert_allclose(B[:, 0], [0, 1, 0, 2], atol=1e-12)
    X = np.array([0, 0, np.pi / 6, 0])
    A, B = jacobians(X, np.zeros(3))
    np.testing.assert_allclose(A[1], [0, -8, 1.5696, 0], atol=1e-4)
    np.testing.assert_allclose(A[3], [0, -13.8564, 16.3118, 0], atol=1e-4)
    np.testing.assert_allclose(f(X, np.zeros(3)), [0, 3.3983, 0, 15.696], atol=1e-4)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="state X"):
        f([0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="input U"):
        jacobians(np.zeros(4), [0, 0])



@pytest.mark.parametrize("f_m", [1.0, -2.5, 0.0])
def test_the_rest_angle_is_an_equilibrium_of_eq14(f_m):
    from gsmpc.model.params import Params
    for p in (Params(), Params(M=2.0, m=0.4, l=0.8)):
        th = rest_angle(f_m, p)
        assert math.tan(th) == pytest.approx(-f_m / (p.m * p.g), abs=1e-15)
        for f_M in (0.0, 3.0):
            X = np.array([0.7, 0.0, th, 0.0])
            assert np.allclose(f(X, [f_m + f_M, f_m, f_M], p), 0.0, atol=1e-12)  # u = f_m + f_M holds it
        if f_m:
            assert np.sign(th) == -np.sign(f_m)  # the pole leans into the push
    assert math.degrees(rest_angle(1.0)) == pytest.approx(-5.82, abs=0.005)  # Table 1's pole, 1 N
