"""The registry of log sinks: each output registers once, with its scope (per case or per scenario).

A per-case sink follows ``records.CaseSink`` and runs where the case runs (a worker process); a
per-scenario sink follows ``records.ScenarioSink`` and runs in the parent once every case of the
scenario is done. The CLI's ``--no-NAME`` flags come from this table.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..registry import Entry, Registry

__all__ = ["SinkSpec", "SinkContext", "SINKS", "make_sink", "CASE", "SCENARIO"]

CASE, SCENARIO = "case", "scenario"


@dataclass(frozen=True)
class SinkSpec(Entry):
    """A sink's entry: ``target`` "module:class", imported on first use, whose
    ``for_run(SinkContext)`` makes the sink; ``help``; and the sink's own fields."""

    scope: str = CASE  # CASE or SCENARIO
    optional: bool = True  # a --no-NAME flag switches it off (--NAME switches it on when not default)
    default: bool = True  # on unless switched off
    #: the compute of a per-case sink's row [CPU s per control step] (the runner's work estimate;
    #: measured with ``python -m tools.bench``, section "jobs"); 0: not measured, negligible
    row_cost: float = 0.0
    #: a per-scenario sink written in its own process beside the run: the modules that process
    #: imports at its start (see gsmpc.study.runner); (): written in the parent
    background: tuple[str, ...] = ()


@dataclass(frozen=True)
class SinkContext:
    """What a sink needs to know of the run besides the case: where to write, and the ids that tie
    the Rerun pieces of one scenario together."""

    out_dir: Path
    scenario: str
    recording_id: str | None = None
    connect_url: str | None = None


#: name -> SinkSpec, one line per sink. The figure (matplotlib costs ~0.3 s to import and ~0.6 s
#: to draw a scenario, as long as a short run's whole simulation) is written in its own process,
#: started with the run so that its imports overlap the cases; the Rerun recording stays in the
#: parent: for its ~0.2 s another process was no measurable gain on two loaded cores.
SINKS: Registry[SinkSpec] = Registry("sink", {
    "csv": SinkSpec("gsmpc.logs.csv_sink:CsvSink", "A.csv ... D.csv, one row per control step", CASE,
                    optional=False, row_cost=60e-6),
    "video": SinkSpec("gsmpc.logs.video:VideoSink", "A.mp4 ... D.mp4, the plant rendered by MuJoCo (EGL or OSMesa)",
                      CASE, default=False),
    "mcap": SinkSpec("gsmpc.logs.mcap_sink:McapSink", "A.mcap ... D.mcap for Foxglove", CASE, row_cost=240e-6),
    "rerun": SinkSpec("gsmpc.logs.rerun_sink:RerunFileSink", "NAME.rrd, the cases side by side in Rerun", SCENARIO),
    "rerun-live": SinkSpec("gsmpc.logs.rerun_sink:RerunLiveSink",
                           "stream each case to a running viewer (--rerun-connect)", CASE, optional=False,
                           default=False),
    "figure": SinkSpec("gsmpc.logs.figure:FigureSink", "NAME.png, the paper's figure layout", SCENARIO,
                       background=("gsmpc.logs.figure", "matplotlib.pyplot")),
    "metrics": SinkSpec("gsmpc.logs.metrics_sink:MetricsSink", "metrics.json, figures and verdicts", SCENARIO,
                        optional=False),
})


def make_sink(name: str, ctx: SinkContext):
    """The sink registered as ``name``, made for the run ``ctx``."""
    return SINKS.load(name).for_run(ctx)
