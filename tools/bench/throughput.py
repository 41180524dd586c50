"""Closed-loop throughput of one case (pulse_xd20 D, the shipped controller) against the same
physics steps alone, and the cost per row of each log sink.

The physics floor is the same ``Plant.hold`` calls the loop makes (the recorded inputs, the
case's disturbance runs), without the controller; the C-loop floor is one ``mj_step(nstep=N)``.
Floors are sampled between the closed-loop runs and pooled over both backends, so that one slow
spell of the machine does not decide a ratio.
"""

from __future__ import annotations

import tempfile
import uuid
from pathlib import Path

import numpy as np

from gsmpc import Controller, ControllerConfig, MPCSettings, RunOptions, get_scenario, make_plant, run_case
from gsmpc.logs import SinkContext, make_sink
from gsmpc.plant import constant_runs
from gsmpc.study.loop import hold_steps
from gsmpc.study.runner import ScenarioRun, case_info

from .common import NOT_INSTALLED, median, ns

__all__ = ["SCENARIO", "CASE", "DURATION", "PhysicsFloor", "case_physics", "make_floor", "throughput",
           "throughput_ratios"]

SCENARIO, CASE, DURATION = "pulse_xd20", "D", 30.0


def case_physics(scenario, case: str, u, Ts: float, dt: float, duration: float, seed=None):
    """The physics of one case as the loop hands it to the plant: per control period, the held
    input and the runs of constant disturbances."""
    n_hold = hold_steps(Ts, dt)
    n_ctrl = len(u)
    f_m, f_M = scenario.disturbances(case, seed, duration)
    t_phys = np.arange(n_ctrl * n_hold) * dt
    return np.asarray(u, dtype=float).tolist(), constant_runs(f_m(t_phys), f_M(t_phys), n_hold)


class PhysicsFloor:
    """The case's physics steps alone: ``Plant.hold`` per control period (the floor) and
    ``mj_step(m, d, N)`` (the C-loop floor), sampled with ``sample()``."""

    def __init__(self, u, runs, X0=(0.0, 0.0, 0.0, 0.0)):
        import mujoco

        self.plant = make_plant("mujoco")
        self.u, self.runs, self.X0 = u, runs, np.asarray(X0, dtype=float)
        self.N = sum(n for period in runs for n, _, _ in period)
        self.mj_step = mujoco.mj_step
        self.py, self.c = [], []

    def sample(self) -> None:
        plant, u, runs = self.plant, self.u, self.runs
        plant.reset(self.X0)
        t0 = ns()
        for k in range(len(u)):
            plant.hold(u[k], runs[k])
        self.py.append((ns() - t0) / 1e9)
        plant.reset(self.X0)
        t0 = ns()
        self.mj_step(plant.model, plant.data, self.N)
        self.c.append((ns() - t0) / 1e9)

    def figures(self) -> dict:
        py, c = median(self.py), median(self.c)
        return {"steps": self.N, "samples": len(self.py), "hold_loop_s": py, "c_loop_s": c,
                "hold_loop_us_per_step": py * 1e6 / self.N, "c_loop_us_per_step": c * 1e6 / self.N,
                "hold_loop_runs_s": list(self.py), "c_loop_runs_s": list(self.c)}


def make_floor() -> PhysicsFloor:
    """The floor's physics steps: the throughput case's disturbances and its recorded inputs."""
    sc = get_scenario(SCENARIO)
    config = ControllerConfig()
    plant = make_plant("mujoco")
    res = run_case(sc, CASE, plant, Controller(config), DURATION)
    u, runs = case_physics(sc, CASE, res.trace["u"], config.mpc.Ts, plant.dt, DURATION)
    return PhysicsFloor(u, runs, sc.initial)


def throughput(solver: str, repeats: int, logs_repeats: int, floor: PhysicsFloor) -> dict:
    """One case with the shipped controller on ``solver``: logs off (``repeats`` runs after a
    warm-up, a floor sample after each), and the cost per row of CSV, MCAP and Rerun."""
    sc = get_scenario(SCENARIO)
    config = ControllerConfig(mpc=MPCSettings(solver=solver))
    t0 = ns()
    plant, ctrl = make_plant("mujoco"), Controller(config)
    build_s = (ns() - t0) / 1e9
    off = []
    res = None
    for r in range(repeats + 1):  # the first is a warm-up
        t0 = ns()
        res = run_case(sc, CASE, plant, ctrl, DURATION)
        off.append((ns() - t0) / 1e9)
        if r:
            floor.sample()
    off = off[1:]
    out = {"scenario": sc.name, "case": CASE, "duration_s": DURATION, "solver": solver, "build_s": build_s,
           "logs_off_s": median(off), "logs_off_runs_s": off, "passed": res.passed,
           "step_median_us": float(np.median(res.trace["solve_time"]) * 1e6) if "solve_time" in res.trace else None,
           "rows": len(res.trace["t"])}
    out["rtf_logs_off"] = DURATION / out["logs_off_s"]
    out.update(logs_cost(sc, plant, ctrl, config, logs_repeats, median(off), out["rows"]))
    if "logs_on_s" in out:
        out["rtf_logs_on"] = DURATION / out["logs_on_s"]
    return out


def throughput_ratios(t: dict, floor: PhysicsFloor) -> None:
    t["physics"] = floor.figures()
    t["ratio_logs_off"] = t["logs_off_s"] / t["physics"]["hold_loop_s"]
    t["ratio_logs_off_c"] = t["logs_off_s"] / t["physics"]["c_loop_s"]
    if "logs_on_s" in t:
        t["ratio_logs_on"] = t["logs_on_s"] / t["physics"]["hold_loop_s"]


class TimedSink:
    """A per-case sink with the time spent in it summed (begin, every row and event, finish)."""

    def __init__(self, sink):
        self.sink, self.ns = sink, 0

    def _timed(self, fn, *args):
        t0 = ns()
        try:
            return fn(*args)
        finally:
            self.ns += ns() - t0

    def begin(self, info):
        return self._timed(self.sink.begin, info)

    def record(self, row):
        return self._timed(self.sink.record, row)

    def event(self, t, text):
        return self._timed(self.sink.event, t, text)

    def finish(self, result):
        return self._timed(self.sink.finish, result)

    def abort(self):
        return self.sink.abort()


def logs_cost(sc, plant, ctrl, config, repeats: int, bare_s: float, rows: int) -> dict:
    """The case with the study's per-case sinks (CSV + MCAP, each timed inside the loop) and the
    scenario's Rerun recording written from its result, as the runner does; each sink's time per
    row, amortised (begin and finish included). The first repeat pays one-time starts (the Rerun
    SDK) and is reported apart."""
    try:
        opts = RunOptions(config=config)
        tot, csv_t, mcap_t, rrd_t = [], [], [], []
        for _ in range(repeats + 1):
            with tempfile.TemporaryDirectory(prefix="gsmpc-bench-") as tmp:
                ctx = SinkContext(Path(tmp), sc.name, str(uuid.uuid4()))
                info = case_info(sc, CASE, opts, ctrl, DURATION)
                c, m = TimedSink(make_sink("csv", ctx)), TimedSink(make_sink("mcap", ctx))
                t0 = ns()
                res = run_case(sc, CASE, plant, ctrl, DURATION, None, (c, m), info)
                t1 = ns()
                run = ScenarioRun(sc, [res], opts.plant, config.as_dict(), config.kind, sc.seed, DURATION, False)
                make_sink("rerun", ctx).write(run)
                t2 = ns()
            tot.append((t2 - t0) / 1e9)
            csv_t.append(c.ns / 1e9)
            mcap_t.append(m.ns / 1e9)
            rrd_t.append((t2 - t1) / 1e9)
    except ImportError as exc:
        return {"logs_on": f"{NOT_INSTALLED} ({exc.name})"}
    keep = slice(1, None) if repeats else slice(0, None)
    csv_s, mcap_s, rrd_s = median(csv_t[keep]), median(mcap_t[keep]), median(rrd_t[keep])
    return {"logs_on_s": median(tot[keep]), "logs_csv_s": csv_s, "logs_mcap_s": mcap_s, "logs_rerun_s": rrd_s,
            "logs_rerun_first_s": rrd_t[0], "csv_us_per_row": csv_s / rows * 1e6,
            "mcap_us_per_row": mcap_s / rows * 1e6, "rerun_us_per_row": rrd_s / rows * 1e6}
