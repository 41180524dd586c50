"""Settings as data (gsmpc/settings.py, ControllerConfig.with_settings): every setting of every
controller kind is reachable from a scenario file, the command line and a sweep axis, reaches the
controller's config, and is recorded in the run's metadata; a bad key or value is refused by
name with the valid keys."""

import enum
import json
import math
from dataclasses import dataclass, field

import pytest

from gsmpc.control.base import CONTROLLERS, ControllerConfig
from gsmpc.control.estimator import EstimatorSettings
from gsmpc.settings import SettingsError, apply, flat, keys, parse_value
from gsmpc.study.runner import RunOptions, controller_config, estimator_settings
from gsmpc.study.scenarios import parse_scenarios


def value_at(cfg: ControllerConfig, key: str):
    """The value a config holds for a key of ``settings_keys`` (own settings first, then the
    config's keys, then the MPC's)."""
    own = set(keys(type(cfg.settings))) if cfg.settings is not None else set()
    obj, path = (cfg.settings, key) if key in own else (cfg, key) if key in ("model", "governor", "hysteresis") \
        or key.startswith("mpc.") else (cfg.mpc, key)
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def changed(v):
    """Another valid value for a setting whose default is ``v`` (a TOML-able plain value)."""
    if isinstance(v, bool):
        return not v
    if isinstance(v, enum.Enum):
        return next(m.value for m in type(v) if m is not v and m.value != "paper" or m.value == "delta")
    if isinstance(v, int):
        return v + 1
    if isinstance(v, float):
        return v * 0.8 if v else 0.5
    if isinstance(v, tuple):
        return [changed(x) for x in v]
    if v is None:
        return 10
    if v == "osqp":
        return "daqp"
    if v == "gsmpc":  # the swing-up's catcher
        return "lqr"
    if v == "gsmpc.control.policy:lqr_policy":
        return "gsmpc.control.policy:lqr_policy.__call__"  # another path to a callable
    raise AssertionError(f"no changed value for {v!r}")


def plain(v):
    return v.value if isinstance(v, enum.Enum) else list(v) if isinstance(v, tuple) else v


def toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    return repr(v)


def every_setting():
    for kind in CONTROLLERS:
        cfg = ControllerConfig(kind=kind)
        for key in cfg.settings_keys():
            if key != "kind":
                yield kind, key


@pytest.mark.parametrize("kind, key", list(every_setting()))
def test_every_setting_reaches_the_config_from_a_file_the_cli_and_a_sweep_axis(tmp_path, kind, key):
    pytest.importorskip("pyarrow")
    from gsmpc.cli import parse_options
    from gsmpc.sweep.engine import Batch, options
    from gsmpc.sweep.spec import load_sweep

    if key in ("solver", "mpc.solver"):
        pytest.importorskip("daqp")
    default = ControllerConfig(kind=kind)
    want = changed(value_at(default, key))
    # a scenario file's [scenario.controller] table
    doc = f'[[scenario]]\nname = "s"\nx_d = 1.0\n[scenario.controller]\nkind = "{kind}"\n"{key}" = {toml(want)}\n'
    path = tmp_path / "s.toml"
    path.write_text(doc)
    (sc,) = parse_scenarios(__import__("tomllib").loads(doc), str(path)).values()
    assert plain(value_at(controller_config(sc, RunOptions()), key)) == pytest.approx(want) if not isinstance(
        want, (str, bool)) else plain(value_at(controller_config(sc, RunOptions()), key)) == want
    # the command line, over a shipped scenario
    scs, opts = parse_options(["--scenario", "pulse_xd1", "--controller", kind, "--set",
                               f"controller.{key}={toml(want)}", "--out", str(tmp_path / "runs")])[:2]
    got = plain(value_at(controller_config(scs[0], opts), key))
    assert got == (pytest.approx(want) if not isinstance(want, (str, bool)) else want)
    # a sweep axis (a list-valued setting goes in sweep.set: a dataset column holds one value)
    sweep = tmp_path / "w.toml"
    head = f'[sweep]\nname = "w"\nscenario = "pulse_xd1"\ncase = "A"\ncontrollers = ["{kind}"]\n'
    if isinstance(want, list):
        sweep.write_text(head + f'set = {{ "controller.{key}" = {toml(want)} }}\n'
                         '[[sweep.axis]]\nkey = "seed"\nvalues = [0]\n')
    else:
        sweep.write_text(head + f'[[sweep.axis]]\nkey = "controller.{key}"\nvalues = [{toml(want)}]\n')
    spec = load_sweep(sweep)
    batch = Batch("mujoco", "A", False, spec.keys, ())
    got = plain(value_at(controller_config(spec.scenarios[0], options(kind, batch)), key))
    assert got == (pytest.approx(want) if not isinstance(want, (str, bool)) else want)


@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_a_key_the_kind_does_not_read_is_refused_with_the_valid_keys(kind):
    cfg = ControllerConfig(kind=kind)
    with pytest.raises(SettingsError) as e:
        cfg.with_settings({"no_such_setting": 1})
    msg = str(e.value)
    assert msg.startswith(f"controller.no_such_setting is not a setting of the {kind} controller; valid keys: kind")
    own = keys(type(cfg.settings)) if cfg.settings is not None else []
    for k in own:
        assert k in msg


def test_the_cli_refuses_bad_settings_by_name(tmp_path, capsys):
    from gsmpc.cli import main

    for args, needle in [(["--set", "controller.horizon=40.5"], "--set controller.horizon must be an integer"),
                         (["--set", "controller.r=1"], "--set controller.r is not a setting of the gsmpc controller"),
                         (["--set", "horizon=4"], "--set horizon: a setting is controller.KEY or estimator.KEY"),
                         (["--set", "controller.horizon"], "give KEY=VALUE"),
                         (["--set", "estimator.q_velocity=-1"], "EstimatorSettings.q_velocity must be a finite"),
                         (["--controller", "lqr", "--set", "controller.horizon=4"],
                          "--set controller.horizon is not a setting of the lqr controller")]:
        with pytest.raises(SystemExit) as e:
            main(["--scenario", "pulse_xd1", "--out", str(tmp_path), *args])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert needle in err, err


def test_the_run_records_every_setting_in_effect(tmp_path):
    from gsmpc.cli import main

    out = tmp_path / "runs"
    assert main(["--scenario", "pulse_xd1_encoders", "--case", "A", "--duration", "1", "--controller", "lqr",
                 "--set", "controller.r=0.01", "--set", "estimator.q_velocity=0.002", "--out", str(out),
                 "--quiet", "--no-rerun", "--no-figure"]) in (0, 1)
    doc = json.loads((out / "pulse_xd1_encoders" / "metrics.json").read_text())
    assert doc["controller"]["kind"] == "lqr" and doc["controller"]["settings"] == {"r": 0.01}
    from mcap.reader import make_reader

    with open(out / "pulse_xd1_encoders" / "A.mcap", "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    settings = next(v for k, v in meta.items() if "settings.r" in v)
    assert float(settings["settings.r"]) == 0.01 and float(settings["estimator.q_velocity"]) == 0.002


def test_the_scenario_the_run_and_the_kind_layer_in_order():
    doc = ('[[scenario]]\nname = "s"\nx_d = 1.0\n[scenario.controller]\nkind = "tracking"\nhorizon = 30\n'
           'plan.force_reserve = 5.0\n[scenario.estimator]\nkind = "ekf"\nq_velocity = 0.002\n')
    (sc,) = parse_scenarios(__import__("tomllib").loads(doc), "f.toml").values()
    cfg = controller_config(sc, RunOptions())
    assert cfg.kind == "tracking" and cfg.mpc.horizon == 30 and cfg.settings.plan.force_reserve == 5.0
    cfg = controller_config(sc, RunOptions(set=(("controller.horizon", 40),)))  # the run over the scenario
    assert cfg.mpc.horizon == 40 and cfg.settings.plan.force_reserve == 5.0
    with pytest.raises(SettingsError, match="scenario 's': controller.plan.force_reserve is not a setting of the gsmpc"):
        controller_config(sc, RunOptions(set=(("controller.kind", "gsmpc"),)))  # the kind first, then its keys
    assert estimator_settings(sc, RunOptions()).q_velocity == 0.002
    assert estimator_settings(sc, RunOptions(set=(("estimator.q_velocity", 0.003),))).q_velocity == 0.003


@dataclass(frozen=True)
class _Inner:
    a: float = 1.0


@dataclass(frozen=True)
class _Outer:
    n: int = 3
    x: float | None = 0.5
    v: tuple[float, float] = (1.0, 2.0)
    flag: bool = False
    inner: _Inner = field(default_factory=_Inner)


def test_the_machinery_on_its_own():
    o = apply(_Outer(), {"n": 4, "x": "none", "v": [3, 4], "flag": True, "inner.a": 2})
    assert o == _Outer(4, None, (3.0, 4.0), True, _Inner(2.0))
    assert keys(_Outer) == ["n", "x", "v", "flag", "inner.a"]
    assert flat(o) == {"n": 4, "x": None, "v": [3.0, 4.0], "flag": True, "inner.a": 2.0}
    assert apply(_Outer(), {"n": 5.0}).n == 5  # an integral float for an int (a sweep grid)
    for bad, needle in [({"n": 4.5}, "n must be an integer, got 4.5"), ({"n": True}, "n must be an integer"),
                        ({"flag": 1}, "flag must be true or false"), ({"v": [1]}, "v must be a list of 2 values"),
                        ({"inner": 1}, "inner is a group of settings; give one of them: inner.a"),
                        ({"n.x": 1}, "n.x: n is a single setting"), ({"zz": 1}, "zz is not a setting; valid keys: n, x"),
                        ({"x": "abc"}, "x must be a number or \"none\"")]:
        with pytest.raises(SettingsError, match=None) as e:
            apply(_Outer(), bad)
        assert needle in str(e.value), str(e.value)
    assert apply(_Outer(), {}) is not None
    assert parse_value("40") == 40 and parse_value("0.02") == 0.02 and parse_value("paper") == "paper"
    assert parse_value("[1, 2]") == [1, 2] and parse_value("true") is True and parse_value("none") == "none"
    with pytest.raises(SettingsError):
        parse_value("nan")
    assert math.isclose(apply(EstimatorSettings(), {"w_cart": 1}).w_cart, 1.0)


@pytest.mark.parametrize("key", keys(EstimatorSettings))
def test_every_estimator_setting_reaches_the_filter_from_a_file_the_cli_and_a_sweep_axis(tmp_path, key):
    pytest.importorskip("pyarrow")
    from gsmpc.cli import parse_options
    from gsmpc.sweep.engine import Batch, options
    from gsmpc.sweep.spec import load_sweep

    want = changed(getattr(EstimatorSettings(), key))
    doc = f'[[scenario]]\nname = "s"\nx_d = 1.0\n[scenario.estimator]\nkind = "kalman"\n{key} = {toml(want)}\n'
    (sc,) = parse_scenarios(__import__("tomllib").loads(doc), "f.toml").values()
    assert getattr(estimator_settings(sc, RunOptions()), key) == pytest.approx(want)
    scs, opts = parse_options(["--scenario", "pulse_xd1_encoders", "--set", f"estimator.{key}={toml(want)}",
                               "--out", str(tmp_path / "runs")])[:2]
    assert getattr(estimator_settings(scs[0], opts), key) == pytest.approx(want)
    sweep = tmp_path / "w.toml"
    sweep.write_text('[sweep]\nname = "w"\nscenario = "pulse_xd1_encoders"\ncase = "A"\ncontrollers = ["gsmpc"]\n'
                     f'[[sweep.axis]]\nkey = "estimator.{key}"\nvalues = [{toml(want)}]\n')
    spec = load_sweep(sweep)
    sc = spec.scenarios[0]
    assert getattr(estimator_settings(sc, options("gsmpc", Batch("mujoco", "A", False, spec.keys, ()))), key) \
        == pytest.approx(want)
    assert sc.estimator == "own"  # the base scenario's kind is kept
