"""The row contract (gsmpc.model.fields): the plant's columns first, in the CSV contract's order,
then the controller's diagnostics with its 'controller' column first, then the extras."""

import pytest

from gsmpc.logs import records
from gsmpc.model.fields import CONTRACT_COLUMNS, CONTROLLER_FIELD, STATE_FIELDS, Field, record_fields


def test_the_contract_columns_in_order():
    assert CONTRACT_COLUMNS == ("t", "x", "x_dot", "theta", "theta_dot", "u", "f_m", "f_M", "x_ref",
                                "controller")
    assert CONTROLLER_FIELD.kind == "integer"
    assert all(f.kind == "number" and not f.wall_clock for f in STATE_FIELDS)


def test_record_fields_joins_state_diagnostics_and_extras():
    diag = (CONTROLLER_FIELD, Field("cost", "", "number", "the QP's cost"))
    extra = (Field("x_hat", "m", "number", "estimated cart position"),)
    assert record_fields(diag, extra) == STATE_FIELDS + diag + extra


@pytest.mark.parametrize("diag", [(), (Field("cost", "", "number", "c"), CONTROLLER_FIELD)])
def test_the_controller_column_must_come_first(diag):
    with pytest.raises(ValueError) as e:
        record_fields(diag)
    assert str(e.value) == ("a controller's diagnostics must start with CONTROLLER_FIELD (the contract's "
                            "'controller' column)")


def test_names_must_not_clash():
    with pytest.raises(ValueError, match=r"\['x'\]"):
        record_fields((CONTROLLER_FIELD, Field("x", "m", "number", "again")))


def test_the_logs_still_export_the_moved_names():
    assert records.Field is Field and records.record_fields is record_fields
    assert records.CONTROLLER_FIELD is CONTROLLER_FIELD and records.STATE_FIELDS is STATE_FIELDS
