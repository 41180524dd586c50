"""Benchmark of the sweep engine: throughput with 1 and 2 Dask workers, the cost per run against
``run_case`` alone, bytes per row, and (with --shipped) the wall time of the shipped sweeps.
A benchmark, not a timed test: it prints its figures, the machine and its load, and the goals as
PASS/MISS; it never fails on a number.

Usage (from the repository root)::

    python -m tools.bench_sweep                 # ~2-4 min on 2 idle cores
    python -m tools.bench_sweep --runs 20       # quicker, noisier
    python -m tools.bench_sweep --shipped       # also run the three shipped sweeps (minutes)
    python -m tools.bench_sweep --out docs/bench_sweep.json

What is measured (one machine, one run; compare only figures of the same run):

1. ``run_case`` alone: RUNS runs of gauss_xd20 case D (seeds 0..RUNS-1, BENCH_DURATION s each,
   GSMPC) in this process, on one plant and one controller built beforehand: seconds per run.
2. The same RUNS runs as a sweep on a LocalCluster of 1 and of 2 single-threaded worker processes,
   through ``--scheduler`` (``run_sweep(scheduler=...)``) on a cluster started here and warmed up
   (each worker builds its plant and controller first, as it does once per sweep). The sweep's
   time counts from the first task submitted to the last part file written. Cost per run = sweep
   time x workers / RUNS, against (1), measured just before; speed-up = time(1) / time(2).
   On a shared machine wall times follow the other processes' load, so the CPU time per run is
   given too (``time.process_time`` inside the tasks against the same in (1)): it is what the
   engine adds, whatever the load. Task overhead = 1 - (time inside run_case) / (time inside
   the tasks), from the workers.
3. Bytes per row: the dataset's Parquet bytes / rows.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from gsmpc.control.base import Controller, ControllerConfig
from gsmpc.plant import make_plant
from gsmpc.study.loop import run_case
from gsmpc.sweep.engine import run_sweep
from gsmpc.sweep.spec import load_sweep, parse_sweep, shipped_sweeps

from .machine import describe, loadavg, machine

#: Simulated seconds per benchmark run: long enough that a run (some 0.2-0.4 s) dwarfs a task's
#: fixed cost, short enough that the benchmark takes minutes. The shipped sweeps use 10-30 s.
BENCH_DURATION = 10.0  # [s]
#: Runs per measurement (1 and 2 workers alike).
RUNS = 60
GOAL_SPEEDUP = 1.8
GOAL_COST = 1.1


def spec(runs: int):
    doc = {"sweep": {"name": "bench", "scenario": "gauss_xd20", "case": "D", "controllers": ["gsmpc"],
                     "set": {"duration": BENCH_DURATION},
                     "axis": [{"key": "seed", "grid": {"start": 0, "stop": runs - 1, "num": runs}}]}}
    return parse_sweep(doc, "bench")


def alone(sp) -> tuple[float, float]:
    """(wall, CPU) seconds per run of run_case in this process, plant and controller built beforehand."""
    controller = Controller(ControllerConfig(kind="gsmpc"))
    plant = make_plant("mujoco", sp.scenarios[0].plant_params)
    run_case(sp.scenarios[0], sp.case, plant, controller, stop_on_fall=True)  # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    for sc in sp.scenarios:
        run_case(sc, sp.case, plant, controller, stop_on_fall=True)
    n = len(sp.scenarios)
    return (time.perf_counter() - t0) / n, (time.process_time() - c0) / n


def warm(scenario) -> int:
    """On a worker: build its plant and controller (once per sweep in real use)."""
    from gsmpc.sweep.engine import WORKER_CACHE

    WORKER_CACHE.plant("mujoco", scenario.plant_params)
    WORKER_CACHE.controller(ControllerConfig(kind="gsmpc"))
    return os.getpid()


def on_cluster(sp, workers: int, out: Path) -> dict:
    import logging

    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        startup = time.perf_counter() - t0
        client.run(warm, sp.scenarios[0])
        res = run_sweep(sp, out, scheduler=cluster.scheduler_address, workers=workers)
    size = sum(p.stat().st_size for p in res.path.rglob("part-*.parquet"))
    n = max(1, res.written)
    return {"workers": workers, "rows": res.written, "batches": res.batches, "run_wall": res.run_wall,
            "startup": startup, "task_overhead": 1 - res.busy / res.task_wall if res.task_wall else float("nan"),
            "per_run": res.run_wall * workers / n, "cpu_per_run": res.task_cpu / n, "bytes_per_row": size / n,
            "parts": len(res.parts)}


def shipped(out: Path, workers: int) -> list[dict]:
    rows = []
    for name in shipped_sweeps():
        sp = load_sweep(name)
        l0 = loadavg()
        res = run_sweep(sp, out, workers=workers)
        size = sum(p.stat().st_size for p in res.path.rglob("part-*.parquet"))
        rows.append({"sweep": name, "runs": res.written, "total_wall": res.wall, "run_wall": res.run_wall,
                     "cpu_in_runs": res.busy, "bytes_per_row": size / max(1, res.written), "load_before": l0,
                     "load_after": loadavg()})
        print(f"  {name:>10}: {res.written} runs in {res.wall:.1f} s ({res.run_wall:.1f} s running, "
              f"{res.busy:.0f} s in run_case), {size / max(1, res.written):.0f} B/row, load {l0} -> {loadavg()}",
              flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=RUNS)
    ap.add_argument("--shipped", action="store_true", help="also time the shipped sweeps")
    ap.add_argument("--out", type=Path, help="write the figures as JSON here")
    args = ap.parse_args()
    m = machine()
    print(f"machine: {describe(m)}")
    print(f"load average at start: {loadavg()}  (other processes share these cores: read the figures with it)")
    sp = spec(args.runs)
    out = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    figures: dict = {"machine": m, "runs": args.runs, "duration": BENCH_DURATION, "load_start": loadavg()}
    try:
        results = []
        for w in (1, 2):
            t_alone, c_alone = alone(sp)
            print(f"run_case alone: {t_alone * 1e3:.0f} ms wall, {c_alone * 1e3:.0f} ms CPU per {BENCH_DURATION:g} s "
                  f"run (load {loadavg()})", flush=True)
            r = on_cluster(sp, w, out / f"w{w}")
            r.update(load=loadavg(), alone=t_alone, alone_cpu=c_alone, cost=r["per_run"] / t_alone,
                     cost_cpu=r["cpu_per_run"] / c_alone)
            results.append(r)
            print(f"{w} worker(s): {r['rows']} runs in {r['run_wall']:.2f} s ({r['rows'] / r['run_wall']:.2f} runs/s; "
                  f"cluster start {r['startup']:.1f} s), {r['batches']} tasks, task overhead "
                  f"{100 * r['task_overhead']:.2f} %, cost per run {r['per_run'] * 1e3:.0f} ms wall = "
                  f"{r['cost']:.2f}x run_case alone, {r['cpu_per_run'] * 1e3:.0f} ms CPU = {r['cost_cpu']:.3f}x "
                  f"(load {r['load']})", flush=True)
        figures["cluster"] = results
        speedup = results[0]["run_wall"] / results[1]["run_wall"]
        cost = results[0]["cost"]
        figures.update(speedup=speedup, cost_ratio=cost, cost_ratio_cpu=results[0]["cost_cpu"],
                       runs_per_core_second=1 / results[0]["cpu_per_run"],
                       sim_seconds_per_core_second=BENCH_DURATION / results[0]["cpu_per_run"],
                       bytes_per_row=results[1]["bytes_per_row"])
        print()
        print("| figure | value | goal |")
        print("|---|---|---|")
        print(f"| throughput, 1 worker | {results[0]['rows'] / results[0]['run_wall']:.2f} runs/s | |")
        print(f"| throughput, 2 workers | {results[1]['rows'] / results[1]['run_wall']:.2f} runs/s | |")
        print(f"| speed-up 2 vs 1 worker | {speedup:.2f}x | >= {GOAL_SPEEDUP}x "
              f"{'PASS' if speedup >= GOAL_SPEEDUP else 'MISS'} |")
        print(f"| cost per run / run_case alone, wall (1 worker) | {cost:.3f}x | <= {GOAL_COST}x "
              f"{'PASS' if cost <= GOAL_COST else 'MISS'} |")
        print(f"| cost per run / run_case alone, CPU (1 / 2 workers) | {results[0]['cost_cpu']:.3f}x / "
              f"{results[1]['cost_cpu']:.3f}x | <= {GOAL_COST}x |")
        print(f"| task overhead inside tasks (1 / 2 workers) | {100 * results[0]['task_overhead']:.2f} % / "
              f"{100 * results[1]['task_overhead']:.2f} % | < 5 % |")
        print(f"| runs per core-second, CPU ({BENCH_DURATION:g} s runs) | {figures['runs_per_core_second']:.2f} | |")
        print(f"| simulated seconds per core-second, CPU | {figures['sim_seconds_per_core_second']:.1f} | |")
        print(f"| bytes per row (Parquet, {results[1]['parts']} part files) | {figures['bytes_per_row']:.0f} | |")
        if args.shipped:
            print("\nshipped sweeps, 2 workers:")
            figures["shipped"] = shipped(out / "shipped", 2)
        figures["load_end"] = loadavg()
        print(f"\nload average at end: {figures['load_end']}")
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if args.out:
        args.out.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
