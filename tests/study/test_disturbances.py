"""The disturbance shapes and the seeding; their timing: noise sample k holds on [k*hold, (k+1)*hold),
the span guard, the paper's constants."""

import numpy as np
import pytest

from gsmpc.study import disturbances as dist
from gsmpc.study.disturbances import (DEFAULT_SEED, DISTURBANCES, GAUSS_HOLD, GAUSS_SIGMA_CART, GAUSS_SIGMA_M,
                                      PULSE_F_CART, PULSE_F_M, DisturbanceSpec, HeldGaussian, Step, TriangularPulse,
                                      Zero)
from gsmpc.study.scenarios import SCENARIOS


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


DT = 0.001  # [s] the physics step
T30 = np.arange(30000) * DT  # every physics step of a 30 s case, computed as the loop does


# -- held noise: which sample, when ---------------------------------------------------------------

def test_noise_samples_are_the_seeded_stream():
    n = HeldGaussian(0.7, hold=0.01, seed=5, duration=2.0, stream=1)
    expected = 0.7 * np.random.default_rng([5, 1]).standard_normal(len(n.samples))
    np.testing.assert_array_equal(n.samples, expected)
    assert len(n.samples) == int(np.ceil(2.0 / 0.01)) + 2


@pytest.mark.parametrize("hold", [0.01, 0.02, 0.003])
def test_sample_k_holds_on_its_interval(hold):
    n = HeldGaussian(1.0, hold=hold, seed=3, duration=10.0)
    for k in (0, 1, 2, 7, 99, 400):
        assert n(k * hold) == n.samples[k]  # the start of its interval
        assert n(k * hold + 0.5 * hold) == n.samples[k]
        assert n((k + 1) * hold - 1e-7) == n.samples[k]  # just before the next
        assert n((k + 1) * hold) == n.samples[k + 1]  # the next starts exactly on time


def test_sample_k_at_the_physics_steps_of_the_loop():
    n = HeldGaussian(1.0, hold=0.01, seed=0, duration=31.0)
    v = n(T30)  # t = i * dt: i = 10 k lands on k * hold up to rounding, the guard keeps it there
    np.testing.assert_array_equal(v, np.repeat(n.samples[:3000], 10))


def test_scalar_and_vector_calls_agree():
    n = HeldGaussian(1.0, duration=1.0)
    t = np.array([0.0, 0.015, 0.5])
    assert n(t).tolist() == [n(x) for x in t]
    assert isinstance(n(0.3), float)


def test_the_span_guard():
    n = HeldGaussian(1.0, hold=0.01, duration=1.0)
    last = len(n.samples) - 1
    assert n(last * 0.01) == n.samples[last]  # the last sample is usable
    for t in (len(n.samples) * 0.01, 5.0):  # the first instant without a sample, and beyond
        with pytest.raises(ValueError, match=r"outside the noise's span \[0, 1\] s"):
            n(t)
    for t in (-0.005, -0.01, -1.0):  # before 0: no wrap-around to the last samples
        with pytest.raises(ValueError, match="outside"):
            n(t)
    with pytest.raises(ValueError, match="outside"):
        n(np.array([0.0, 0.5, 99.0]))
    assert n(-1e-12) == n.samples[0]  # rounding just below 0 is still sample 0


def test_noise_validation_edges():
    assert HeldGaussian(0.0, duration=1.0)(0.5) == 0.0  # sigma 0 is allowed: no noise
    assert HeldGaussian(1.0, seed=0, duration=1.0).seed == 0
    for bad in (dict(sigma=float("nan")), dict(sigma=float("inf")), dict(sigma=-1e-12)):
        with pytest.raises(ValueError, match="sigma"):
            HeldGaussian(**bad)
    for hold in (-0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="hold"):
            HeldGaussian(1.0, hold=hold)
    for seed in (True, 1.5, -1):
        with pytest.raises(ValueError, match="seed"):
            HeldGaussian(1.0, seed=seed)


# -- the other kinds at their edges --------------------------------------------------------------

def test_step_starts_on_time():
    s = Step(2.5, 10.0)
    assert s(10.0 - 1e-6) == 0.0 and s(10.0) == 2.5 and s(29.999) == 2.5
    np.testing.assert_array_equal(s(np.array([0.0, 9.99, 10.0, 20.0])), [0.0, 0.0, 2.5, 2.5])
    assert Step(-1.0)(0.0) == -1.0  # t_start defaults to 0: on from the first step
    assert s(np.arange(10000, 10003) * DT).tolist() == [2.5, 2.5, 2.5]  # 10 s as i * dt
    assert s.window() is None and s.active and not s.noise
    for bad in ((float("nan"), 0.0), (1.0, -1.0), (1.0, float("inf"))):
        with pytest.raises(ValueError, match="step"):
            Step(*bad)


def test_pulse_edges():
    p = TriangularPulse(0.0, 0.5, 1.0, 4.0)  # starting at 0 is allowed
    assert p(0.0) == 0.0 and p(0.25) == pytest.approx(2.0) and p(0.5) == 4.0 and p(1.0) == 0.0
    assert p(-1.0) == 0.0 and p(2.0) == 0.0
    assert p.window() == (0.0, 1.0) and not p.noise and p.active
    for bad in ((-0.1, 0.5, 1.0), (0.5, 0.5, 1.0), (0.0, 1.0, 1.0)):
        with pytest.raises(ValueError, match="pulse times"):
            TriangularPulse(*bad, 1.0)


def test_zero_is_zero_and_inactive():
    z = Zero("f_m")
    assert z(3.0) == 0.0 and z(np.arange(5.0)).tolist() == [0.0] * 5
    assert not z.active and z.window() is None and z.events() == [] and z.describe() == "no f_m"


def test_events_and_descriptions_name_the_times():
    assert PULSE_F_M.events() == [(8.0, "f_m pulse starts (peak 2 N at 8.5 s)"), (9.0, "f_m pulse ends")]
    assert Step(2.0, 4.0, "f_M").events() == [(4.0, "f_M constant push 2 N from 4 s")]
    n = HeldGaussian(0.5, hold=0.01, seed=3, duration=1.0, name="f_m")
    assert n.events() == [(0.0, "f_m Gaussian noise on (sigma 0.5 N, hold 10 ms, seed 3)")]
    assert n.describe() == "f_m Gaussian noise sigma 0.5 N held 10 ms"
    assert PULSE_F_CART.describe() == "f_M triangular pulse 3 N at 15-16 s"


def test_spec_build_fills_defaults_and_uses_its_stream():
    spec = DisturbanceSpec("gauss", (("sigma", 2.0),))
    n = spec.build("f_M", seed=4, stream=1, span=3.0)
    assert n.hold == GAUSS_HOLD and n.name == "f_M" and n.sigma == 2.0
    np.testing.assert_array_equal(n.samples, HeldGaussian(2.0, GAUSS_HOLD, 4, 3.0, stream=1).samples)
    assert not np.array_equal(n.samples, spec.build("f_M", 4, 0, 3.0).samples)
    assert len(n.samples) == int(np.ceil(3.0 / GAUSS_HOLD)) + 2  # the span asked for
    st = DisturbanceSpec("step", (("value", 3.0),)).build("f_m", 0, 0, 1.0)
    assert st == Step(3.0, 0.0, "f_m")
    assert DisturbanceSpec().build("f_m", 0, 0, 1.0) == Zero("f_m")
    assert DisturbanceSpec("gauss", (("sigma", 1.0),)).noise and not DisturbanceSpec("pulse").noise


def test_the_registry_names_the_kinds():
    assert {k: DISTURBANCES.load(k) for k in DISTURBANCES} == {"none": Zero, "pulse": TriangularPulse, "gauss": HeldGaussian, "step": Step}


# -- the named constants against their documented sources ------------------------------------------

def test_constants_are_the_papers_and_specs():
    # the paper's pulses, Simulations I: f_m 2 N peaking at 8.5 s, f_M 3 N peaking at 15.5 s
    assert PULSE_F_M == TriangularPulse(8.0, 8.5, 9.0, 2.0, "f_m")
    assert PULSE_F_CART == TriangularPulse(15.0, 15.5, 16.0, 3.0, "f_M")
    # the default noise (docs/conventions.md §5)
    assert (GAUSS_SIGMA_M, GAUSS_SIGMA_CART, GAUSS_HOLD, DEFAULT_SEED) == (0.5, 1.0, 0.01, 0)
    assert HeldGaussian.KEYS["hold"] == ("s", GAUSS_HOLD)
    assert HeldGaussian(1.0).seed == DEFAULT_SEED
    # and paper.toml gives the same values
    for name in ("pulse_xd1", "pulse_xd20", "pulse_xd40"):
        f_m, f_M = SCENARIOS[name].disturbances("D")
        assert f_m == PULSE_F_M and f_M == PULSE_F_CART
    for name in ("gauss_xd1", "gauss_xd20", "gauss_xd40"):
        f_m, f_M = SCENARIOS[name].disturbances("D")
        assert (f_m.sigma, f_M.sigma, f_m.hold, f_M.hold) == (GAUSS_SIGMA_M, GAUSS_SIGMA_CART, GAUSS_HOLD, GAUSS_HOLD)
        assert f_m.seed == f_M.seed == DEFAULT_SEED


def test_module_names_what_it_exports():
    for name in dist.__all__:
        assert hasattr(dist, name)


def test_scalar_time_gives_a_python_float_and_arrays_give_float_arrays():
    kinds = [Zero("f_m"), TriangularPulse(1.0, 2.0, 3.0, 4.0), HeldGaussian(1.0, duration=5.0), Step(2.0, 1.0)]
    for d in kinds:
        assert type(d(1.5)) is float, d
        v = d(np.arange(4))  # integer times
        assert isinstance(v, np.ndarray) and v.dtype == float and v.shape == (4,), d
    assert Step(2.0, 1.0)(np.arange(4)).tolist() == [0.0, 2.0, 2.0, 2.0]


def test_step_tolerance_is_inclusive():
    assert Step(2.5, 10.0)(10.0 - 1e-9) == 2.5  # k * dt rounding just below t_start still pushes


def test_noise_defaults():
    n = HeldGaussian(1.0, seed=4)
    assert n.name == "f" and n.hold == GAUSS_HOLD
    assert len(n.samples) == int(np.ceil(60.0 / GAUSS_HOLD)) + 2  # a 60 s span by default
    np.testing.assert_array_equal(n.samples, np.random.default_rng([4, 0]).standard_normal(len(n.samples)))


def test_unnamed_disturbances_are_called_f():
    assert Zero().describe() == "no f"
    assert TriangularPulse(0.0, 1.0, 2.0, 3.0).events()[1] == (2.0, "f pulse ends")
    assert Step(1.0).events() == [(0.0, "f constant push 1 N from 0 s")]
