"""What a run records at each control step: the field table shared by the CSV, MCAP and Rerun logs,
and the Recorder interface that every log writer implements."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ["Field", "FIELDS", "CSV_COLUMNS", "CaseInfo", "Recorder"]


@dataclass(frozen=True)
class Field:
    name: str
    unit: str
    kind: str  # "number", "integer", "string" or "boolean" (JSON Schema types)
    description: str


#: One row per control step. The first ten are the CSV contract, in this order.
FIELDS: tuple[Field, ...] = (
    Field("t", "s", "number", "simulation time at the start of the control step"),
    Field("x", "m", "number", "cart position"),
    Field("x_dot", "m/s", "number", "cart velocity"),
    Field("theta", "rad", "number", "pole angle, 0 upright, > 0 leans toward -x"),
    Field("theta_dot", "rad/s", "number", "pole angular velocity"),
    Field("u", "N", "number", "driving force on the cart, held over the control step"),
    Field("f_m", "N", "number", "disturbance on the pole's centre of mass (along -x when > 0), at t"),
    Field("f_M", "N", "number", "disturbance on the cart (along -x when > 0), at t"),
    Field("x_ref", "m", "number", "the scenario's desired cart position x_d"),
    Field("controller", "", "integer", "index of the active MPC in the bank (0-6 for the GSMPC)"),
    Field("theta_i", "rad", "number", "operating angle of the active MPC"),
    Field("x_target", "m", "number", "target the MPC sees (x_d after the reference governor)"),
    Field("qp_status", "", "string", "OSQP status of the step's QP, or 'fallback: ...'"),
    Field("solve_time", "s", "number", "wall time of the controller step (schedule + QP)"),
    Field("qp_iter", "", "integer", "OSQP iterations"),
    Field("fallback", "", "boolean", "true when u is not this step's QP solution"),
)

CSV_COLUMNS: tuple[str, ...] = tuple(f.name for f in FIELDS)


@dataclass(frozen=True)
class CaseInfo:
    """Identifies one run (one case of one scenario) for the logs' metadata."""

    scenario: str
    case: str  # "A".."D"
    plant: str  # "mujoco" or "ode"
    controller: str  # "gsmpc" or "single"
    seed: int
    x_d: float  # [m]
    duration: float  # [s]
    Ts: float  # control sample time [s]
    operating_angles: tuple[float, ...]  # [rad]
    pole_half_length: float  # l [m]; the pole is 2 l long
    settings: dict[str, Any] = field(default_factory=dict)  # controller settings, flat
    versions: dict[str, str] = field(default_factory=dict)  # package versions


class Recorder(Protocol):
    """A log writer. The sim calls, per scenario: begin_case, record* / event*, end_case, for each
    case, then close() exactly once, also when the run is interrupted (then end_case is called
    with interrupted=True for the case in progress before close)."""

    def begin_case(self, info: CaseInfo) -> None: ...

    def record(self, row: dict[str, Any]) -> None:
        """One control step; keys are the names in FIELDS."""
        ...

    def event(self, t: float, text: str, level: str = "info") -> None:
        """A discrete event at sim time t [s]: a controller switch, a disturbance start or end."""
        ...

    def end_case(self, metrics: dict[str, Any], interrupted: bool = False) -> None: ...

    def close(self) -> None: ...
