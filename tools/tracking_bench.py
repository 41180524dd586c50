"""Step time of the tracking controller (planning excluded) and its planning cost, on MuJoCo.

Usage (from the repository root)::

    python -m tools.tracking_bench [--repeats 3] [--solver daqp]

For x_d = 1, 20 and 40 m (the pulse scenarios, case A): plans each move into an empty cache
(cold) and again (warm, from disk), then runs the case ``--repeats`` times with a warm
controller and reports the median and p95 of ``controller.step`` wall time as the loop measures
it, over all steps and split by mode (tracking the plan / GSMPC after the hand-over). Prints the
machine and its load average: the figures are only comparable at the same load.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import gsmpc
from gsmpc.control.trajectory import PlanCache

from .machine import describe, loadavg

#: The study's goal for the tracking controller's step: at most 50 us median with DAQP, planning excluded [s].
STEP_GOAL = 50e-6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--solver", choices=["osqp", "daqp"], default="daqp")
    a = ap.parse_args(argv)
    print(f"machine (before): {describe()}")
    cfg = gsmpc.ControllerConfig(kind="tracking", mpc=gsmpc.MPCSettings(solver=a.solver))
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["GSMPC_CACHE"] = tmp
        ctrl = gsmpc.Controller(cfg)
        for name in ("pulse_xd1", "pulse_xd20", "pulse_xd40"):
            sc = gsmpc.SCENARIOS[name]
            cache = PlanCache(Path(tmp))
            t0 = time.perf_counter()
            cache.get(sc.x_d)
            cold = time.perf_counter() - t0
            t0 = time.perf_counter()
            plan = cache.get(sc.x_d)
            warm = time.perf_counter() - t0
            all_t, by_mode = [], {"plan": [], "gsmpc": []}
            for _ in range(a.repeats):
                r = gsmpc.run_case(sc, "A", gsmpc.MujocoPlant(), ctrl)
                st = np.asarray(r.trace["solve_time"])
                for mode in by_mode:
                    by_mode[mode].extend(st[r.trace["mode"] == mode][1:])  # the first step may plan
                all_t.append(r.metrics["step_time_median"])
            gains = [t for d, t, _ in ctrl.plan_times if d == sc.x_d]
            print(f"{name}: plan T* {plan.t_min:.3f} s, {plan.n} steps; planning cold {cold:.2f} s, warm (disk) "
                  f"{warm * 1e3:.1f} ms, first use in the controller (disk + TV-LQR gains) {gains[0] * 1e3:.0f} ms")
            print(f"  loop step time median over the case {np.median(all_t) * 1e6:.1f} us "
                  f"(goal <= {STEP_GOAL * 1e6:.0f} us: {'met' if np.median(all_t) <= STEP_GOAL else 'MISSED'})")
            for mode, v in by_mode.items():
                v = np.asarray(v)
                print(f"  {mode:>5}: {len(v)} steps, controller's own step median {np.median(v) * 1e6:.1f} us, "
                      f"p95 {np.percentile(v, 95) * 1e6:.1f} us")
    print(f"load average after {loadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
