"""The workshop: what a process builds once and reuses, kept apart per thread."""

import threading

from gsmpc.control.base import ControllerConfig
from gsmpc.control.estimator import EstimatorSettings
from gsmpc.model.params import PARAMS
from gsmpc.plant.sensors import SensorSettings
from gsmpc.study.workshop import PLANT_CACHE, Workshop


def built_in(ws, *work):
    """What ``work`` (callables) builds when it runs in a thread of its own."""
    out = []
    t = threading.Thread(target=lambda: out.extend(w() for w in work))
    t.start()
    t.join()
    return out


def test_each_thread_has_its_own_plant_controller_and_estimator():
    """A Dask worker with several threads runs a case in each: they must not share the state of a
    plant, a controller or an estimator."""
    ws = Workshop()
    cfg = ControllerConfig(kind="lqr")
    sensor = SensorSettings(measure=("x", "theta"))
    work = (lambda: ws.plant("ode", PARAMS), lambda: ws.controller(cfg), lambda: ws.estimator("kalman", sensor, cfg))
    mine = [w() for w in work]
    theirs = built_in(ws, *work)
    assert all(a is not b and type(a) is type(b) for a, b in zip(mine, theirs))
    assert [w() for w in work] == mine and all(a is b for a, b in zip((w() for w in work), mine))  # kept here
    assert ws.builds == 6  # three in each thread, counted together
    assert list(ws.plants) == [("ode", PARAMS)] and list(ws.controllers) == [cfg] and len(ws.estimators) == 1


def test_the_plants_kept_are_the_most_recently_used():
    ws = Workshop(max_plants=2)
    a, b, c = (PARAMS.replace(eta=e) for e in (5.0, 10.0, 15.0))
    first = ws.plant("ode", a)
    ws.plant("ode", b)
    assert ws.plant("ode", a) is first  # used again: now the most recent
    ws.plant("ode", c)  # b, the least recently used, is dropped
    assert [p for _, p in ws.plants] == [a, c] and ws.builds == 3
    assert ws.plant("ode", b) is not None and ws.builds == 4  # built again
    assert Workshop().max_plants == PLANT_CACHE


def test_each_object_is_built_as_asked_and_kept_by_all_it_was_asked_with():
    ws = Workshop()
    a, b = PARAMS.replace(eta=5.0), PARAMS.replace(eta=15.0)
    assert ws.plant("ode", a).params == a and ws.plant("ode", b).params == b
    assert ws.plant("mujoco", a).params == a and ws.plant("mujoco", a) is not ws.plant("ode", a)
    lqr, single = ControllerConfig(kind="lqr"), ControllerConfig(kind="single")
    assert ws.controller(lqr).config == lqr and ws.controller(single).config == single
    encoders = SensorSettings(measure=("x", "theta"))
    tuned = EstimatorSettings(q_velocity=2e-3)
    kalman = ws.estimator("kalman", encoders, lqr)
    assert ws.estimator("kalman", encoders, lqr, tuned).settings == tuned and kalman.settings == EstimatorSettings()
    assert ws.estimator("ekf", encoders, lqr) is not kalman and ws.estimator("kalman", encoders, single) is not kalman
    assert ws.estimator("kalman", encoders, lqr) is kalman


def test_a_process_keeps_its_last_32_plants():
    """The documented value of PLANT_CACHE (its reason stands beside it)."""
    assert PLANT_CACHE == 32
