"""Logs: the record table, the sink protocol and registry, safe files, and the writers (CSV, MCAP
for Foxglove, Rerun, the figure, metrics.json)."""

from .files import WriteError, jsonable
from .records import CONTRACT_COLUMNS, CONTROLLER_FIELD, STATE_FIELDS, CaseInfo, Field, record_fields
from .sinks import SINKS, SinkContext, SinkSpec, make_sink

__all__ = ["WriteError", "jsonable", "CONTRACT_COLUMNS", "CONTROLLER_FIELD", "STATE_FIELDS", "CaseInfo", "Field",
           "record_fields", "SINKS", "SinkContext", "SinkSpec", "make_sink"]
