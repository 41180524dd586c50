"""Eq. 14: its equilibria, the analytic Jacobians (eqs. 22-25), the rest angle, bad shapes; and eq. 14
and its Jacobians at parameters other than Table 1's, against the model derived from the Lagrangian
(tests/lagrangian.py)."""

import math

import numpy as np
import pytest

from gsmpc.model.dynamics import f, jacobians, jacobians_along, rest_angle
from gsmpc.model.params import PARAMS

from lagrangian import P, fd_jacobians, lagrange, points, random_points




def test_upright_and_hanging_are_equilibria():
    for th in (0.0, np.pi):
        np.testing.assert_allclose(f([3.0, 0, th, 0], [0, 0, 0]), 0, atol=1e-12)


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


def test_jacobians_against_finite_differences_at_other_parameters(rng):
    for X, U in zip(*points(rng, 100)):
        A, B = jacobians(X, U, P)
        Af, Bf = fd_jacobians(X, U, P)
        np.testing.assert_allclose(A, Af, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B, Bf, rtol=1e-6, atol=1e-6)


def test_jacobians_along_are_jacobians_at_each_point():
    rng = np.random.default_rng(3)
    X = rng.uniform([-5, -8, -3, -6], [5, 8, 3, 6], (7, 4))
    U = rng.uniform(-50, 50, (7, 3))
    A, B = jacobians_along(X, U)
    assert A.shape == (7, 4, 4) and B.shape == (7, 4, 3)
    for k in range(7):
        Ak, Bk = jacobians(X[k], U[k])
        np.testing.assert_array_equal(A[k], Ak)  # the same arithmetic, point by point
        np.testing.assert_array_equal(B[k], Bk)
    with pytest.raises(ValueError, match=r"needs X \(n, 4\) and U \(n, 3\)"):
        jacobians_along(X[0], U[0])
