"""What a run costs with the default estimator: in the loop and in a sweep (``--only sweeps``).

- The closed loop of the throughput case (pulse_xd20 D, 30 s, GSMPC on DAQP where installed, else
  OSQP) with the project's default filter (``DEFAULT_ESTIMATOR``, the scheduled Kalman filter; the
  sensor is exact, so the filter runs beside the exact state as it would on encoders), logs off,
  against the same physics steps alone (``throughput.PhysicsFloor``, sampled between the runs).
- A sweep of those runs (one per noise seed) on a real Dask LocalCluster of two workers, through
  ``run_sweep`` as ``python -m gsmpc.sweep`` runs it: the wall time of each run on its worker (the
  dataset's ``wall_time``), against the physics; the sweep's whole wall time times its workers per
  run (the cluster's start, the scheduling and the Parquet writes included); the workers' CPU time
  per run; and from these, the core-hours that 10^6 runs of 30 s would take at each rate.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from .common import median, optional

__all__ = ["sweeps", "sweeps_goals", "sweeps_report", "LOOP_GOAL", "RUNS_FOR_HOURS"]

#: The closed loop with the default estimator, logs off, against the physics alone.
LOOP_GOAL = 1.2
#: The sweep the core-hours are given for: 10^6 runs (of the throughput case's 30 s).
RUNS_FOR_HOURS = 1_000_000

SWEEP = """
[sweep]
name = "bench_cost"
scenario = "pulse_xd20"
case = "D"
controllers = ["gsmpc"]
set = {{ duration = 30.0, "estimator.kind" = "{estimator}", "controller.solver" = "{solver}" }}

[[sweep.axis]]
key = "seed"
grid = {{ start = 0, stop = {last}, num = {num} }}
"""


def sweeps(quick: bool, repeats: int) -> dict:
    import gsmpc
    from gsmpc.control.estimator import DEFAULT_ESTIMATOR, make_estimator

    from .throughput import CASE, DURATION, SCENARIO, make_floor

    solver = "daqp" if optional("daqp") is not None else "osqp"
    sc = gsmpc.get_scenario(SCENARIO)
    config = gsmpc.ControllerConfig(mpc=gsmpc.MPCSettings(solver=solver))
    floor = make_floor()
    floor.sample()  # warm-up, not kept
    floor.py.clear()
    floor.c.clear()
    plant, ctrl = gsmpc.make_plant("mujoco"), gsmpc.Controller(config)
    est = make_estimator(DEFAULT_ESTIMATOR, sc.sensor, config.mpc.Ts, model=config.model)
    loop = []
    res = None
    for r in range(repeats + 1):  # the first is a warm-up
        t0 = time.perf_counter()
        res = gsmpc.run_case(sc, CASE, plant, ctrl, DURATION, estimator=est)
        if r:
            loop.append(time.perf_counter() - t0)
            floor.sample()
    physics = floor.figures()
    out = {"solver": solver, "estimator": DEFAULT_ESTIMATOR, "scenario": SCENARIO, "case": CASE,
           "duration_s": DURATION, "loop_s": median(loop), "loop_runs_s": loop, "passed": res.passed,
           "physics": physics, "loop_ratio": median(loop) / physics["hold_loop_s"]}
    if optional("distributed") is None or optional("pyarrow") is None:
        out["sweep"] = {"missing": "the sweep extra is not installed (pip install '.[sweep]')"}
        return out
    out["sweep"] = _sweep(4 if quick else 20, solver, DEFAULT_ESTIMATOR, physics["hold_loop_s"])
    return out


def _sweep(num: int, solver: str, estimator: str, physics_s: float, workers: int = 2) -> dict:
    import pyarrow.parquet as pq

    from gsmpc.sweep.engine import run_sweep
    from gsmpc.sweep.spec import load_sweep

    with tempfile.TemporaryDirectory(prefix="gsmpc-bench-sweep-") as tmp:
        path = Path(tmp) / "bench_cost.toml"
        path.write_text(SWEEP.format(estimator=estimator, solver=solver, last=num - 1, num=num))
        spec = load_sweep(path)
        t0 = time.perf_counter()
        result = run_sweep(spec, Path(tmp) / "out", workers=workers)
        wall = time.perf_counter() - t0
        table = pq.read_table(result.path).to_pydict()
    runs = np.asarray(table["wall_time"], dtype=float)
    per_run = float(np.median(runs))
    core_s = wall * workers / num  # the whole sweep's cores, per run
    cpu = result.task_cpu / max(1, result.written)  # the workers' CPU per run (their tasks, writes excluded)
    return {"runs": num, "workers": workers, "wall_s": wall, "passed": int(sum(table["passed"])),
            "estimators": sorted(set(table["estimator"])), "run_wall_median_s": per_run,
            "run_ratio": per_run / physics_s, "task_cpu_per_run_s": cpu, "core_s_per_run": core_s,
            "overhead_ratio": core_s / physics_s,
            "core_hours_1e6_loop": cpu * RUNS_FOR_HOURS / 3600,
            "core_hours_1e6_sweep": core_s * RUNS_FOR_HOURS / 3600,
            "core_hours_1e6_physics": physics_s * RUNS_FOR_HOURS / 3600}


def sweeps_goals(r, row) -> list[dict]:
    if not r:
        return []
    g = [row(f"#22.1 closed loop with the default estimator ({r['estimator']}, {r['solver']}) logs off "
             f"<= {LOOP_GOAL:g}x physics", r["loop_ratio"], LOOP_GOAL, r["loop_ratio"] <= LOOP_GOAL,
             f"{r['loop_s']:.3f} s vs {r['physics']['hold_loop_s']:.3f} s, {r['scenario']} {r['case']}")]
    s = r["sweep"]
    if "missing" in s:
        return g + [row("#22.6 a sweep run's cost against its physics", None, None, None, s["missing"])]
    g.append(row("#22.6 a sweep run's cost against its physics (reported, no limit)", s["run_ratio"], None, None,
                 f"{s['run_wall_median_s']:.3f} s a run on its worker, {s['core_s_per_run']:.3f} core-s a run "
                 f"with the sweep's overhead; 10^6 runs: {s['core_hours_1e6_sweep']:.0f} core-hours"))
    return g


def sweeps_report(r) -> list[str]:
    if not r:
        return []
    ph = r["physics"]
    out = ["12. A run's cost with the default estimator: in the loop, and in a sweep",
           f"   closed loop {r['scenario']} {r['case']}, {r['duration_s']:g} s, gsmpc on {r['solver']} + "
           f"{r['estimator']}, logs off: {r['loop_s']:.3f} s against {ph['hold_loop_s']:.3f} s of physics "
           f"({r['loop_ratio']:.2f}x; the physics in one mj_step call {ph['c_loop_s']:.3f} s)"]
    s = r["sweep"]
    if "missing" in s:
        return out + [f"   sweep: {s['missing']}", ""]
    out += [f"   sweep of {s['runs']} such runs (seeds) on a LocalCluster of {s['workers']} workers: {s['wall_s']:.1f} s "
            f"wall, {s['passed']}/{s['runs']} passed, estimator {', '.join(s['estimators'])}",
            f"   a run on its worker {s['run_wall_median_s']:.3f} s ({s['run_ratio']:.2f}x its physics); with the "
            f"sweep's start, scheduling and writes {s['core_s_per_run']:.3f} core-s ({s['overhead_ratio']:.2f}x); "
            f"the workers' CPU {s['task_cpu_per_run_s']:.3f} s a run",
            f"   10^6 runs of 30 s: {s['core_hours_1e6_loop']:.0f} core-hours at the workers' CPU per run, "
            f"{s['core_hours_1e6_sweep']:.0f} with this sweep's overhead (the physics alone "
            f"{s['core_hours_1e6_physics']:.0f})", ""]
    return out
