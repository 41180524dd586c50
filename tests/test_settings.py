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
    if v == "momentum":  # the robust controller's adaptation signal
        return "positions"
    if v == "inline":  # the tracker's planning
        return "background"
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


# -- the machinery, branch by branch, with its exact messages -------------------------------------

class _Mode(enum.Enum):
    A = "a"
    B = "b"


@dataclass(frozen=True)
class _Leaf:
    r: float = 1.0
    q: int = 1

    def __post_init__(self):
        if not self.r > 0:
            raise ValueError("r must be > 0")


@dataclass(frozen=True)
class _Toy:
    n: int = 3
    hidden: int = field(default=0, init=False)  # not a setting, and not the last field
    x: float = 0.5
    flag: bool = False
    name: str = "s"
    mode: _Mode = _Mode.A
    weights: tuple[float, ...] = (1.0, 2.0)
    pair: tuple[float, int] = (1.0, 2)
    maybe: None | int = None  # None first: the union's other member still counts
    either: int | float = 1
    odd: complex = 1j
    leaf: _Leaf = _Leaf()
    spare: _Leaf | None = None

    def __post_init__(self):
        if self.n < 0:
            raise ValueError("n must be >= 0")


TOY_KEYS = ["n", "x", "flag", "name", "mode", "weights", "pair", "maybe", "either", "odd", "leaf.r", "leaf.q", "spare.r",
            "spare.q"]


def test_keys_of_a_class_or_an_instance_with_their_prefix():
    assert keys(_Toy) == TOY_KEYS and keys(_Toy()) == TOY_KEYS
    assert keys(_Toy, "controller.")[-4:] == ["controller.leaf.r", "controller.leaf.q", "controller.spare.r",
                                              "controller.spare.q"]


@pytest.mark.parametrize("overrides, want", [
    ({"n": 4}, {"n": 4}), ({"n": 4.0}, {"n": 4}), ({"x": 2}, {"x": 2.0}), ({"flag": True}, {"flag": True}),
    ({"name": "t"}, {"name": "t"}), ({"mode": "b"}, {"mode": _Mode.B}), ({"weights": [3, 4, 5]}, {"weights": (3.0, 4.0, 5.0)}),
    ({"pair": [1, 2]}, {"pair": (1.0, 2)}), ({"maybe": 5}, {"maybe": 5}), ({"maybe": "NONE"}, {"maybe": None}),
    ({"maybe": None}, {"maybe": None}), ({"leaf.r": 2}, {"leaf": _Leaf(2.0)}), ({"spare.r": 3}, {"spare": _Leaf(3.0)}),
])
def test_apply_takes_each_kind_of_value(overrides, want):
    got = apply(_Toy(), overrides)
    for k, v in want.items():
        assert getattr(got, k) == v and type(getattr(got, k)) is type(v)
    assert got.hidden == 0


def test_a_union_of_int_and_float_keeps_a_float_a_float():
    got = apply(_Toy(), {"either": 2.0})
    assert got.either == 2.0 and type(got.either) is float
    assert type(apply(_Toy(), {"either": 2}).either) is int


def test_a_tuple_takes_its_members_types():
    got = apply(_Toy(), {"pair": [3, 4]})
    assert type(got.pair[0]) is float and type(got.pair[1]) is int


@pytest.mark.parametrize("overrides, message", [
    ({"n": 4.5}, "controller.n must be an integer, got 4.5"),
    ({"n": True}, "controller.n must be an integer, got True"),
    ({"n": "none"}, "controller.n cannot be none"),
    ({"n": None}, "controller.n cannot be none"),
    ({"x": True}, "controller.x must be a number, got True"),
    ({"flag": 1}, "controller.flag must be true or false, got 1"),
    ({"name": 3}, "controller.name must be a string, got 3"),
    ({"mode": "c"}, "controller.mode must be one of 'a', 'b', got 'c'"),
    ({"mode": 3}, "controller.mode must be one of 'a', 'b', got 3"),
    ({"weights": ["a"]}, "controller.weights[0] must be a number, got 'a'"),
    ({"weights": 3}, "controller.weights must be a list of numbers, got 3"),
    ({"pair": [1]}, "controller.pair must be a list of 2 values, got 1"),
    ({"pair": [1, 2.5]}, "controller.pair[1] must be an integer, got 2.5"),
    ({"pair": 5}, "controller.pair must be a list of 2 numbers, got 5"),
    ({"maybe": "x"}, "controller.maybe must be \"none\" or an integer, got 'x'"),
    ({"odd": "x"}, "controller.odd must be complex, got 'x'"),
    ({"leaf": 1}, "controller.leaf is a group of settings; give one of them: controller.leaf.r, controller.leaf.q"),
    ({"n.sub": 1}, "controller.n.sub: controller.n is a single setting, not a group"),
    ({"zz": 1}, "controller.zz is not a setting; valid keys: " + ", ".join(TOY_KEYS)),
    ({"leaf.r": -1}, "controller.leaf: r must be > 0"),
    ({"n": -1}, "controller: n must be >= 0"),
])
def test_apply_refuses_by_name(overrides, message):
    with pytest.raises(SettingsError) as e:
        apply(_Toy(), overrides, "controller.")
    assert str(e.value) == message


def test_without_a_prefix_the_class_names_its_own_rule():
    with pytest.raises(SettingsError) as e:
        apply(_Toy(), {"n": -1})
    assert str(e.value) == "_Toy: n must be >= 0"
    with pytest.raises(SettingsError) as e:
        apply(_Toy(), {"leaf.r": 0})
    assert str(e.value) == "leaf: r must be > 0"


def test_a_group_keeps_its_other_settings():
    got = apply(_Toy(leaf=_Leaf(5.0, 3)), {"leaf.q": 2})
    assert got.leaf == _Leaf(5.0, 2)


def test_no_override_is_the_same_object():
    toy = _Toy()
    assert apply(toy, {}) is toy


def test_flat_gives_plain_values_by_dotted_key():
    got = flat(apply(_Toy(), {"mode": "b", "spare.r": 2}))
    assert list(got) == TOY_KEYS
    assert got["mode"] == "b" and got["weights"] == [1.0, 2.0] and got["pair"] == [1.0, 2]
    assert got["leaf.r"] == 1.0 and got["spare.r"] == 2.0 and got["n"] == 3 and got["odd"] == 1j
    assert flat(_Leaf(), "estimator.") == {"estimator.r": 1.0, "estimator.q": 1}


@pytest.mark.parametrize("text, want", [("40", 40), ("0.02", 0.02), ("true", True), ("[1.0, 2]", [1.0, 2]),
                                        ('"text"', "text"), ("paper", "paper"), (" paper ", "paper"),
                                        ("none", "none")])
def test_parse_value_reads_toml_or_a_bare_word(text, want):
    got = parse_value(text)
    assert got == want and type(got) is type(want)


@pytest.mark.parametrize("text", ["inf", "-inf", "nan"])
def test_parse_value_refuses_a_number_that_is_not_finite(text):
    with pytest.raises(SettingsError) as e:
        parse_value(text)
    assert str(e.value) == f"{text!r} is not a finite number"
