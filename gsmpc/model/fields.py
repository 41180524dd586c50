"""The row contract: one column of a run's records (Field), the plant's columns every row starts
with (STATE_FIELDS, in the CSV contract's order), the controller's column (CONTROLLER_FIELD), and
the rule that joins them into a run's row (record_fields).

It lives on the model floor because the controllers and estimators describe their diagnostics in
it; the log writers (gsmpc.logs) read it too, so neither side depends on the other. Signs and units:
docs/conventions.md."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Field", "STATE_FIELDS", "CONTROLLER_FIELD", "CONTRACT_COLUMNS", "record_fields"]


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
