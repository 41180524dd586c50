"""Generated affine maps (gsmpc/control/affine.py) against NumPy's products."""

import math

import numpy as np
import pytest

from gsmpc.control.affine import affine_function, correction_function, filter_function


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
    doc = filter_function(np.ones((6, 7)), np.zeros(6), np.ones((6, 4)), [0, 1, 2, 3], 2, (-1.0, 0.5)).__doc__
    assert "A 6 x 7, L 6 x 4" in doc and "z[2] is in (-1.0, 0.5)" in doc


def test_filter_is_the_prediction_then_the_correction_bit_for_bit_inside_its_region():
    rng = np.random.default_rng(11)
    A, b, L = rng.normal(size=(6, 7)), rng.normal(size=6), rng.normal(size=(6, 4))
    idx = [0, 1, 2, 3]
    predict, correct = affine_function(A, b), correction_function(L, idx)
    f = filter_function(A, b, L, idx, 2, (-0.5, 0.5))
    inside = outside = 0
    for _ in range(200):
        v, y = (rng.normal(size=7) * 0.3).tolist(), rng.normal(size=4).tolist()
        zp = predict(*v)
        got = f(*v, *y)
        if -0.5 < zp[2] < 0.5:
            assert got == correct(*zp, *y)  # the same floats, not merely close
            inside += 1
        else:
            assert got is None
            outside += 1
    assert inside > 20 and outside > 20


def test_a_filter_region_is_open_and_may_be_unbounded_on_either_side():
    A = np.zeros((3, 1))
    A[1, 0] = 1.0  # z = [0, v, 0]: the region's entry is z[1] = v
    L = np.ones((3, 1))
    f = filter_function(A, np.zeros(3), L, [0], 1, (0.0, 1.0))
    assert f(0.0, 2.0) is None and f(1.0, 2.0) is None  # both ends are outside
    assert f(0.5, 2.0) == (2.0, 2.5, 2.0)
    assert f(math.nan, 2.0) is None
    below = filter_function(A, np.zeros(3), L, [0], 1, (-math.inf, 1.0))
    assert below(-1e300, 0.0) == (0.0, -1e300, 0.0) and below(1.0, 0.0) is None
    above = filter_function(A, np.zeros(3), L, [0], 1, (0.0, math.inf))
    assert above(1e300, 0.0) == (0.0, 1e300, 0.0) and above(0.0, 0.0) is None
    anywhere = filter_function(A, np.zeros(3), L, [0], 1, (-math.inf, math.inf))
    assert anywhere(7.0, 1.0) == (1.0, 8.0, 1.0) and anywhere(math.nan, 1.0) is None


@pytest.mark.parametrize("args, message", [
    ((np.zeros((6, 7)), np.zeros(6), np.zeros((5, 4)), [0, 1, 2, 3], 2, (0, 1)), "an m x n matrix and an m x k gain"),
    ((np.zeros((6, 7)), np.zeros(5), np.zeros((6, 4)), [0, 1, 2, 3], 2, (0, 1)), "b of 6 entries"),
    ((np.zeros((6, 7)), np.zeros(6), np.zeros((6, 4)), [0, 1, 2], 2, (0, 1)), "4 measured entries"),
    ((np.zeros((6, 7)), np.zeros(6), np.zeros((6, 4)), [0, 1, 2, 6], 2, (0, 1)), "got 6, \\[0, 1, 2, 6\\], 2"),
    ((np.zeros((6, 7)), np.zeros(6), np.zeros((6, 4)), [0, 1, 2, 3], 6, (0, 1)), "among 0..5"),
    ((np.zeros((6, 7)), np.zeros(6), np.full((6, 4), math.inf), [0, 1, 2, 3], 2, (0, 1)), "must be finite"),
    ((np.zeros((6, 7)), np.full(6, math.nan), np.zeros((6, 4)), [0, 1, 2, 3], 2, (0, 1)), "must be finite"),
    ((np.zeros((6, 7)), np.zeros(6), np.zeros((6, 4)), [0, 1, 2, 3], 2, (1, 1)), "an interval lo < hi"),
])
def test_filter_function_refuses_what_it_cannot_write(args, message):
    with pytest.raises(ValueError, match=message):
        filter_function(*args)


def test_the_generated_functions_are_named_and_an_offset_of_one_is_kept():
    assert affine_function(np.ones((1, 1))).__name__ == "affine"
    assert correction_function(np.ones((2, 1)), [0]).__name__ == "correct"
    assert filter_function(np.ones((3, 1)), np.zeros(3), np.ones((3, 1)), [0], 2, (-1.0, 1.0)).__name__ == "filter"
    assert affine_function([[2.0]], [1.0])(3.0) == (7.0,)  # an offset of exactly 1 is written out
    assert affine_function([[1.0]], [-0.5])(2.0) == (1.5,)


def test_a_filter_region_may_be_on_the_first_entry():
    f = filter_function(np.eye(2), np.zeros(2), np.zeros((2, 1)), [1], 0, (0.0, 1.0))
    assert f(0.5, 3.0, 9.0) == (0.5, 3.0) and f(1.5, 3.0, 9.0) is None


@pytest.mark.parametrize("args, message", [
    ((np.zeros(7), np.zeros(6), np.zeros((6, 4)), [0, 1, 2, 3], 2, (0, 1)),
     "^filter_function needs an m x n matrix and an m x k gain, got \\(7,\\) and \\(6, 4\\)$"),
    ((np.zeros((6, 7)), np.zeros(6), np.full((6, 4), math.nan), [0, 1, 2, 3], 2, (0, 1)),
     "^filter_function: the matrix, the offset and the gain must be finite$"),
])
def test_filter_function_says_exactly_what_is_wrong(args, message):
    with pytest.raises(ValueError, match=message):
        filter_function(*args)


def test_the_other_maps_say_exactly_what_is_wrong():
    with pytest.raises(ValueError, match="^affine_function: the matrix and the offset must be finite$"):
        affine_function(np.array([[math.inf]]))
    with pytest.raises(ValueError, match="^correction_function: the gain must be finite$"):
        correction_function(np.full((2, 1), math.nan), [0])


def test_an_offset_as_a_column_is_taken_as_a_vector():
    A = np.array([[1.0, 2.0], [0.0, 3.0]])
    b = np.array([[0.5], [-1.0]])  # 2 x 1
    assert affine_function(A, b)(1.0, 1.0) == (3.5, 2.0)
    f = filter_function(A, b, np.zeros((2, 1)), [0], 1, (-10.0, 10.0))
    assert f(1.0, 1.0, 0.0) == (3.5, 2.0)


def test_a_vector_for_the_matrix_is_refused_even_of_the_gains_length():
    with pytest.raises(ValueError, match="^filter_function needs an m x n matrix and an m x k gain, got \\(6,\\) and \\(6, 4\\)$"):
        filter_function(np.zeros(6), np.zeros(6), np.zeros((6, 4)), [0, 1, 2, 3], 2, (0, 1))
