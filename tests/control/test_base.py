"""The controller protocol, registry and configuration (control/base.py): the front door, the base
class's protocol, the config's values and checks, ``decide`` handing d on, and what every
registered controller refuses."""

import math

import numpy as np
import pytest

from gsmpc.control import Controller, ControllerConfig
from gsmpc.control.base import CONTROLLERS, Decision, controller_class
from gsmpc.control.governor import GOVERNOR_LEAD
from gsmpc.control.gsmpc import GSMPC, SingleMPC
from gsmpc.control.mpc import MPCSettings, Terminal
from gsmpc.logs.records import CONTROLLER_FIELD
from gsmpc.model.linearize import ModelKind
from gsmpc.model.params import PARAMS


FAST = MPCSettings(horizon=10)


# -- registry and configuration -------------------------------------------------------------------

def test_registry_names_the_controllers():
    assert list(CONTROLLERS)[:2] == ["gsmpc", "single"]  # the paper's two come first
    assert controller_class("gsmpc") is GSMPC and controller_class("single") is SingleMPC
    valid = ", ".join(CONTROLLERS)
    with pytest.raises(ValueError, match=f"unknown controller 'pid'; valid controllers: {valid}"):
        controller_class("pid")


def test_the_front_door_builds_the_registered_class():
    assert type(Controller()) is GSMPC
    assert type(Controller(ControllerConfig(kind="single", mpc=FAST))) is SingleMPC
    assert GSMPC().config.kind == "gsmpc" and SingleMPC().config.kind == "single"
    assert GSMPC.kind_name() == "gsmpc" and SingleMPC.kind_name() == "single"


def test_an_unregistered_subclass_has_no_kind():
    class Other(Controller):
        pass

    with pytest.raises(LookupError, match="Other is not in CONTROLLERS"):
        Other.kind_name()
    with pytest.raises(LookupError):
        Other()


def test_the_base_class_asks_for_the_protocol():
    class Bare(Controller):
        def __init__(self):
            super().__init__(ControllerConfig())

    b = Bare()
    with pytest.raises(NotImplementedError):
        b.reset()
    with pytest.raises(NotImplementedError):
        b.step(np.zeros(4), 0.0)
    assert b.info() == {} and b.params is PARAMS and Controller.FIELDS == (CONTROLLER_FIELD,)


def test_config_defaults_are_the_papers_controller():
    c = ControllerConfig()
    assert c.kind == "gsmpc" and c.model is ModelKind.AFFINE and c.mpc == MPCSettings()
    assert c.governor == GOVERNOR_LEAD and c.hysteresis == 0.0


@pytest.mark.parametrize("kw", [dict(governor=None), dict(governor=3), dict(governor=1e-9), dict(hysteresis=0),
                                dict(hysteresis=0.1), dict(model="paper"), dict(model=ModelKind.DELTA)])
def test_config_accepts_edge_values(kw):
    c = ControllerConfig(**kw)
    assert isinstance(c.model, ModelKind)


@pytest.mark.parametrize("kw, needle", [
    (dict(kind="pid"), "unknown controller 'pid'; valid controllers: " + ", ".join(CONTROLLERS) + "$"),
    (dict(model="exact"), "unknown model kind 'exact'"),
    (dict(governor=0.0), "governor lead"), (dict(governor=-1.0), "governor lead"),
    (dict(governor=True), "governor lead"), (dict(governor="3"), "governor lead"),
    (dict(governor=math.inf), "governor lead"), (dict(governor=math.nan), "governor lead"),
    (dict(hysteresis=-1e-9), "hysteresis"), (dict(hysteresis=True), "hysteresis"),
    (dict(hysteresis="0"), "hysteresis"), (dict(hysteresis=math.inf), "hysteresis"),
])
def test_config_refuses_bad_values_by_name(kw, needle):
    with pytest.raises(ValueError, match=needle):
        ControllerConfig(**kw)


def test_config_as_dict_is_plain_data():
    d = ControllerConfig(model="paper", mpc=MPCSettings(terminal="soft")).as_dict()
    assert d["model"] == "paper" and d["mpc"]["terminal"] == "soft" and d["kind"] == "gsmpc"
    assert d["governor"] == 3.0 and d["mpc"]["horizon"] == 50
    assert type(d["model"]) is str and type(d["mpc"]["terminal"]) is str  # plain JSON, not the enums
    assert set(d) == {"kind", "model", "mpc", "governor", "hysteresis"}
    assert set(d["mpc"]) == set(MPCSettings.__dataclass_fields__)


def test_decision_has_no_event_by_default():
    d = Decision(1.0, {"controller": 0})
    assert d.event is None and d.u == 1.0


def test_terminal_kind_in_the_config_dict():
    assert ControllerConfig(mpc=MPCSettings(terminal=Terminal.DARE)).as_dict()["mpc"]["terminal"] == "dare"


def test_each_controller_runs_with_its_own_estimator_unless_asked():
    from dataclasses import replace

    from gsmpc.control.estimator import ESTIMATORS
    from gsmpc.plant.sensors import ENCODERS, SensorSettings
    from gsmpc.study.runner import RunOptions, estimator_name
    from gsmpc.study.scenarios import SCENARIOS

    paper = SCENARIOS["pulse_xd20"]  # the exact sensor: the paper's exact state, for every controller
    encoders = replace(paper, sensor=SensorSettings(measure=ENCODERS))
    gsmpc, tracking = RunOptions(), RunOptions(config=ControllerConfig(kind="tracking"))
    assert estimator_name(paper, gsmpc) == estimator_name(paper, tracking) == "none"
    assert estimator_name(encoders, gsmpc) == "kalman"  # gsmpc: the filter on its own scheduled models
    assert estimator_name(encoders, tracking) == "ekf"
    assert estimator_name(replace(paper, estimator="own"), tracking) == "ekf"  # a push, exact sensor
    assert estimator_name(replace(paper, estimator="ekf"), gsmpc) == "ekf"  # the scenario names one
    assert estimator_name(replace(paper, estimator="ekf"), RunOptions(estimator="kalman")) == "kalman"  # --estimator
    assert estimator_name(encoders, RunOptions(estimator="ekf")) == "ekf"
    for kind in CONTROLLERS:
        assert controller_class(kind).ESTIMATOR in ESTIMATORS


class _Recorder(Controller):
    """A controller that records how the loop called it (not in CONTROLLERS)."""

    Ts = 0.02

    def __init__(self):  # no config: the registry is not consulted
        self.calls = []

    def reset(self):
        pass

    def step(self, X, x_d, *d):
        self.calls.append(d)
        return Decision(0.0, {"controller": 0})


class _UsesD(_Recorder):
    USES_DISTURBANCE = True


def test_decide_hands_d_only_to_a_controller_that_uses_it():
    X, d = np.zeros(4), np.array([1.0, -2.0])
    plain = _Recorder.__new__(_Recorder)
    plain.__init__()
    assert Controller.USES_DISTURBANCE is False and _Recorder.USES_DISTURBANCE is False
    plain.decide(X, 1.0, d)
    plain.decide(X, 1.0)
    assert plain.calls == [(), ()]  # step(X, x_d) both times
    uses = _UsesD.__new__(_UsesD)
    uses.__init__()
    uses.decide(X, 1.0, d)
    uses.decide(X, 1.0, None)  # no estimate: the exact state's step(X, x_d)
    assert len(uses.calls) == 2 and uses.calls[0][0] is d and uses.calls[1] == ()


def test_the_base_class_has_no_behaviour_of_its_own():
    rec = _Recorder.__new__(_Recorder)
    rec.__init__()
    assert Controller.info(rec) == {}
    with pytest.raises(NotImplementedError):
        Controller.step(rec, np.zeros(4), 1.0)
    with pytest.raises(NotImplementedError):
        Controller.reset(rec)
    with pytest.raises(LookupError, match="^_Recorder is not in CONTROLLERS$"):
        _Recorder.kind_name()


# -- what a controller refuses ---------------------------------------------------------------------

BAD_STEP_INPUTS = [
    ("x_d", dict(x_d=math.nan)), ("x_d", dict(x_d=math.inf)), ("x_d", dict(x_d=-math.inf)), ("x_d", dict(x_d="1")),
    ("x_d", dict(x_d=None)), ("x_d", dict(x_d=True)),
    ("X", dict(X=[0.0, 0.0, math.nan, 0.0])), ("X", dict(X=np.array([math.inf, 0, 0, 0]))),
    ("X", dict(X=np.zeros(3))), ("X", dict(X=np.zeros((4, 1)))), ("X", dict(X="abcd")), ("X", dict(X=None)),
    ("d", dict(d=np.array([math.nan, 0.0]))), ("d", dict(d=np.zeros(3))), ("d", dict(d=[0.0, math.inf])),
]


@pytest.fixture(scope="module")
def every_controller():
    """One of each registered controller, at a short horizon where it has one."""
    pytest.importorskip("casadi")  # tracking and nmpc plan with CasADi (the test extra has it)
    return {kind: Controller(ControllerConfig(kind=kind, mpc=FAST)) for kind in CONTROLLERS}


@pytest.mark.parametrize("kind", list(CONTROLLERS))
@pytest.mark.parametrize("name, bad", BAD_STEP_INPUTS, ids=[f"{n}={list(b.values())[0]!r}" for n, b in BAD_STEP_INPUTS])
def test_every_controller_refuses_a_non_finite_or_misshapen_argument_by_name(every_controller, kind, name, bad):
    c = every_controller[kind]
    args = {"X": np.zeros(4), "x_d": 1.0, "d": np.zeros(2), **bad}
    if name != "d":
        with pytest.raises(ValueError, match=rf"^{name} \("):
            c.step(args["X"], args["x_d"])
    with pytest.raises(ValueError, match=rf"^{name} \("):
        c.decide(args["X"], args["x_d"], args["d"])  # d checked also where the controller ignores it


@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_every_controller_takes_finite_lists_and_numpy_scalars(every_controller, kind):
    c = every_controller[kind]
    c.reset()
    a = c.step(np.zeros(4), 0.0).u
    c.reset()
    b = c.decide([0.0, 0.0, 0.0, 0.0], np.float64(0.0), [0.0, 0.0]).u  # the same numbers, other types
    assert math.isfinite(a) and a == b
