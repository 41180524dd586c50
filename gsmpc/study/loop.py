"""The closed loop (the paper's Figure 6) and one case of a scenario run through it.

No globals steer a run: stopping is a ``StopToken`` passed in, and a run that was stopped returns
what it did (``Trace.stopped``, ``CaseResult.interrupted``) instead of raising.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..control.base import Controller
from ..control.estimator import Estimator, ExactState
from ..logs.files import WriteError
from ..logs.records import CaseInfo, CaseSink, Field, record_fields
from ..model.angles import wrap_angle
from ..model.dynamics import rest_angle
from ..plant import Plant, constant_runs
from ..plant.sensors import Sensor
from .disturbances import Disturbance
from .metrics import CRITERIA, case_metrics, check_case, diverged_text, settle_deadline
from .scenarios import Scenario

__all__ = ["StopToken", "Trace", "closed_loop", "CaseResult", "run_case", "hold_steps", "control_steps",
           "loop_fields", "DIVERGED_STATE"]

#: A state with a component beyond this [m, m/s, rad, rad/s], or not finite, has left physics: the
#: integrator diverged (a plant too stiff for the 1 ms step). MuJoCo's own bound (mjMAXVAL).
DIVERGED_STATE = 1e10
_DIVERGED_SQ = DIVERGED_STATE ** 2

_perf_counter = time.perf_counter


class StopToken:
    """Asks a running loop to stop at the next control-step boundary (thread- and signal-safe).

    Wraps anything with ``is_set()`` and ``set()`` (a threading or multiprocessing Event)."""

    def __init__(self, event=None):
        self._event = event if event is not None else threading.Event()
        self.reason: str | None = None

    def set(self, reason: str = "stopped") -> None:
        self.reason = self.reason or reason
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    @property
    def event(self):
        return self._event


class Trace:
    """Per-control-step records of one run; ``n`` rows so far.

    The rows are kept as the loop made them and turned into one array per field by ``arrays()``,
    at the end of a run: appending a row is one list append (writing its fields into column
    arrays cost some 3 us a step, more than the estimator). A field a row lacks is 0 there.

    ``step_time`` [s] is the wall time of each controller step (not a row field: it is measured
    by the loop, for every controller alike; preallocated for ``capacity`` steps). ``diverged``
    is the time [s] at which the plant's state left physics (``DIVERGED_STATE``), None while it
    has not."""

    _dtypes = {"number": float, "integer": np.int64, "boolean": bool, "string": object}

    def __init__(self, capacity: int, fields: tuple[Field, ...]):
        self.n = 0
        self.fields = fields
        self.rows: list[dict] = []
        self.step_time = np.zeros(capacity)
        self.stopped = False
        self.diverged: float | None = None

    def append(self, row: dict) -> None:
        self.rows.append(row)
        self.n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        rows, n, dtypes = self.rows, self.n, self._dtypes
        return {f.name: np.fromiter((r.get(f.name, 0) for r in rows), dtypes[f.kind], n) for f in self.fields}


def hold_steps(Ts: float, dt: float) -> int:
    """Physics steps per control period."""
    n = round(Ts / dt)
    if n < 1 or abs(n * dt - Ts) > 1e-9 * Ts:
        raise ValueError(f"the control period Ts = {Ts} s must be a whole number of physics steps dt = {dt} s")
    return n


def control_steps(duration: float, Ts: float) -> int:
    """Control steps in ``duration`` [s]; the duration must be at least one period."""
    n = round(duration / Ts)
    if n < 1:
        raise ValueError(f"duration {duration} s is shorter than one control period Ts = {Ts} s")
    return n


def loop_fields(controller: Controller, estimator: Estimator | None = None) -> tuple[Field, ...]:
    """The row of a run: the state, the controller's diagnostics, the reading and the estimate."""
    return record_fields(controller.FIELDS, estimator.fields if estimator is not None else ())


def closed_loop(plant: Plant, controller: Controller, x_d: float, f_m: Disturbance, f_M: Disturbance,
                duration: float, trace: Trace | None = None, *, X0=(0.0, 0.0, 0.0, 0.0),
                stop: StopToken | None = None, on_row: Callable[[dict], None] | None = None,
                on_event: Callable[[float, str], None] | None = None, stop_on_fall: bool = False,
                sensor: Sensor | None = None, estimator: Estimator | None = None) -> Trace:
    """The paper's Figure 6, from X0 (the paper's is 0): at each control step the sensor reads
    the state, the estimator turns the reading into the state (and the input disturbances) the
    controller sees, the controller decides (govern, schedule, solve), then u is held over Ts on
    the physics step, the disturbances applied at every physics step. Without a sensor or an
    estimator the controller sees the exact state. Stops early, at a step boundary, when
    ``stop`` is set (``trace.stopped``), when the plant's state diverges (``trace.diverged``: the
    time of the first state beyond ``DIVERGED_STATE``; no row is recorded for it) or, with
    ``stop_on_fall``, when the pole falls."""
    if not (isinstance(x_d, (int, float)) and math.isfinite(x_d)):
        raise ValueError(f"the target x_d must be a finite number [m], got {x_d!r}")
    dt, Ts = plant.dt, controller.Ts
    sensor = sensor if sensor is not None else Sensor(Ts=Ts)
    estimator = estimator if estimator is not None else ExactState(sensor.settings, Ts)
    n_hold, n_ctrl = hold_steps(Ts, dt), control_steps(duration, Ts)
    if trace is None:
        trace = Trace(n_ctrl, loop_fields(controller, estimator))
    t_phys = np.arange(n_ctrl * n_hold) * dt
    fm, fM = f_m(t_phys), f_M(t_phys)  # [N] at every physics step
    runs = constant_runs(fm, fM, n_hold)  # ... grouped per control period into constant runs
    events = sorted(f_m.events() + f_M.events())
    fall = CRITERIA.fall_angle
    plant.reset(np.asarray(X0, dtype=float))
    controller.reset()
    sensor.reset()
    estimator.reset()
    u = 0.0  # the input held over the last period
    for k in range(n_ctrl):
        if k and stop is not None and stop.is_set():  # a started case records at least its first step
            trace.stopped = True
            break
        t, i0 = k * Ts, k * n_hold
        X = plant.state  # the true state (logged)
        if not X.dot(X) < _DIVERGED_SQ:  # NaN fails the test too
            trace.diverged = t
            break
        y = sensor.read(X)  # measure
        est = estimator.update(y, u)  # estimate
        t0 = _perf_counter()
        d = controller.decide(est.X, x_d, est.d)  # decide
        trace.step_time[k] = _perf_counter() - t0
        u = d.u
        plant.hold(u, runs[k])  # apply: u held over Ts; f_m, f_M applied at every physics step

        row = {"t": t, "x": X[0], "x_dot": X[1], "theta": X[2], "theta_dot": X[3], "u": u,
               "f_m": fm[i0], "f_M": fM[i0], "x_ref": x_d, **d.diagnostics, **estimator.row(y, est)}
        trace.append(row)
        if on_event is not None:
            while events and events[0][0] <= t + 1e-9:
                on_event(*events.pop(0))
            if d.event is not None:
                on_event(t, d.event)
        if on_row is not None:
            on_row(row)
        if stop_on_fall and abs(wrap_angle(X[2])) >= fall:  # the pole's position: theta + 2 pi is theta
            break
    else:  # the last period's physics, never read by a control step
        X = plant.state
        if not X.dot(X) < _DIVERGED_SQ:
            trace.diverged = n_ctrl * Ts
    return trace


@dataclass
class CaseResult:
    """One finished (or stopped) case: its trace, figures, verdict and events."""

    scenario: str
    case: str
    trace: dict[str, np.ndarray]
    metrics: dict
    failures: list[str]
    wall_time: float
    interrupted: bool = False
    events: list = field(default_factory=list)  # (t, text) of the case's discrete events
    info: CaseInfo | None = None
    files: list = field(default_factory=list)  # what the case's sinks wrote

    @property
    def passed(self) -> bool:
        return not self.failures and not self.interrupted


def _pulses(f_m: Disturbance, f_M: Disturbance) -> list[tuple[float, float]]:
    return sorted(w for w in (f_m.window(), f_M.window()) if w is not None)


def run_case(scenario: Scenario, case: str, plant: Plant, controller: Controller, duration: float | None = None,
             seed: int | None = None, sinks: tuple[CaseSink, ...] = (), info: CaseInfo | None = None,
             stop: StopToken | None = None, progress: Callable[[float], None] | None = None,
             stop_on_fall: bool = False, estimator: Estimator | None = None) -> CaseResult:
    """One case of one scenario, judged by the study's criteria. Sinks see every row and event;
    ``info`` (needed when there are sinks) identifies the case in their metadata. The scenario's
    sensor reads the plant; ``estimator`` (built for that sensor; None: none) feeds the
    controller. A stopped run returns its rows with ``interrupted`` set. A scenario that allows
    falls (``Scenario.allow_fall``: a swing-up) is never stopped at a fall."""
    duration = scenario.duration if duration is None else duration
    if case not in scenario.cases:
        raise ValueError(f"case {case!r} is not one of scenario {scenario.name!r}'s cases ({', '.join(scenario.cases)})")
    f_m, f_M = scenario.disturbances(case, seed, duration)
    n_total = control_steps(duration, controller.Ts)
    if n_total < 2:
        raise ValueError(f"duration {duration} s is shorter than two control periods (Ts = {controller.Ts} s): "
                         "a case needs two steps to be judged")
    sensor = Sensor(scenario.sensor, controller.Ts, scenario.seed if seed is None else seed)
    if estimator is None:
        estimator = ExactState(scenario.sensor, controller.Ts)
    trace = Trace(n_total, loop_fields(controller, estimator))
    events: list[tuple[float, str]] = []

    def on_row(row: dict[str, Any]) -> None:
        for s in sinks:
            try:
                s.record(row)
            except OSError as e:  # a full disk, a lost mount: name the file, no traceback
                raise _write_error(s, info, e) from e
        if progress is not None and trace.n % 25 == 0:
            progress(trace.n / n_total)

    def on_event(t: float, text: str) -> None:
        events.append((t, text))
        for s in sinks:
            try:
                s.event(t, text)
            except OSError as e:
                raise _write_error(s, info, e) from e

    started: list[CaseSink] = []
    t0 = _perf_counter()
    try:
        for s in sinks:
            s.begin(info)
            started.append(s)
        closed_loop(plant, controller, scenario.x_d, f_m, f_M, duration, trace, X0=scenario.initial, stop=stop,
                    on_row=on_row if (sinks or progress) else None, on_event=on_event,
                    stop_on_fall=stop_on_fall and not scenario.allow_fall, sensor=sensor, estimator=estimator)
    except BaseException:
        for s in started:
            s.abort()
        raise
    wall = _perf_counter() - t0
    arrays = trace.arrays()
    rest = rest_angle(f_m.mean(duration), scenario.plant_params)
    metrics = case_metrics(arrays, scenario.x_d, _pulses(f_m, f_M), step_time=trace.step_time[:trace.n],
                           rest_theta=rest) if trace.n > 1 else {}
    metrics["diverged"] = trace.diverged
    if trace.stopped:
        failures = ["interrupted"]
    elif trace.n < 2:
        failures = [diverged_text(trace.diverged)] if trace.diverged is not None else [
            f"the run recorded {trace.n} control step(s): too short to judge"]
    else:
        deadline = settle_deadline(scenario) if "A" == case else None
        failures = check_case(metrics, case, scenario.noisy, deadline, min_duration=scenario.duration,
                              sensor_noise=scenario.sensor.noisy, allow_fall=scenario.allow_fall,
                              cart_bound=scenario.cart_bound)
    result = CaseResult(scenario.name, case, arrays, metrics, failures, wall, trace.stopped, events, info)
    finish_sinks(sinks, result)
    return result


def _write_error(sink, info, e: OSError) -> WriteError:
    target = getattr(sink, "target", None) or f"the {type(sink).__name__} of case {getattr(info, 'case', '?')}"
    return WriteError(f"could not write {target}: {e.strerror or e}")


def finish_sinks(sinks, result) -> None:
    """Finish every sink with ``result``; if one fails, abort the rest (nothing incomplete keeps
    a final name) and raise the first error."""
    pending = list(sinks)
    try:
        while pending:
            try:
                result.files.extend(pending[0].finish(result) or [])
            except OSError as e:
                if isinstance(e, WriteError):
                    raise
                raise _write_error(pending[0], result.info, e) from e
            pending.pop(0)
    except BaseException:
        for s in pending:
            s.abort()
        raise

