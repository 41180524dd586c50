"""The sensors (quantization, noise, delay) and the [scenario.sensor] sub-table of scenario files."""

import math
import tomllib

import numpy as np
import pytest

from gsmpc.cli import main
from gsmpc.plant.sensors import ENCODERS, FULL_STATE, Sensor, SensorSettings, quantize
from gsmpc.study.disturbances import HeldGaussian
from gsmpc.study.scenarios import ScenarioFileError, all_shipped, parse_scenarios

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


# -- the scenario files --------------------------------------------------------------------------

def _parse(sensor_toml: str):
    doc = tomllib.loads(f'[[scenario]]\nname = "s"\nx_d = 1.0\n[scenario.sensor]\n{sensor_toml}\n')
    return parse_scenarios(doc, "my.toml")["s"]


def test_sensor_table_sets_the_scenario_sensor():
    sc = _parse('measure = ["x", "theta"]\nx_resolution = 1e-4\ntheta_resolution = 0.0015\n'
                'x_sigma = 0.001\ntheta_sigma = 0.0017\ndelay = 0.02')
    assert sc.sensor == SensorSettings(ENCODERS, 1e-4, 0.0015, 0.001, 0.0017, 0.02)
    assert _parse("").sensor == SensorSettings()  # every key optional: today's exact state
    full = _parse('measure = ["x", "x_dot", "theta", "theta_dot"]').sensor
    assert full.measure == FULL_STATE and full.exact
    assert "sensor encoders" in sc.description and "delay 20 ms" in sc.description


@pytest.mark.parametrize("body, key, needle", [
    ("colour = 1", "sensor.colour", "is not a key of [sensor]; valid keys: measure"),
    ('measure = ["x"]', "sensor.measure", "must be ['x', 'theta'] or the full state"),
    ('measure = "x"', "sensor.measure", "must be ['x', 'theta']"),
    ("x_resolution = -1e-4", "sensor.x_resolution", "must be >= 0"),
    ('theta_resolution = "fine"', "sensor.theta_resolution", "must be a number"),
    ("x_sigma = nan", "sensor.x_sigma", "must be >= 0"),
    ("theta_sigma = 1.0", "sensor.theta_sigma", "<= 0.1"),
    ("delay = 2.0", "sensor.delay", "<= 0.5"),
    ("delay = true", "sensor.delay", "must be a number"),
])
def test_bad_sensor_keys_name_file_scenario_and_key(body, key, needle):
    with pytest.raises(ScenarioFileError) as e:
        _parse(body)
    msg = str(e.value)
    assert msg.startswith("my.toml: scenario 's': " + key) and needle in msg


def test_sensor_must_be_a_table():
    doc = tomllib.loads('[[scenario]]\nname = "s"\nx_d = 1.0\nsensor = 3\n')
    with pytest.raises(ScenarioFileError, match=r"my.toml: scenario 's': sensor must be a table"):
        parse_scenarios(doc, "my.toml")


def test_delay_of_no_whole_periods_exits_2(tmp_path, capsys):
    f = tmp_path / "d.toml"
    f.write_text('[[scenario]]\nname = "late"\nx_d = 1.0\nsensor = { measure = ["x", "theta"], delay = 0.03 }\n')
    with pytest.raises(SystemExit) as e:
        main(["--scenario-file", str(f), "--out", str(tmp_path / "runs")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "'late'" in err and "0.03 s is not a whole number of control periods" in err


def test_estimator_none_with_encoders_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--scenario", "pulse_xd1_encoders", "--estimator", "none", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "needs the full state" in capsys.readouterr().err


def test_shipped_sensor_scenarios_are_found_by_name():
    pool = all_shipped()
    enc = pool["pulse_xd1_encoders"]
    assert enc.sensor.measure == ENCODERS and enc.sensor.x_resolution == 1e-4
    assert enc.sensor.theta_resolution == pytest.approx(2 * math.pi / 4096)
    assert enc.sensor.x_sigma == 1e-3 and enc.sensor.theta_sigma == pytest.approx(math.radians(0.1))
    assert pool["pulse_xd1_delay"].sensor.delay == 0.02
    assert pool["push_xd1"].sensor.exact and pool["push_xd1"].cases == ("B", "C", "D")


def test_scenario_all_is_the_papers_six_and_names_find_every_shipped_file(tmp_path):
    from gsmpc.cli import parse_options
    from gsmpc.study.scenarios import SCENARIOS

    scs = parse_options(["--scenario", "all", "--out", str(tmp_path)])[0]
    assert [s.name for s in scs] == list(SCENARIOS)
    scs, opts = parse_options(["--scenario", "push_xd1", "--out", str(tmp_path), "--estimator", "ekf"])[:2]
    assert [s.name for s in scs] == ["push_xd1"] and scs[0].source == "beyond.toml" and opts.estimator == "ekf"
    assert parse_options(["--scenario", "pulse_xd1", "--out", str(tmp_path)])[1].estimator is None  # the scenario's


@pytest.mark.parametrize("key", ["x_resolution", "theta_resolution", "x_sigma", "theta_sigma"])
def test_any_noise_or_count_makes_a_sensor_noisy(key):
    assert SensorSettings(**{key: 1e-4}).noisy
    assert SensorSettings(measure=ENCODERS, **{key: 1e-4}).noisy


def test_exact_or_late_readings_are_not_noisy():
    assert not SensorSettings().noisy
    assert not SensorSettings(measure=ENCODERS, delay=0.02).noisy  # late but exact: the loop can rest
