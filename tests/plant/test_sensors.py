"""The sensors (plant/sensors.py): quantization, noise, delay; and at their edges: the settings'
checks and messages, variances, the delay's rounding tolerance, the dict form, and readings
quantized, noised (from stream ``SENSOR_STREAM`` of the case's seed) and delayed exactly as
documented."""

import math

import numpy as np
import pytest

from gsmpc.plant.sensors import ENCODERS, FULL_STATE, Sensor, SensorSettings, quantize
from gsmpc.study.disturbances import HeldGaussian


ENC = SensorSettings(measure=ENCODERS, x_resolution=1e-4, theta_resolution=2 * math.pi / 4096)


def test_quantize_rounds_to_whole_counts(rng):
    v = rng.uniform(-2, 2, 1000)
    q = quantize(v, 1e-3)
    counts = q / 1e-3
    assert np.allclose(counts, np.round(counts), atol=1e-9)  # whole counts
    assert np.max(np.abs(q - v)) <= 0.5e-3 + 1e-12  # within half a count of the truth
    assert np.max(np.abs(q - v)) > 0.4e-3  # ... and it does round
    assert np.array_equal(quantize(v, 0.0), v)  # 0: untouched
    both = quantize([0.123456, 0.123456], [0.01, 0.0])
    assert both[0] == pytest.approx(0.12) and both[1] == 0.123456


def test_exact_sensor_returns_the_state_itself():
    X = np.array([0.1, 0.2, 0.3, 0.4])
    assert Sensor().read(X) is X
    assert SensorSettings().exact and not ENC.exact


def test_encoder_reading_is_x_and_theta_in_counts():
    s = Sensor(ENC, Ts=0.02)
    y = s.read(np.array([0.123456, 5.0, 0.0123456, -3.0]))
    assert y.shape == (2,)
    assert y[0] == pytest.approx(0.1235) and abs(y[0] - 0.123456) <= 0.5e-4
    assert abs(y[1] - 0.0123456) <= math.pi / 4096 and (y[1] / (2 * math.pi / 4096)) == pytest.approx(
        round(y[1] / (2 * math.pi / 4096)))


def test_delay_returns_the_reading_n_periods_old():
    s = Sensor(SensorSettings(measure=ENCODERS, delay=0.06), Ts=0.02)
    assert s.n_delay == 3
    xs = [np.array([float(k), 0.0, 0.01 * k, 0.0]) for k in range(10)]
    got = [s.read(X)[0] for X in xs]
    assert got == [0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]  # the line starts full with X0
    s.reset()
    assert s.read(xs[5])[0] == 5.0  # a new run starts a new line


def test_delay_must_be_whole_periods():
    with pytest.raises(ValueError, match="whole number of control periods"):
        Sensor(SensorSettings(delay=0.03), Ts=0.02)


def test_noise_is_seeded_white_and_of_its_own_stream():
    st = SensorSettings(measure=ENCODERS, x_sigma=1e-3, theta_sigma=2e-3)
    X = np.zeros(4)
    a = np.array([Sensor(st, 0.02, seed=7).read(X) for _ in range(1)])
    s1, s2 = Sensor(st, 0.02, seed=7), Sensor(st, 0.02, seed=7)
    r1 = np.array([s1.read(X) for _ in range(4000)])
    r2 = np.array([s2.read(X) for _ in range(4000)])
    assert np.array_equal(r1, r2) and np.array_equal(a[0], r1[0])  # the same seed, the same readings
    assert np.std(r1[:, 0]) == pytest.approx(1e-3, rel=0.05)
    assert np.std(r1[:, 1]) == pytest.approx(2e-3, rel=0.05)
    assert abs(np.corrcoef(r1[1:, 0], r1[:-1, 0])[0, 1]) < 0.05  # white
    s1.reset()
    assert np.array_equal(s1.read(X), r1[0])  # reset restarts the stream
    # the disturbances draw streams 0 and 1 of the same seed: the sensor's draws are not theirs
    fm = HeldGaussian(1.0, 0.01, seed=7, duration=1.0, stream=0).samples[:10]
    fM = HeldGaussian(1.0, 0.01, seed=7, duration=1.0, stream=1).samples[:10]
    z = r1[:10, 0] / 1e-3
    assert not np.allclose(z, fm) and not np.allclose(z, fM)


def test_variances_count_noise_and_quantization():
    st = SensorSettings(measure=ENCODERS, x_resolution=1e-3, x_sigma=2e-3)
    assert st.variances() == pytest.approx([4e-6 + 1e-6 / 12, 0.0])
    assert SensorSettings().variances().shape == (4,)


@pytest.mark.parametrize("key", ["x_resolution", "theta_resolution", "x_sigma", "theta_sigma"])
def test_any_noise_or_count_makes_a_sensor_noisy(key):
    assert SensorSettings(**{key: 1e-4}).noisy
    assert SensorSettings(measure=ENCODERS, **{key: 1e-4}).noisy


def test_exact_or_late_readings_are_not_noisy():
    assert not SensorSettings().noisy
    assert not SensorSettings(measure=ENCODERS, delay=0.02).noisy  # late but exact: the loop can rest


@pytest.mark.parametrize("kw, msg", [
    (dict(measure=("x",)), "sensor measure must be ['x', 'theta'] or the full state "
                           "['x', 'x_dot', 'theta', 'theta_dot'], got ['x']"),
    (dict(measure=("theta", "x")), "sensor measure must be ['x', 'theta'] or the full state "
                                   "['x', 'x_dot', 'theta', 'theta_dot'], got ['theta', 'x']"),
    (dict(x_resolution=-1e-6), "sensor x_resolution must be a finite number >= 0, got -1e-06"),
    (dict(theta_resolution=math.inf), "sensor theta_resolution must be a finite number >= 0, got inf"),
    (dict(x_sigma=math.nan), "sensor x_sigma must be a finite number >= 0, got nan"),
    (dict(theta_sigma=-0.1), "sensor theta_sigma must be a finite number >= 0, got -0.1"),
    (dict(delay=0.5 + 1e-9), "sensor delay must be in 0 .. 0.5 s, got 0.500000001"),
    (dict(delay=-0.02), "sensor delay must be in 0 .. 0.5 s, got -0.02"),
    (dict(delay=math.nan), "sensor delay must be in 0 .. 0.5 s, got nan"),
])
def test_bad_settings_are_named(kw, msg):
    with pytest.raises(ValueError) as e:
        SensorSettings(**kw)
    assert str(e.value) == msg


def test_settings_at_their_edges():
    st = SensorSettings(measure=["x", "theta"], x_resolution=0.0, theta_sigma=0.0, delay=0.5)
    assert st.measure == ENCODERS and type(st.measure) is tuple and st.delay_steps(0.02) == 25
    assert SensorSettings(measure=list(FULL_STATE)).exact  # a list of the full state is the default
    assert not SensorSettings(delay=0.02).exact and not SensorSettings(x_sigma=1e-9).exact
    assert SensorSettings().full and SensorSettings(delay=0.02).full and not st.full
    assert SensorSettings().indices == (0, 1, 2, 3) and st.indices == (0, 2)


def test_variances_of_both_encoders_and_of_the_full_state():
    st = SensorSettings(measure=ENCODERS, x_resolution=2e-3, x_sigma=1e-3, theta_resolution=3e-3,
                        theta_sigma=4e-3)
    assert st.variances() == pytest.approx([1e-6 + 4e-6 / 12, 16e-6 + 9e-6 / 12], rel=1e-12)
    full = SensorSettings(x_sigma=1e-3, theta_resolution=6e-3)
    assert full.variances() == pytest.approx([1e-6, 0.0, 36e-6 / 12, 0.0], rel=1e-12, abs=0.0)


def test_delay_steps_at_the_rounding_tolerance():
    st = SensorSettings(delay=0.04 + 5e-10)  # within 1e-9 s of two periods: two periods
    assert st.delay_steps(0.02) == 2 and SensorSettings(delay=0.0).delay_steps(0.02) == 0
    for off in (2e-9, -2e-9):
        with pytest.raises(ValueError) as e:
            SensorSettings(delay=0.04 + off).delay_steps(0.02)
        assert str(e.value) == (f"sensor delay {0.04 + off:g} s is not a whole number of control periods "
                                "(Ts = 0.02 s)")
    assert SensorSettings(delay=0.3).delay_steps(0.1) == 3 and SensorSettings(delay=0.5).delay_steps(0.25) == 2
    # a control period longer than a second: the tolerance is relative to it
    assert SensorSettings(delay=0.0).delay_steps(2.0) == 0


def test_settings_as_a_dict():
    st = SensorSettings(ENCODERS, 1e-4, 2e-3, 3e-3, 4e-3, 0.06)
    assert st.as_dict() == {"measure": ["x", "theta"], "x_resolution": 1e-4, "theta_resolution": 2e-3,
                            "x_sigma": 3e-3, "theta_sigma": 4e-3, "delay": 0.06}
    assert SensorSettings(**{**st.as_dict(), "measure": tuple(st.as_dict()["measure"])}) == st


def test_full_state_reading_quantizes_and_noises_only_the_positions():
    st = SensorSettings(x_resolution=0.01, theta_resolution=0.1)
    s = Sensor(st, Ts=0.02)
    y = s.read(np.array([0.123, 4.567, 0.26, -1.234]))
    np.testing.assert_allclose(y, [0.12, 4.567, 0.3, -1.234], rtol=0, atol=1e-12)
    noisy = Sensor(SensorSettings(x_sigma=1e-3), Ts=0.02, seed=4)
    r = np.array([noisy.read(np.zeros(4)) for _ in range(500)])
    assert np.all(r[:, 1:] == 0.0) and np.std(r[:, 0]) == pytest.approx(1e-3, rel=0.15)
    quiet = Sensor(SensorSettings(theta_sigma=2e-3), Ts=0.02, seed=4)
    r = np.array([quiet.read(np.zeros(4)) for _ in range(500)])
    assert np.all(r[:, [0, 1, 3]] == 0.0) and np.std(r[:, 2]) == pytest.approx(2e-3, rel=0.15)


def test_reset_with_a_seed_restarts_another_stream():
    st = SensorSettings(measure=ENCODERS, x_sigma=1e-3)
    s = Sensor(st, Ts=0.02, seed=1)
    first = [s.read(np.zeros(4)) for _ in range(3)]
    s.reset(seed=9)
    assert s.seed == 9
    again = [s.read(np.zeros(4)) for _ in range(3)]
    fresh = Sensor(st, Ts=0.02, seed=9)
    assert all(np.array_equal(a, fresh.read(np.zeros(4))) for a in again)
    assert not np.array_equal(first[0], again[0])
    s.reset()  # no seed: the current one again
    assert s.seed == 9 and np.array_equal(s.read(np.zeros(4)), again[0])


def test_delay_line_holds_n_plus_one_readings():
    s = Sensor(SensorSettings(measure=ENCODERS, delay=0.02), Ts=0.02)
    got = [s.read(np.array([float(k), 0.0, 0.0, 0.0]))[0] for k in range(1, 6)]
    assert got == [1.0, 1.0, 2.0, 3.0, 4.0]  # one period late; the first reading fills the line
    s0 = Sensor(SensorSettings(measure=ENCODERS, x_resolution=1e-3), Ts=0.02)  # no delay: this reading
    assert [s0.read(np.array([0.1 * k, 0, 0, 0]))[0] for k in range(3)] == pytest.approx([0.0, 0.1, 0.2])


def test_noise_is_stream_2_of_the_case_seed_added_per_quantity():
    """Reading k of a noisy sensor is the state plus sigma times draw k of the generator of
    [seed, SENSOR_STREAM] (the disturbances draw streams 0 and 1), one draw per quantity."""
    from gsmpc.plant.sensors import SENSOR_STREAM

    assert SENSOR_STREAM == 2
    st = SensorSettings(measure=ENCODERS, x_sigma=1e-3, theta_sigma=2e-3)
    X = np.array([0.5, 1.0, -0.1, 2.0])
    s = Sensor(st, Ts=0.02, seed=11)
    got = np.array([s.read(X) for _ in range(3)])
    draws = np.random.default_rng([11, 2]).standard_normal((3, 2))
    np.testing.assert_array_equal(got, X[[0, 2]] + np.array([1e-3, 2e-3]) * draws)


def test_sensor_defaults_and_settings():
    st = SensorSettings(measure=ENCODERS, delay=0.04, x_sigma=1e-3)
    s = Sensor(st)
    assert s.settings is st and s.seed == 0
    assert s.n_delay == 2  # the default control period is the paper's Ts = 0.02 s
    assert np.array_equal(s.read(np.zeros(4)), Sensor(st, 0.02, seed=0).read(np.zeros(4)))


def test_no_resolution_means_no_arithmetic_warning():
    """Resolution 0 leaves a value untouched without dividing by zero (no RuntimeWarning, which
    a run with -W error would turn into a failure at the first reading)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.array_equal(quantize([0.0, 0.3, -2.0], 0.0), [0.0, 0.3, -2.0])
        np.testing.assert_allclose(quantize([0.0, 0.26], [0.0, 0.1]), [0.0, 0.3], rtol=0, atol=1e-15)


def test_delay_tolerance_scales_with_a_long_control_period():
    # 1.5e-9 s is within 1e-9 * Ts of zero periods when Ts = 2 s
    assert SensorSettings(delay=1.5e-9).delay_steps(2.0) == 0
    with pytest.raises(ValueError):
        SensorSettings(delay=1.5e-9).delay_steps(0.02)
