"""Generated affine maps (gsmpc/control/affine.py) against NumPy's products."""

import math

import numpy as np
import pytest

from gsmpc.control.affine import affine_function, correction_function


@pytest.mark.parametrize("seed", range(5))
def test_affine_function_is_the_matrix_product(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(6, 7))
    A[rng.random(A.shape) < 0.3] = 0.0  # zeros are dropped from the source
    b = rng.normal(size=6)
    b[2] = 0.0
    f = affine_function(A, b)
    for _ in range(20):
        v = rng.normal(size=7) * 10
        got = f(*v.tolist())
        assert isinstance(got, tuple) and len(got) == 6 and all(type(g) is float for g in got)
        np.testing.assert_allclose(got, A @ v + b, rtol=1e-14, atol=1e-14)
    assert affine_function(A)(*([1.0] * 7)) == pytest.approx(tuple(A.sum(axis=1)), rel=1e-14)


def test_a_zero_row_and_a_one_by_one_map():
    f = affine_function(np.array([[0.0, 0.0], [2.0, -3.0]]), [0.0, 0.5])
    assert f(1.0, 1.0) == (0.0, -0.5)
    assert affine_function([[4.0]])(2.5) == (10.0,)
    assert affine_function([[1.0, 0.0]], [7.0])(3.0, 99.0) == (10.0,)  # a unit coefficient as such


def test_correction_is_the_innovation_update():
    rng = np.random.default_rng(7)
    L = rng.normal(size=(6, 2))
    idx = [0, 2]
    f = correction_function(L, idx)
    for _ in range(20):
        z, y = rng.normal(size=6), rng.normal(size=2)
        np.testing.assert_allclose(f(*z.tolist(), *y.tolist()), z + L @ (y - z[idx]), rtol=1e-13, atol=1e-14)
    full = correction_function(np.eye(6)[:, :4] * 0.5, [0, 1, 2, 3])
    assert full(*[2.0] * 6, *[4.0] * 4) == (3.0, 3.0, 3.0, 3.0, 2.0, 2.0)


@pytest.mark.parametrize("args, message", [
    ((np.zeros(3),), "needs a matrix"),
    ((np.zeros((2, 2)), np.zeros(3)), "b must have 2 entries, got 3"),
    ((np.array([[math.nan]]),), "must be finite"),
    ((np.zeros((2, 2)), [math.inf, 0.0]), "must be finite"),
])
def test_affine_function_refuses_what_it_cannot_write(args, message):
    with pytest.raises(ValueError, match=message):
        affine_function(*args)


def test_correction_function_refuses_bad_measured_entries_and_gains():
    with pytest.raises(ValueError, match="2 measured entries of 0..5 needed, got \\[0\\]"):
        correction_function(np.zeros((6, 2)), [0])
    with pytest.raises(ValueError, match="needed, got \\[0, 6\\]"):
        correction_function(np.zeros((6, 2)), [0, 6])
    with pytest.raises(ValueError, match="the gain must be finite"):
        correction_function(np.full((6, 1), math.nan), [0])


def test_the_generated_function_says_what_it_is():
    assert "A 2 x 3" in affine_function(np.ones((2, 3))).__doc__
    assert "L 6 x 2" in correction_function(np.ones((6, 2)), [0, 2]).__doc__
