"""The estimators' cost per control step: each filter replays the readings and inputs of one
recorded closed loop (pulse_xd20 case D on MuJoCo, exact sensor, the GSMPC on DAQP), and every
``update`` plus its logged ``row`` is timed, as the loop calls them. Also the EKF's NumPy path
(its reference, what runs without Numba) and the compiled step's first call in a fresh process
(Numba's import and its disk cache: what a run that uses the EKF pays once)."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from gsmpc.control.estimator import ExtendedKalman, ScheduledKalman
from gsmpc.plant.sensors import SensorSettings

from .common import REPO, ns, stats

__all__ = ["FILTERS", "record", "replay", "first_call", "estimators"]

#: name -> how the filter is built (sensor, Ts)
FILTERS = {
    "kalman": lambda s, Ts: ScheduledKalman(s, Ts),
    "ekf (compiled)": lambda s, Ts: ExtendedKalman(s, Ts, compiled=True),
    "ekf (NumPy)": lambda s, Ts: ExtendedKalman(s, Ts, compiled=False),
}


def record(duration: float | None = None):
    """(readings, inputs, Ts) of pulse_xd20 case D, exact state."""
    import gsmpc

    sc = gsmpc.get_scenario("pulse_xd20")
    cfg = gsmpc.ControllerConfig(mpc=gsmpc.MPCSettings(solver="daqp"))
    res = gsmpc.run_case(sc, "D", gsmpc.make_plant("mujoco"), gsmpc.Controller(cfg), duration=duration)
    tr = res.trace
    Y = np.column_stack([tr["x"], tr["x_dot"], tr["theta"], tr["theta_dot"]])
    return Y, np.asarray(tr["u"], dtype=float), cfg.mpc.Ts


def replay(name: str, Y, U, Ts: float, passes: int) -> dict:
    est = FILTERS[name](SensorSettings(), Ts)
    samples = []
    for _ in range(passes):
        est.reset()
        u_last = 0.0
        for y, u in zip(Y, U):
            t0 = ns()
            e = est.update(y, u_last)
            est.row(y, e)
            samples.append(ns() - t0)
            u_last = u
    return stats(samples)


def first_call() -> dict:
    """A fresh process: import, build the compiled EKF, its first step (seconds)."""
    code = ("import time; t0 = time.perf_counter()\n"
            "import numpy as np\n"
            "from gsmpc.control.estimator import ExtendedKalman\n"
            "from gsmpc.plant.sensors import SensorSettings\n"
            "e = ExtendedKalman(SensorSettings(), 0.02, compiled=True); t1 = time.perf_counter()\n"
            "y = np.zeros(4); e.update(y, 0.0); e.update(y, 1.0); t2 = time.perf_counter()\n"
            "print(t1 - t0, t2 - t1)\n")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    build, step = (float(v) for v in out.stdout.split())
    return {"import_and_build_s": build, "first_steps_s": step, "process_s": time.perf_counter() - t0}


def estimators(passes: int, duration: float | None) -> dict:
    from gsmpc.control import ekf_kernel

    Y, U, Ts = record(duration)
    out = {"steps": int(len(Y)), "passes": passes, "numba": ekf_kernel.available()}
    for name in FILTERS:
        if "compiled" in name and not ekf_kernel.available():
            out[name] = {"n": 0, "missing": "numba is not installed (the fast extra)"}
            continue
        replay(name, Y[:50], U[:50], Ts, 1)  # warm-up (the compiled step's first call)
        out[name] = replay(name, Y, U, Ts, passes)
    if ekf_kernel.available():
        out["ekf first call"] = first_call()
    return out
