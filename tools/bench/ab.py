"""One side of the interleaved before/after comparison: ``python -m tools.bench.ab OUT.json`` with
either this checkout or an older one first on PYTHONPATH (the older one's public names are
tried when these are missing). Measures, in this process: ``Controller.step`` medians on the
square-wave closed loop of ``latency`` (both backends, the four configurations) and the wall
time of ``run_case`` for the throughput case with logs off (min of repeats), both backends."""

from __future__ import annotations

import json
import sys
import time

import numpy as np

try:
    from gsmpc.control import Controller, ControllerConfig, MPCSettings
    from gsmpc.study.loop import run_case
    from gsmpc.study.scenarios import get_scenario
except ImportError:  # an older checkout: its public API before the subpackages
    from gsmpc.controller import Controller, ControllerConfig
    from gsmpc.mpc import MPCSettings
    from gsmpc.scenarios import get_scenario
    from gsmpc.sim import run_case
from gsmpc.plant import MujocoPlant

CONFIGS = {"p=20": dict(Ts=0.05, horizon=20), "p=40": dict(Ts=0.05, horizon=40), "p=80": dict(Ts=0.05, horizon=80),
           "default p=50 Ts=0.02": {}}
LOOP_S, HALF_PERIOD = 9.0, 3.0  # [s], as tools.bench.latency
ns = time.perf_counter_ns


def step_median_us(settings) -> float:
    ctrl = Controller(ControllerConfig(mpc=settings, governor=None))
    plant = MujocoPlant()
    n_hold = round(settings.Ts / plant.dt)
    amp = 4.0 if settings.Ts >= 0.04 else 3.0
    n = round(LOOP_S / settings.Ts)
    lat = np.zeros(n)
    for _ in range(2):
        plant.reset(np.zeros(4))
        ctrl.reset()
        for k in range(n):
            X = plant.state
            t0 = ns()
            d = ctrl.step(X, amp if int(k * settings.Ts // HALF_PERIOD) % 2 == 0 else 0.0)
            lat[k] = ns() - t0
            plant.hold(d.u, [(n_hold, 0.0, 0.0)])
    return float(np.median(lat) / 1e3)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = {"latency_us": {}, "throughput_s": {}}
    for solver in ("osqp", "daqp"):
        for label, kw in CONFIGS.items():
            out["latency_us"][f"{label} {solver}"] = step_median_us(MPCSettings(solver=solver, **kw))
        sc = get_scenario("pulse_xd20")
        plant, ctrl = MujocoPlant(), Controller(ControllerConfig(mpc=MPCSettings(solver=solver)))
        run_case(sc, "D", plant, ctrl, 30.0)
        walls = []
        for _ in range(3):
            t0 = ns()
            run_case(sc, "D", plant, ctrl, 30.0)
            walls.append((ns() - t0) / 1e9)
        out["throughput_s"][solver] = min(walls)
    with open(argv[0], "w") as fh:
        json.dump(out, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
