"""The command line ``python -m gsmpc.sweep``: run a sweep file on Dask, or plot a sweep's results.

    python -m gsmpc.sweep SPEC.toml [--out runs/sweeps] [--scheduler tcp://HOST:8786] [--resume] [--workers N]
    python -m gsmpc.sweep plot RESULTS [--x KEY --y KEY] [--kind auto|heatmap|roa|cdf] [--out DIR]

Exit status: 0 done, 2 bad input (the message names the key; also ``--resume`` into a dataset
of another sweep, naming what differs), 1 a failure while running or writing (also a
``--scheduler`` that is not a Dask scheduler or does not answer within
``engine.SCHEDULER_TIMEOUT``: the address is well formed, the peer is at fault; and a dataset
that another sweep is writing: one sweep at a time per dataset, the input is fine and the same
command works once the other ends), 128 + N when stopped by signal N, at any moment, the
LocalCluster's start included (the finished rows are kept; ``--resume`` goes on). ``--workers``
above the number of cores is capped, and said.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Sequence

from ..command import EXIT_BAD_INPUT, EXIT_FAILED, STOP_SIGNALS, StopOnSignals, error
from ..study.loop import StopToken

__all__ = ["main", "build_parser", "build_plot_parser", "EXIT_BAD_INPUT", "EXIT_FAILED", "STOP_SIGNALS",
           "DEFAULT_OUT"]

PROG = "gsmpc.sweep"
DEFAULT_OUT = Path("runs") / "sweeps"


def build_parser() -> argparse.ArgumentParser:
    from .spec import shipped_sweeps

    p = argparse.ArgumentParser(
        prog="python -m gsmpc.sweep",
        description="Run a sweep file: every (controller, point) as one closed-loop run on Dask; the rows go to "
                    "OUT/NAME.parquet. `python -m gsmpc.sweep plot RESULTS` draws its figures.",
        epilog=f"shipped sweeps (give the name instead of a file): {', '.join(shipped_sweeps())}")
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep file (keys: docs/robustness.md), or a shipped name")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help="run on this existing Dask cluster (default: a LocalCluster started and stopped here)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="LocalCluster worker processes (default and at most: one per core); with --scheduler, wait "
                        "for N workers")
    p.add_argument("--resume", action="store_true", help="keep the rows already in the dataset and run the rest")
    p.add_argument("--batch", type=int, metavar="N", help="runs per task (default: sized to ~4 s of compute)")
    p.add_argument("--flush", type=float, metavar="S",
                   help="write the finished rows every S seconds (default 10; 0: after every batch)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def build_plot_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m gsmpc.sweep plot",
                                description="Figures of a sweep's Parquet dataset (PNG, matplotlib Agg).")
    p.add_argument("results", type=Path, metavar="RESULTS", help="a sweep's dataset, OUT/NAME.parquet")
    p.add_argument("--x", metavar="KEY", help="axis on x (default: the first axis)")
    p.add_argument("--y", metavar="KEY", help="axis on y (default: the second axis)")
    p.add_argument("--kind", choices=("auto", "heatmap", "roa", "cdf", "line"), default="auto",
                   help="auto: roa for initial.theta x initial.theta_dot, heatmap for two axes, cdf for a seed axis, "
                        "line (metrics against the axis) for another single axis")
    p.add_argument("--out", type=Path, metavar="DIR", help="folder of the PNGs (default: beside RESULTS)")
    return p


def _fail(msg: str, code: int = EXIT_BAD_INPUT) -> int:
    return error(PROG, msg, code)


class _Progress:
    """A rich progress bar on stderr when it is a terminal; a line per ~10 % otherwise."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None
        self.task = None
        self.next_pct = 10
        self.t0 = time.perf_counter()

    def start(self, info: dict) -> None:
        print(f"gsmpc.sweep: {info['workers']} worker(s) at {info['scheduler']}; dashboard: "
              f"{info['dashboard'] or 'none (pip install bokeh to serve it)'}", file=sys.stderr, flush=True)
        print(f"gsmpc.sweep: {info['todo']} run(s) in {info['batches']} batch(es)"
              + (f", {info['skipped']} already done" if info["skipped"] else ""), file=sys.stderr, flush=True)
        if self.quiet:
            return
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn
            self.bar = Progress("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                TimeRemainingColumn(), console=Console(stderr=True), transient=False)
            self.bar.start()
            self.task = self.bar.add_task("runs", total=info["todo"])

    def update(self, done: int, todo: int) -> None:
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.update(self.task, completed=done)
        elif todo and 100 * done / todo >= self.next_pct:
            print(f"gsmpc.sweep: {done}/{todo} runs ({time.perf_counter() - self.t0:.0f} s)", file=sys.stderr,
                  flush=True)
            while self.next_pct <= 100 * done / todo:
                self.next_pct += 10

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def _summary(res) -> str:
    from . import dataset

    lines = [f"gsmpc.sweep: {res.written} row(s) written"
             + (f", {res.skipped} kept from before" if res.skipped else "")
             + f" in {res.wall:.1f} s -> {res.path}"
             + (" (the dataset is as it was)" if res.stopped and not res.written
                else " (incomplete: --resume runs the rest)" if res.stopped else "")]
    try:
        t = dataset.read_table(res.path, [dataset.PARTITION, "fell", "passed"]).to_pylist()
    except Exception:  # nothing written yet
        t = []
    by: dict[str, list[int]] = {}
    for r in t:
        c = by.setdefault(r[dataset.PARTITION], [0, 0, 0])
        c[0] += 1
        c[1] += bool(r["fell"])
        c[2] += bool(r["passed"])
    for name, (n, fell, ok) in by.items():
        lines.append(f"  {name:>10}: {n} rows, {fell} fell, {ok} passed the study's criteria")
    return "\n".join(lines)


_T_START = time.perf_counter()


def _building_points(done: int, total: int) -> None:
    print(f"gsmpc.sweep: building the points: {done}/{total} ({time.perf_counter() - _T_START:.0f} s)",
          file=sys.stderr, flush=True)


def run_main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(argv)
    stop = StopToken()
    # From the start: a stop signal is a clean stop at every moment (the imports, the start of the
    # cluster, the runs), never a traceback; a second one stops the waiting for the workers.
    with StopOnSignals(stop, PROG, "stopping; the finished rows are kept (--resume runs the rest)",
                       second_interrupts=True) as sig:
        return _run(args, stop, sig)
    return sig.code()  # a second signal ended the wait


def _run(args, stop: StopToken, sig: StopOnSignals) -> int:
    from .spec import SweepFileError, load_sweep

    if args.workers is not None and args.workers < 1:
        return _fail(f"--workers must be >= 1, got {args.workers}")
    if args.batch is not None and args.batch < 1:
        return _fail(f"--batch must be >= 1, got {args.batch}")
    if args.flush is not None and not args.flush >= 0:
        return _fail(f"--flush must be >= 0 seconds, got {args.flush}")
    if args.scheduler is not None and "://" not in args.scheduler:
        return _fail(f"--scheduler must be an address such as tcp://HOST:8786, got {args.scheduler!r}")
    try:
        spec = load_sweep(args.spec, _building_points)
    except SweepFileError as e:
        return _fail(str(e))
    cpus = os.cpu_count() or 1
    if args.scheduler is None and args.workers is not None and args.workers > cpus:
        print(f"gsmpc.sweep: note: --workers {args.workers} is more than the {cpus} cores here: using {cpus}",
              file=sys.stderr, flush=True)
        args.workers = cpus
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as e:
        return _fail(f"{e.name} is missing: install the sweep extra, pip install \".[sweep]\"")
    from ..logs.files import WriteError
    from .dataset import DatasetBusy, DatasetMismatch
    from .engine import FLUSH_SECONDS, SchedulerError, run_sweep

    progress = _Progress(args.quiet)
    print(f"gsmpc.sweep: {spec.name}: {len(spec.points)} point(s) x {len(spec.controllers)} controller(s) "
          f"({', '.join(spec.controllers)}) on {spec.scenario} case {spec.case}", file=sys.stderr, flush=True)
    try:
        res = run_sweep(spec, args.out, args.scheduler, args.workers, args.resume, stop, progress.start,
                        progress.update, args.batch, FLUSH_SECONDS if args.flush is None else args.flush)
    except SchedulerError as e:
        return _fail(f"--scheduler: {e}", EXIT_FAILED)
    except DatasetMismatch as e:  # --resume into a dataset of another sweep (or one it cannot check)
        return _fail(str(e))
    except DatasetBusy as e:  # another sweep holds the dataset's lock: the input is fine, try later
        return _fail(str(e), EXIT_FAILED)
    except (WriteError, OSError) as e:
        return _fail(str(e), EXIT_FAILED)
    finally:
        progress.stop()
    print(_summary(res), file=sys.stderr, flush=True)
    return sig.code(stopped=res.stopped)


def plot_main(argv: Sequence[str]) -> int:
    args = build_plot_parser().parse_args(argv)
    from .plots import PlotError, plot_results

    try:
        files = plot_results(args.results, args.kind, args.x, args.y, args.out)
    except PlotError as e:
        return _fail(str(e))
    for f in files:
        print(f)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "plot":
        return plot_main(argv[1:])
    return run_main(argv)


if __name__ == "__main__":
    sys.exit(main())
