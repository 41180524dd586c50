"""The scenario's ``metrics.json``: what ran, with which settings and versions, and each case's
figures and verdict (the documented format: docs/logs.md)."""

from __future__ import annotations

from pathlib import Path

from .files import write_json

__all__ = ["MetricsSink", "metrics_doc"]


def metrics_doc(run) -> dict:
    sc = run.scenario
    return {
        "scenario": sc.name,
        "description": sc.description,
        "plant": run.plant,
        "controller": run.controller,
        "seed": run.seed,
        "duration": run.duration,
        "interrupted": run.interrupted,
        **run.meta,
        "cases": {
            r.case: {"passed": r.passed, "failures": r.failures, "wall_time": r.wall_time, **r.metrics}
            for r in run.results
        },
    }


class MetricsSink:
    @classmethod
    def for_run(cls, ctx) -> "MetricsSink":
        return cls(ctx.out_dir)

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)

    def write(self, run) -> list[Path]:
        return [write_json(self.out_dir / "metrics.json", metrics_doc(run))]
