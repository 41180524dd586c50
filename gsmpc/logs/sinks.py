"""The registry of log sinks: each output registers once, with its scope (per case or per scenario).

A per-case sink follows ``records.CaseSink`` and runs where the case runs (a worker process); a
per-scenario sink follows ``records.ScenarioSink`` and runs in the parent once every case of the
scenario is done. The CLI's ``--no-NAME`` flags come from this table.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

__all__ = ["SinkSpec", "SinkContext", "SINKS", "make_sink", "CASE", "SCENARIO"]

CASE, SCENARIO = "case", "scenario"


@dataclass(frozen=True)
class SinkSpec:
    scope: str  # CASE or SCENARIO
    target: str  # "module:factory", imported on first use; factory(SinkContext) -> sink
    help: str
    optional: bool = True  # a --no-NAME flag switches it off (--NAME switches it on when not default)
    default: bool = True  # on unless switched off


@dataclass(frozen=True)
class SinkContext:
    """What a sink needs to know of the run besides the case: where to write, and the ids that tie
    the Rerun pieces of one scenario together."""

    out_dir: Path
    scenario: str
    recording_id: str | None = None
    connect_url: str | None = None


SINKS: dict[str, SinkSpec] = {
    "csv": SinkSpec(CASE, "gsmpc.logs.csv_sink:CsvSink", "A.csv ... D.csv, one row per control step", optional=False),
    "video": SinkSpec(CASE, "gsmpc.logs.video:VideoSink", "A.mp4 ... D.mp4, the plant rendered by MuJoCo (EGL or OSMesa)", default=False),
    "mcap": SinkSpec(CASE, "gsmpc.logs.mcap_sink:McapSink", "A.mcap ... D.mcap for Foxglove"),
    "rerun": SinkSpec(SCENARIO, "gsmpc.logs.rerun_sink:RerunFileSink", "NAME.rrd, the cases side by side in Rerun"),
    "rerun-live": SinkSpec(CASE, "gsmpc.logs.rerun_sink:RerunLiveSink",
                           "stream each case to a running viewer (--rerun-connect)", optional=False, default=False),
    "figure": SinkSpec(SCENARIO, "gsmpc.logs.figure:FigureSink", "NAME.png, the paper's figure layout"),
    "metrics": SinkSpec(SCENARIO, "gsmpc.logs.metrics_sink:MetricsSink", "metrics.json, figures and verdicts",
                        optional=False),
}


def make_sink(name: str, ctx: SinkContext):
    try:
        target = SINKS[name].target
    except KeyError:
        raise ValueError(f"unknown sink {name!r}; valid sinks: {', '.join(SINKS)}") from None
    module, factory = target.split(":")
    return getattr(importlib.import_module(module), factory).for_run(ctx)
