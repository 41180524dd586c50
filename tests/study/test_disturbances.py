"""The disturbance shapes and the seeding."""

import numpy as np
import pytest

from gsmpc.study.disturbances import GAUSS_HOLD, PULSE_F_CART, PULSE_F_M, HeldGaussian, TriangularPulse, Zero
from gsmpc.study.scenarios import get_scenario


@pytest.mark.parametrize(
    "t, value",
    [(0.0, 0.0), (7.999, 0.0), (8.0, 0.0), (8.25, 1.0), (8.5, 2.0), (8.75, 1.0), (9.0, 0.0), (9.5, 0.0), (15.5, 0.0)],
)
def test_pole_pulse(t, value):
    assert PULSE_F_M(t) == pytest.approx(value, abs=1e-12)


@pytest.mark.parametrize(
    "t, value",
    [(8.5, 0.0), (15.0, 0.0), (15.25, 1.5), (15.5, 3.0), (15.75, 1.5), (16.0, 0.0), (20.0, 0.0)],
)
def test_cart_pulse(t, value):
    assert PULSE_F_CART(t) == pytest.approx(value, abs=1e-12)


def test_pulse_is_vectorised_and_validated():
    t = np.array([8.25, 8.5, 15.5])
    np.testing.assert_allclose(PULSE_F_M(t), [1.0, 2.0, 0.0])
    with pytest.raises(ValueError, match="t_start < t_peak < t_end"):
        TriangularPulse(9.0, 8.5, 10.0, 1.0)


def test_same_seed_same_noise_bit_for_bit():
    a = HeldGaussian(0.5, seed=7, duration=31.0)
    b = HeldGaussian(0.5, seed=7, duration=31.0)
    t = np.arange(0, 30, 0.001)
    assert np.array_equal(a(t), b(t))
    assert not np.array_equal(a(t), HeldGaussian(0.5, seed=8, duration=31.0)(t))


def test_noise_is_held_and_has_the_asked_sigma():
    n = HeldGaussian(1.0, hold=GAUSS_HOLD, seed=0, duration=600.0)
    t = np.arange(0, 600, 0.001)
    v = n(t)
    # held: constant over each 10 ms (10 physics steps), changing at the boundaries
    blocks = v.reshape(-1, 10)
    assert np.all(blocks == blocks[:, :1])
    assert np.mean(blocks[1:, 0] != blocks[:-1, 0]) > 0.99
    assert abs(np.std(blocks[:, 0]) - 1.0) < 0.03 and abs(np.mean(blocks[:, 0])) < 0.03


def test_scenario_noise_streams():
    sc = get_scenario("gauss_xd20")
    t = np.arange(0, 30, 0.001)
    fm_b, fM_b = sc.disturbances("B")
    fm_d, fM_d = sc.disturbances("D")
    fm_c, fM_c = sc.disturbances("C")
    assert isinstance(fM_b, Zero) and isinstance(fm_c, Zero)
    assert np.array_equal(fm_b(t), fm_d(t))  # case B's f_m is case D's f_m
    assert np.array_equal(fM_c(t), fM_d(t))
    assert abs(np.corrcoef(fm_d(t[::10]), fM_d(t[::10]))[0, 1]) < 0.05  # independent streams
    assert np.std(fm_d(t)) == pytest.approx(0.5, rel=0.05) and np.std(fM_d(t)) == pytest.approx(1.0, rel=0.05)
    # --seed changes both
    assert not np.array_equal(sc.disturbances("D", seed=1)[0](t), fm_d(t))


def test_bad_noise_settings():
    with pytest.raises(ValueError, match="sigma"):
        HeldGaussian(-1.0)
    with pytest.raises(ValueError, match="hold"):
        HeldGaussian(1.0, hold=0.0)
    with pytest.raises(ValueError, match="seed"):
        HeldGaussian(1.0, seed=-2)


def test_mean_is_the_noise_free_value():
    from gsmpc.study.disturbances import HeldGaussian, Step, TriangularPulse, Zero
    step = Step(1.5, 5.0, "f_m")
    assert step.mean(4.99) == 0.0 and step.mean(5.0) == 1.5 and step.mean(30.0) == 1.5
    pulse = TriangularPulse(8.0, 8.5, 9.0, 2.0, "f_m")
    assert pulse.mean(8.25) == pytest.approx(1.0) and pulse.mean(30.0) == 0.0
    noise = HeldGaussian(0.5, 0.01, seed=0, duration=30.0, name="f_m")
    assert noise(29.995) != 0.0 and noise.mean(29.995) == 0.0  # zero-mean noise
    assert Zero("f_m").mean(3.0) == 0.0


def test_the_base_kind_says_nothing_of_its_own():
    from gsmpc.study.disturbances import Disturbance

    class Custom(Disturbance):
        def __call__(self, t):
            return np.full_like(np.asarray(t, dtype=float), 0.5)

    c = Custom()
    assert c.events() == [] and c.window() is None and c.active and c.describe() == "Custom"
    assert c.mean(3.0) == 0.5  # not noise: its own value
    with pytest.raises(NotImplementedError):
        Disturbance()(0.0)
