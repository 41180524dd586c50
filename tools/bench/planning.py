"""Planning and the planned controllers' steps against their goals (``--only planning``):

- the TV-LQR gains of a plan already on disk (``tracking_gains``), at 1 / 20 / 40 m: what the first
  step of a move costs once the plan is cached (goal: a tenth of the 20 ms control period);
- a cold plan at 40 m (goal 0.5 s; the planner's two IPOPT solves, no cache);
- a cold plan beside the loop (``tracking`` with ``planning = "background"``, pulse_xd40 case A on an
  empty cache): every step of the loop, planning included, shorter than the control period;
- the robust controller's step (``solve_time``: planning and builds excluded, ``plan_time`` apart)
  on pulse_xd20 case D, on the model and with the cart 19 % heavier (goal 50 us median): the
  second run of each in the process (the first warms DAQP's and the interpreter's caches).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .common import optional

__all__ = ["planning", "planning_goals", "GAINS_GOAL_S", "COLD_PLAN_GOAL_S", "STEP_GOAL_US", "DISTANCES"]

#: A cached plan's gains: at most a tenth of the 20 ms control period [s].
GAINS_GOAL_S = 0.002
#: A cold plan at 40 m [s].
COLD_PLAN_GOAL_S = 0.5
#: The robust controller's step, median, planning excluded [us].
STEP_GOAL_US = 50.0
DISTANCES = (1.0, 20.0, 40.0)


def planning(quick: bool) -> dict:
    if optional("casadi") is None:
        return {"missing": "CasADi is not installed (pip install '.[plan]')"}
    import gsmpc
    from gsmpc.control.tracking import tracking_gains
    from gsmpc.control.trajectory import PlanCache, PlanSettings, plan_move

    out: dict = {"gains": {}, "robust": {}}
    with tempfile.TemporaryDirectory() as tmp:
        cache = PlanCache(Path(tmp))
        for d in DISTANCES:
            plan = cache.get(d)  # planned here, then read back as a cached plan
            plan = cache.get(d)
            tracking_gains(plan)  # the process's first call (imports, the DARE) is not the loop's
            times = []
            for _ in range(3 if quick else 10):
                t0 = time.perf_counter()
                tracking_gains(plan)
                times.append(time.perf_counter() - t0)
            out["gains"][f"{d:g}"] = {"steps": plan.n, "median_s": float(np.median(times)), "min_s": float(np.min(times))}
    t0 = time.perf_counter()
    plan = plan_move(40.0, gsmpc.PARAMS, PlanSettings())
    out["cold_40"] = {"seconds": time.perf_counter() - t0, "steps": plan.n}
    out["beside"] = beside_the_loop()
    base = gsmpc.get_scenario("pulse_xd20")
    for label, plant in (("model", ()), ("M x 1.19", (("M", 1.189207115002721),))):
        sc = replace(base, plant=plant) if plant else base
        cfg = gsmpc.ControllerConfig(kind="robust", mpc=gsmpc.MPCSettings(solver="daqp"))
        ctrl = gsmpc.Controller(cfg)
        plant = gsmpc.make_plant("mujoco", sc.plant_params)
        gsmpc.run_case(sc, "D", plant, ctrl)  # the process's first run warms its caches (the loop's second is timed)
        res = gsmpc.run_case(sc, "D", plant, ctrl)
        st = np.asarray(res.trace["solve_time"]) * 1e6
        pt = np.asarray(res.trace["plan_time"])
        out["robust"][label] = {"median_us": float(np.median(st)), "p90_us": float(np.percentile(st, 90)),
                                "plan_time_s": float(pt.sum()), "passed": res.passed,
                                "settle_time": res.metrics["settle_time"]}
    return out


def beside_the_loop(scenario: str = "pulse_xd40", case: str = "A") -> dict:
    """``tracking`` with ``planning = "background"`` on an empty plan cache: the loop's steps while
    the cold plan is computed beside it (each step's solve_time + plan_time), when the move
    started, and the settle time against the inline run's."""
    import gsmpc
    from gsmpc.control.tracking import Tracking, TrackingSettings
    from gsmpc.control.trajectory import PlanCache

    sc = gsmpc.get_scenario(scenario)
    out = {"scenario": scenario, "case": case}
    for planning in ("inline", "background"):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = gsmpc.ControllerConfig(kind="tracking", mpc=gsmpc.MPCSettings(solver="daqp"),
                                         settings=TrackingSettings(planning=planning))
            ctrl = Tracking(cfg, cache=PlanCache(Path(tmp)))
            res = gsmpc.run_case(sc, case, gsmpc.make_plant("mujoco"), ctrl)
        tr = res.trace
        step = (np.asarray(tr["solve_time"]) + np.asarray(tr["plan_time"])) * 1e3
        wait = np.asarray(tr["mode"]) == "wait"
        out[planning] = {"max_step_ms": float(step.max()), "p99_step_ms": float(np.percentile(step, 99)),
                         "max_step_waiting_ms": float(step[wait].max()) if wait.any() else None,
                         "move_starts_s": float(np.argmax(np.asarray(tr["mode"]) == "plan") * ctrl.Ts),
                         "settle_time": res.metrics["settle_time"], "Ts_ms": ctrl.Ts * 1e3}
    return out


def planning_goals(r, row) -> list[dict]:
    """The section's goals as ``row(goal, value, limit, ok, detail)`` gives them."""
    if not r:
        return []
    if "missing" in r:
        return [row("planning goals", None, None, None, r["missing"])]
    g = []
    for d, v in r["gains"].items():
        g.append(row(f"#22.3 a cached plan's gains <= {GAINS_GOAL_S * 1e3:g} ms ({d} m, {v['steps']} steps)",
                     v["median_s"] * 1e3, GAINS_GOAL_S * 1e3, v["median_s"] <= GAINS_GOAL_S))
    c = r["cold_40"]
    g.append(row(f"#22.3 a cold plan at 40 m <= {COLD_PLAN_GOAL_S:g} s", c["seconds"], COLD_PLAN_GOAL_S,
                 c["seconds"] <= COLD_PLAN_GOAL_S, f"{c['steps']} steps"))
    b = r.get("beside")
    if b:
        bg = b["background"]
        g.append(row(f"#22.3 a cold plan beside the loop: every step < Ts = {bg['Ts_ms']:g} ms ({b['scenario']} "
                     f"{b['case']}, tracking)", bg["max_step_ms"], bg["Ts_ms"], bg["max_step_ms"] < bg["Ts_ms"],
                     f"p99 {bg['p99_step_ms']:.2f} ms; the move started at {bg['move_starts_s']:.2f} s; inline the "
                     f"longest step was {b['inline']['max_step_ms'] / 1e3:.2f} s"))
    for label, v in r["robust"].items():
        g.append(row(f"#20 robust step median <= {STEP_GOAL_US:g} us, planning excluded (pulse_xd20 D, {label})",
                     v["median_us"], STEP_GOAL_US, v["median_us"] <= STEP_GOAL_US,
                     f"p90 {v['p90_us']:.0f} us; planning {v['plan_time_s']:.2f} s over the run; "
                     f"passed {v['passed']}, settled {v['settle_time']:.2f} s"))
    return g


def planning_report(r) -> list[str]:
    if not r:
        return []
    if "missing" in r:
        return ["11. Planning: " + r["missing"], ""]
    out = ["11. Planning: a cached plan's TV-LQR gains, a cold 40 m plan, the robust controller's step",
           "   gains [ms], median / min: " + "; ".join(f"{d} m ({v['steps']} steps) {v['median_s'] * 1e3:.2f} / "
                                                    f"{v['min_s'] * 1e3:.2f}" for d, v in r["gains"].items()),
           f"   cold plan at 40 m: {r['cold_40']['seconds']:.2f} s ({r['cold_40']['steps']} steps)"]
    b = r.get("beside")
    if b:
        out.append(f"   a cold plan beside the loop ({b['scenario']} {b['case']}, tracking, empty cache): " + "; ".join(
            f"{k}: longest step {v['max_step_ms']:.1f} ms (p99 {v['p99_step_ms']:.2f} ms), the move from "
            f"{v['move_starts_s']:.2f} s, settled {v['settle_time']:.2f} s" for k, v in ((k, b[k]) for k in ("inline", "background"))))
    for label, v in r["robust"].items():
        out.append(f"   robust, pulse_xd20 D, {label}: step median {v['median_us']:.1f} us, p90 {v['p90_us']:.1f} us; "
                   f"planning {v['plan_time_s']:.2f} s; passed {v['passed']}")
    return out + [""]
