"""End to end, as a user runs it: the main command (one scenario) and the whole paper, each as a
subprocess, against the same physics steps run alone in their own processes (start-up included),
and with OSQP also against physics + the bare OSQP solves of the same steps.

The physics and the solves are taken from the run itself: its CSVs give each step's state,
active model, target and input, its scenario gives the disturbances.
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from gsmpc import Controller, ControllerConfig, MPCSettings, get_scenario
from gsmpc.control import GainSchedule
from gsmpc.model.mjcf import physics_dt

from .common import REPO, loadavg, ns, stage
from .throughput import case_physics

__all__ = ["sim_env", "MAIN_SCENARIO", "sim_command", "run_sim", "physics_alone", "bare_osqp_s", "main_command", "paper",
           "LOGS_OFF"]

MAIN_SCENARIO = "pulse_xd20"
LOGS_OFF = ["--no-mcap", "--no-rerun", "--no-figure"]


def sim_command(scenario: str, solver: str, extra=()) -> list[str]:
    return [sys.executable, "-m", "gsmpc.sim", "--scenario", scenario, "--qp-solver", solver, "--quiet", *extra]


def sim_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def run_sim(cmd: list[str], out: Path) -> dict:
    """One run of the command line into ``out``: wall time [s], return code, the pass line."""
    t0 = ns()
    p = subprocess.run(cmd + ["--out", str(out)], capture_output=True, text=True, cwd=REPO, env=sim_env())
    wall = (ns() - t0) / 1e9
    passed = next((line.split(" cases pass")[0].strip() for line in p.stdout.splitlines() if "cases pass" in line),
                  None)
    r = {"wall_s": wall, "returncode": p.returncode, "passed": passed}
    if p.returncode:
        r["stderr_tail"] = p.stderr[-2000:]
    return r


def _read_csv(path: Path) -> dict[str, list[str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: [r[k] for r in rows] for k in rows[0]}


def run_cases(out: Path, scenarios: list[str]) -> list[tuple[object, str, dict]]:
    """(scenario, case, columns) of every case CSV a run wrote."""
    found = []
    for name in scenarios:
        sc = get_scenario(name)
        for case in sc.cases:
            path = out / name / f"{case}.csv"
            if path.is_file():
                found.append((sc, case, _read_csv(path)))
    return found


def _job(cases, Ts: float) -> list:
    dt = physics_dt()
    job = []
    for sc, case, cols in cases:
        u = [float(v) for v in cols["u"]]
        duration = len(u) * Ts
        uu, runs = case_physics(sc, case, u, Ts, dt, duration)
        job.append((sc.initial, uu, runs))
    return job


def physics_alone(cases, Ts: float, procs: int = 1) -> dict:
    """The cases' physics steps in ``procs`` processes started together (cases dealt round-robin):
    wall time until the last is done, start-up included, job reading excluded."""
    job = _job(cases, Ts)
    with tempfile.TemporaryDirectory(prefix="gsmpc-bench-phys-") as tmp:
        files = []
        for w in range(procs):
            f = Path(tmp) / f"job{w}.pickle"
            f.write_bytes(pickle.dumps(job[w::procs]))
            files.append(f)
        t0 = ns()
        ps = [subprocess.Popen([sys.executable, "-m", "tools.bench.physics", str(f)], cwd=REPO, env=sim_env(),
                               stdout=subprocess.PIPE, text=True) for f in files]
        outs = [p.communicate()[0] for p in ps]
        wall = (ns() - t0) / 1e9
    reports = [json.loads(o.strip().splitlines()[-1]) for o in outs]
    load = max(r["load_s"] for r in reports)
    return {"wall_s": wall - load, "procs": procs, "physics_s": [r["physics_s"] for r in reports],
            "load_s": load}


def bare_osqp_s(cases, settings: MPCSettings) -> float:
    """The bare OSQP solves (``OsqpQP.solve_only``, the data set beforehand, untimed) of every step
    of the cases, on the shipped GSMPC bank, warm-started as the schedule does [s]."""
    ctrl = Controller(ControllerConfig(mpc=settings.with_(solver="osqp")))
    bank = ctrl.schedule.controllers
    total = 0
    for _, _, cols in cases:
        ctrl.reset()
        X = np.array([cols[k] for k in ("x", "x_dot", "theta", "theta_dot")], dtype=float).T
        idx = [int(v) for v in cols["controller"]]
        xt = [float(v) for v in cols["x_target"]]
        u = [float(v) for v in cols["u"]]
        prev = None
        for k in range(len(u)):
            mpc = bank[idx[k]]
            if prev is not None:
                GainSchedule.hand_over(prev, mpc)
            prev = mpc
            q, l, uu, _ = mpc.qp_vectors(X[k], xt[k], u[k - 1] if k else 0.0)
            mpc.qp.update_vectors(q, l, uu)
            t0 = ns()
            x, y, _ = mpc.qp.solve_only()
            total += ns() - t0
            mpc.last_solution = (x, y)
    return total / 1e9


def main_command(solver: str, repeats: int) -> dict:
    """The main command's goal (at most 1.5x its physics alone with every output on, 1.2x with
    them off): ``python -m gsmpc.sim --scenario pulse_xd20`` with every output on, and
    with --no-mcap --no-rerun --no-figure, against its physics alone in one process (+ the bare
    OSQP solves with OSQP). Runs are interleaved; the ratio uses the minimum of each."""
    Ts = MPCSettings().Ts
    on, off, phys = [], [], []
    cases = None
    info = {}
    for r in range(repeats):
        with tempfile.TemporaryDirectory(prefix="gsmpc-bench-main-") as tmp:
            a = run_sim(sim_command(MAIN_SCENARIO, solver), Path(tmp) / "on")
            b = run_sim(sim_command(MAIN_SCENARIO, solver, LOGS_OFF), Path(tmp) / "off")
            if cases is None:
                cases = run_cases(Path(tmp) / "off", [MAIN_SCENARIO])
            on.append(a["wall_s"])
            off.append(b["wall_s"])
            info.setdefault("passed_on", a["passed"])
            info.setdefault("passed_off", b["passed"])
            if a["returncode"] or b["returncode"]:
                info["error"] = a.get("stderr_tail") or b.get("stderr_tail")
        phys.append(physics_alone(cases, Ts, 1)["wall_s"])
    floor = min(phys)
    out = {"solver": solver, "scenario": MAIN_SCENARIO, "all_outputs_s": on, "logs_off_s": off,
           "physics_alone_s": phys, "load": loadavg(), **info,
           "command": "python -m gsmpc.sim " + " ".join(sim_command(MAIN_SCENARIO, solver)[3:])}
    if solver == "osqp":
        out["bare_osqp_s"] = bare_osqp_s(cases, MPCSettings())
        floor += out["bare_osqp_s"]
    out["floor_s"] = floor
    out["ratio_all_outputs"] = min(on) / floor
    out["ratio_logs_off"] = min(off) / floor
    return out


def paper(solver: str, repeats: int, duration: float | None = None) -> dict:
    """The whole paper's goal (at most 1.3x pure physics): ``--scenario all`` with logs off (jobs automatic) against the physics of
    its 24 cases in two processes (+ half the bare OSQP solves with OSQP)."""
    from gsmpc import SCENARIOS

    Ts = MPCSettings().Ts
    extra = LOGS_OFF + (["--duration", f"{duration:g}"] if duration else [])
    walls, phys, cases, res = [], [], None, {}
    for r in range(repeats):
        with tempfile.TemporaryDirectory(prefix="gsmpc-bench-paper-") as tmp:
            res = run_sim(sim_command("all", solver, extra), Path(tmp))
            walls.append(res["wall_s"])
            if cases is None:
                cases = run_cases(Path(tmp), list(SCENARIOS))
        stage(f"  paper {solver} run {r + 1}: {walls[-1]:.2f} s")
        phys.append(physics_alone(cases, Ts, 2)["wall_s"])
    floor = min(phys)
    out = {"solver": solver, "cases": len(cases), "wall_s": walls, "physics_two_procs_s": phys,
           "passed": res.get("passed"), "returncode": res.get("returncode"), "load": loadavg(),
           "command": "python -m gsmpc.sim " + " ".join(sim_command("all", solver, extra)[3:])}
    if solver == "osqp":
        out["bare_osqp_s"] = bare_osqp_s(cases, MPCSettings())
        floor += out["bare_osqp_s"] / 2
    out["floor_s"] = floor
    out["ratio"] = min(walls) / floor
    return out
