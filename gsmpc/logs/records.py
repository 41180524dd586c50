"""What a run records: the identity of a case, the CSV's column choice, and the sink protocol that
every log writer implements. The field table itself (Field, STATE_FIELDS, CONTROLLER_FIELD,
record_fields) is gsmpc.model.fields, re-exported here."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from ..model.fields import CONTRACT_COLUMNS, CONTROLLER_FIELD, STATE_FIELDS, Field, record_fields  # noqa: F401

__all__ = ["Field", "STATE_FIELDS", "CONTROLLER_FIELD", "CaseInfo", "CaseSink", "ScenarioSink",
           "record_fields", "csv_columns", "CONTRACT_COLUMNS", "RecorderSink"]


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
