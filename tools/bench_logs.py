"""Benchmark of the log writers: MCAP and Rerun cost per row, amortised, and the video's cost per
frame. A benchmark, not a timed unit test: it prints the figures and the machine, and the goals
(MCAP <= 8 us per row, Rerun <= 3 us per row, amortised) as PASS/MISS; it never fails.

Usage (from the repository root)::

    python -m tools.bench_logs                  # pulse_xd20, its four cases, 30 s each
    python -m tools.bench_logs --video          # also the rendered video (MUJOCO_GL=egl or osmesa)
    python -m tools.bench_logs --profile mcap   # cProfile of the MCAP sink's record() + finish()

What is timed: the cases are run once with no log sink (the CSV only, which the study always
writes), then each sink is fed the finished cases the way the study feeds it: the MCAP sink per
case (begin, record() per row with the events between, finish), the Rerun file sink per scenario
(write() of the four cases), the video sink per case. "Per row" is the whole time (finish and
file writes and the fsync included) divided by the rows, as wall time and as this process's
CPU time (which a loaded machine inflates less). The best of ``--repeat`` runs is reported.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from .machine import describe, loadavg

MCAP_GOAL_US = 8.0  # the MCAP writer's goal [us per row]
RERUN_GOAL_US = 3.0  # the Rerun writer's goal [us per row]


def run_cases(scenario: str, duration: float | None, out: Path):
    from gsmpc.study.runner import RunOptions, run_study
    from gsmpc.study.scenarios import SCENARIOS

    opts = RunOptions(out=out, sinks=("csv",), duration=duration, jobs=1)
    res = run_study([SCENARIOS[scenario]], opts)
    return SCENARIOS[scenario], res.results


def rows_of(res):
    names = list(res.trace)
    cols = [res.trace[n].tolist() for n in names]
    return [dict(zip(names, vals)) for vals in zip(*cols)]


def feed_case(sink, res, rows) -> None:
    """What run_case does with a case sink: begin, the rows with the events between, finish."""
    events = list(res.events)
    sink.begin(res.info)
    for row in rows:
        while events and events[0][0] <= row["t"] + 1e-9:
            sink.event(*events.pop(0))
        sink.record(row)
    for ev in events:
        sink.event(*ev)
    sink.finish(res)


def timed(fn, repeat: int, profile: bool = False) -> tuple[float, float]:
    """Best (wall time, CPU time of this process) [s] of ``fn()`` over ``repeat`` runs. On a
    loaded machine the wall time counts the waits for a core; the CPU time mostly does not."""
    best_wall = best_cpu = float("inf")
    for _ in range(repeat):
        prof = cProfile.Profile() if profile else None
        t0, c0 = time.perf_counter(), time.process_time()
        if prof:
            prof.enable()
        fn()
        if prof:
            prof.disable()
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
        if prof:
            pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
    return best_wall, best_cpu


def time_case_sink(make, results, all_rows, repeat: int, profile: bool = False) -> tuple[float, float]:
    """Best (wall, CPU) time [s] of feeding every case to a fresh sink from ``make()``."""
    def run():
        for res, rows in zip(results, all_rows):
            feed_case(make(), res, rows)
    return timed(run, repeat, profile)


def verdict(wall_us: float, cpu_us: float, goal: float) -> str:
    return (f"{wall_us:6.2f} us per row wall, {cpu_us:6.2f} us CPU   goal <= {goal:g}: "
            f"{'PASS' if wall_us <= goal else 'MISS'} (wall), {'PASS' if cpu_us <= goal else 'MISS'} (CPU)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="pulse_xd20")
    ap.add_argument("--duration", type=float, default=None, help="seconds per case (default: the scenario's)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--video", action="store_true", help="also time the rendered video")
    ap.add_argument("--profile", choices=["mcap", "rerun", "video"], help="cProfile one writer")
    a = ap.parse_args(argv)

    print(f"machine: {describe()}")
    print(f"start: load average {loadavg()}")
    from gsmpc.logs.mcap_sink import McapSink
    from gsmpc.logs.rerun_sink import RerunFileSink
    from gsmpc.study.runner import ScenarioRun

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scenario, results = run_cases(a.scenario, a.duration, tmp / "sim")
        start_ns = time.time_ns()
        results = [replace(r, info=replace(r.info, start_time_ns=start_ns)) for r in results]
        all_rows = [rows_of(r) for r in results]
        n_rows = sum(len(r) for r in all_rows)
        print(f"{a.scenario}: {len(results)} cases, {n_rows} rows")

        out = tmp / "mcap"
        out.mkdir()
        wall, cpu = time_case_sink(lambda: McapSink(out), results, all_rows, a.repeat, a.profile == "mcap")
        size = sum(p.stat().st_size for p in out.glob("*.mcap"))
        print(f"MCAP : {verdict(wall / n_rows * 1e6, cpu / n_rows * 1e6, MCAP_GOAL_US)}  "
              f"({wall * 1e3:.1f} ms, {size / 1e6:.2f} MB for {len(results)} files)")

        run = ScenarioRun(scenario, results, "mujoco", {}, "gsmpc", 0, results[0].info.duration, False)
        out = tmp / "rrd"
        wall, cpu = timed(lambda: RerunFileSink(out).write(run), a.repeat, a.profile == "rerun")
        size = (out / f"{a.scenario}.rrd").stat().st_size
        print(f"Rerun: {verdict(wall / n_rows * 1e6, cpu / n_rows * 1e6, RERUN_GOAL_US)}  "
              f"({wall * 1e3:.1f} ms, {size / 1e6:.2f} MB)")

        if a.video:
            from gsmpc.logs.video import FRAME_RATE, FRAME_SIZE, VideoSink

            out = tmp / "video"
            out.mkdir()
            sinks = []

            def make():
                s = VideoSink(out)
                sinks.append(s)
                return s

            t, _ = time_case_sink(make, results, all_rows, 1, a.profile == "video")
            frames = sum(s.frames for s in sinks)
            render = sum(s.render_seconds for s in sinks)
            encode = sum(s.encode_seconds for s in sinks)
            print(f"video: {FRAME_SIZE[0]}x{FRAME_SIZE[1]} at {FRAME_RATE:g} fps, {frames} frames, "
                  f"OpenGL {sinks[0].backend if sinks else '?'}: "
                  f"{t / frames * 1e3:.2f} ms per frame in all (render {render / frames * 1e3:.2f} ms, "
                  f"encode {encode / frames * 1e3:.2f} ms), {t / n_rows * 1e6:.1f} us per row")
    print(f"end: load average {loadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
