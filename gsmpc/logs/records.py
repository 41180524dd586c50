"""What a run records: the field table shared by the CSV, MCAP and Rerun logs, the identity of a
case, and the sink protocol that every log writer implements."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ["Field", "STATE_FIELDS", "CONTROLLER_FIELD", "CaseInfo", "CaseSink", "ScenarioSink",
           "record_fields", "csv_columns", "CONTRACT_COLUMNS", "RecorderSink"]


@dataclass(frozen=True)
class Field:
    """One column of a run's records.

    kind is a JSON Schema type ("number", "integer", "string" or "boolean"). ``wall_clock``
    marks a value measured in real time (a solve time): such columns differ between two runs of
    the same command, so the CSV and the MCAP /state leave them out unless asked for (--timings).
    """

    name: str
    unit: str
    kind: str
    description: str
    wall_clock: bool = False


#: The plant's side of every row: time, state, input, disturbances, target (the CSV contract's
#: first nine columns, in this order).
STATE_FIELDS: tuple[Field, ...] = (
    Field("t", "s", "number", "simulation time at the start of the control step"),
    Field("x", "m", "number", "cart position"),
    Field("x_dot", "m/s", "number", "cart velocity"),
    Field("theta", "rad", "number", "pole angle, 0 upright, > 0 leans toward -x"),
    Field("theta_dot", "rad/s", "number", "pole angular velocity"),
    Field("u", "N", "number", "driving force on the cart, held over the control step"),
    Field("f_m", "N", "number", "disturbance on the pole's centre of mass (along -x when > 0), at t"),
    Field("f_M", "N", "number", "disturbance on the cart (along -x when > 0), at t"),
    Field("x_ref", "m", "number", "the scenario's desired cart position x_d"),
)

#: The tenth contract column; every controller reports it first among its diagnostics.
CONTROLLER_FIELD = Field("controller", "", "integer",
                         "index of the active control law in the controller's bank (0 for a single law)")

#: The CSV contract: these columns come first, in this order, in every CSV.
CONTRACT_COLUMNS: tuple[str, ...] = tuple(f.name for f in STATE_FIELDS) + (CONTROLLER_FIELD.name,)


def record_fields(diagnostics: tuple[Field, ...], extra: tuple[Field, ...] = ()) -> tuple[Field, ...]:
    """The row of a run: STATE_FIELDS, then the controller's diagnostics (CONTROLLER_FIELD first),
    then ``extra`` (the sensor's reading and the estimate, when there are any)."""
    if not diagnostics or diagnostics[0] != CONTROLLER_FIELD:
        raise ValueError("a controller's diagnostics must start with CONTROLLER_FIELD (the contract's "
                         "'controller' column)")
    names = [f.name for f in STATE_FIELDS + tuple(diagnostics) + tuple(extra)]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"diagnostic field names clash with the row's: {dup}")
    return STATE_FIELDS + tuple(diagnostics) + tuple(extra)


def csv_columns(fields: tuple[Field, ...], timings: bool = False) -> tuple[str, ...]:
    """The CSV's columns for a row of ``fields``: all but wall-clock ones unless ``timings``."""
    return tuple(f.name for f in fields if timings or not f.wall_clock)


@dataclass(frozen=True)
class CaseInfo:
    """Identifies one run (one case of one scenario) for the logs' metadata."""

    scenario: str
    case: str  # "A".."D"
    plant: str  # "mujoco" or "ode"
    controller: str  # a name in gsmpc.control.CONTROLLERS
    seed: int
    x_d: float  # [m]
    duration: float  # [s]
    Ts: float  # control sample time [s]
    pole_half_length: float  # l of the simulated plant [m]; the pole is 2 l long
    fields: tuple[Field, ...] = STATE_FIELDS + (CONTROLLER_FIELD,)  # the row of this run
    controller_info: dict[str, Any] = field(default_factory=dict)  # e.g. the operating angles
    settings: dict[str, Any] = field(default_factory=dict)  # controller settings, flat
    versions: dict[str, str] = field(default_factory=dict)  # package versions
    timings: bool = False  # wall-clock fields written too
    start_time_ns: int = 0  # wall-clock start of the run [ns since the Unix epoch]

    @property
    def logged_fields(self) -> tuple[Field, ...]:
        """The fields a log writes: wall-clock ones only with ``timings``."""
        return tuple(f for f in self.fields if self.timings or not f.wall_clock)


class CaseSink(Protocol):
    """A per-case log writer (CSV, MCAP, the live Rerun stream). The runner calls begin, then
    record / event in time order, then exactly one of finish (the case ended, normally or
    stopped early) or abort (an error: remove what is incomplete)."""

    def begin(self, info: CaseInfo) -> None: ...

    def record(self, row: dict[str, Any]) -> None:
        """One control step; keys are the names in ``info.fields``."""
        ...

    def event(self, t: float, text: str, level: str = "info") -> None:
        """A discrete event at sim time t [s]: a controller switch, a disturbance start or end."""
        ...

    def finish(self, result: Any) -> list:
        """Complete the files (result: the CaseResult, its trace and metrics); returns their paths."""
        ...

    def abort(self) -> None: ...


class RecorderSink:
    """A per-case sink backed by a recorder (an object with begin_case, record, event, end_case,
    close and abandon, as the MCAP and Rerun writers are): the adapter both share."""

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder

    def begin(self, info: CaseInfo) -> None:
        self.recorder.begin_case(info)

    def record(self, row: dict[str, Any]) -> None:
        self.recorder.record(row)

    def event(self, t: float, text: str, level: str = "info") -> None:
        self.recorder.event(t, text, level)

    def finish(self, result: Any) -> list:
        done = len(getattr(self.recorder, "paths", []))
        self.recorder.end_case(result.metrics, interrupted=result.interrupted)
        self.recorder.close()
        return list(getattr(self.recorder, "paths", []))[done:]

    def abort(self) -> None:
        self.recorder.abandon()


class ScenarioSink(Protocol):
    """A per-scenario writer (metrics.json, the figure, the Rerun recording): called once with
    every finished case of the scenario, in the parent process."""

    def write(self, run: Any) -> list:
        """Write the scenario's file(s) from a ``ScenarioRun``; returns their paths."""
        ...
