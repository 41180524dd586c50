"""Evidence for ``--jobs auto`` (gsmpc.study.runner.auto_jobs): the compute of a simulated second
by part (process CPU time, less disturbed by a shared machine than wall time) against the cost
model's constants, the CPU cost of starting a worker, and the main command's wall time with
``--jobs 1`` and ``--jobs 2`` (interleaved) beside what ``auto`` picks."""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from gsmpc import Controller, ControllerConfig, MPCSettings, RunOptions, get_scenario, make_plant, run_case
from gsmpc.logs import SinkContext, make_sink
from gsmpc.study import runner
from gsmpc.study.pool import PRELOAD

from .endtoend import LOGS_OFF, MAIN_SCENARIO, sim_env, run_sim, sim_command
from .throughput import CASE, DURATION, case_physics

__all__ = ["cpu_costs", "jobs_evidence"]

pt = time.process_time


def _best(fn, n=3) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = pt()
        fn()
        best = min(best, pt() - t0)
    return best


def cpu_costs(repeats: int) -> dict:
    """CPU seconds per simulated second of: the physics alone, the case logs off (per backend),
    with CSV, with CSV + MCAP; per step / per row; and a worker's start (a fresh interpreter
    importing the pool's preload and building the shipped controller and plant)."""
    sc = get_scenario(MAIN_SCENARIO)
    plant = make_plant("mujoco")
    out = {}
    for solver in ("osqp", "daqp"):
        cfg = ControllerConfig(mpc=MPCSettings(solver=solver))
        ctrl = Controller(cfg)
        res = run_case(sc, CASE, plant, ctrl, DURATION)
        out[f"case_{solver}"] = _best(lambda: run_case(sc, CASE, plant, ctrl, DURATION), repeats) / DURATION
        if solver == "daqp":
            opts = RunOptions(config=cfg)
            for names in (("csv",), ("csv", "mcap")):
                def with_sinks():
                    with tempfile.TemporaryDirectory(prefix="gsmpc-bench-") as tmp:
                        ctx = SinkContext(Path(tmp), sc.name, str(uuid.uuid4()))
                        run_case(sc, CASE, plant, ctrl, DURATION, None, tuple(make_sink(n, ctx) for n in names),
                                 runner.case_info(sc, CASE, opts, ctrl, DURATION))
                out["case_daqp_" + "_".join(names)] = _best(with_sinks, repeats) / DURATION
    u, runs = case_physics(sc, CASE, res.trace["u"], MPCSettings().Ts, plant.dt, DURATION)

    def physics():
        plant.reset(np.zeros(4))
        for k in range(len(u)):
            plant.hold(u[k], runs[k])
    out["physics"] = _best(physics, repeats) / DURATION
    steps = DURATION / MPCSettings().Ts
    out["osqp_step_s"] = (out["case_osqp"] - out["physics"]) * DURATION / steps
    out["daqp_step_s"] = (out["case_daqp"] - out["physics"]) * DURATION / steps
    out["csv_row_s"] = (out["case_daqp_csv"] - out["case_daqp"]) * DURATION / steps
    out["mcap_row_s"] = (out["case_daqp_csv_mcap"] - out["case_daqp_csv"]) * DURATION / steps
    code = ";".join(f"import {m}" for m in PRELOAD) + ";from gsmpc import Controller, make_plant;Controller();make_plant('mujoco')"
    ws = []
    for _ in range(repeats):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, "-c", code], check=True, env=sim_env())
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        ws.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    out["worker_start_cpu_s"] = min(ws)
    out["model"] = {"PHYSICS_COST": runner.PHYSICS_COST, "STEP_COST": runner.STEP_COST,
                    "SINK_ROW_COST": runner.SINK_ROW_COST, "AUTO_JOBS_SECONDS": runner.AUTO_JOBS_SECONDS}
    return out


def jobs_evidence(repeats: int) -> dict:
    """The main command with --jobs 1 and --jobs 2, both backends, logs off and every output,
    interleaved; and what auto picks for each."""
    sc = get_scenario(MAIN_SCENARIO)
    simulated = sc.duration * len(sc.cases)
    variants = [(s, logs) for s in ("daqp", "osqp") for logs in ("off", "all")]
    walls = {f"{s} {logs} jobs {j}": [] for s, logs in variants for j in (1, 2)}
    for _ in range(repeats):
        for s, logs in variants:
            for j in (1, 2):
                with tempfile.TemporaryDirectory(prefix="gsmpc-bench-jobs-") as tmp:
                    extra = (LOGS_OFF if logs == "off" else []) + ["--jobs", str(j)]
                    walls[f"{s} {logs} jobs {j}"].append(run_sim(sim_command(MAIN_SCENARIO, s, extra), Path(tmp))["wall_s"])
    auto = {}
    for s, logs in variants:
        sinks = tuple(n for n in runner.default_sinks() if logs == "all" or n not in ("mcap", "rerun", "figure"))
        opts = runner.RunOptions(config=ControllerConfig(mpc=MPCSettings(solver=s)), sinks=sinks)
        work = runner.work_estimate(simulated, opts)
        auto[f"{s} {logs}"] = {"work_cpu_s": work, "auto_jobs": runner.auto_jobs(len(sc.cases), work, 2),
                               "faster": 1 if min(walls[f"{s} {logs} jobs 1"]) <= min(walls[f"{s} {logs} jobs 2"]) else 2}
    return {"walls_s": walls, "auto": auto}
