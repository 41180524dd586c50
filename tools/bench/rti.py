"""The RTI controller (gsmpc/control/rti.py, docs/rti.md) against its goals: its step at Ts = 20 ms
on a recorded MuJoCo closed loop (pulse_xd20 case A, the 20 m move: the input bound and the soft
bounds act), replayed on the same states with the time split into the QP (condensing + DAQP) and
the DAQP solve; the paper's 24 cases by the main command (its exit code and metrics.json
verdicts); case A's settle times beside the IPOPT NMPC's.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import REPO, ns, optional, stats

__all__ = ["rti", "STEP_GOAL_US", "SETTLE_TOLERANCE", "SETTLE_SCENARIOS"]

#: The step's goal: its median at Ts = 20 ms [us]
STEP_GOAL_US = 500.0
#: Case A's settle time within this fraction of the NMPC's
SETTLE_TOLERANCE = 0.05
SETTLE_SCENARIOS = ("pulse_xd1", "pulse_xd20", "pulse_xd40")


def _controller(kind: str):
    import gsmpc

    return gsmpc.Controller(gsmpc.ControllerConfig(kind=kind))


def record(duration: float | None):
    """The RTI on pulse_xd20 case A (MuJoCo): (states, targets, inputs, the loop's step times [s])."""
    import gsmpc

    res = gsmpc.run_case(gsmpc.get_scenario("pulse_xd20"), "A", gsmpc.make_plant("mujoco"), _controller("rti"),
                         duration=duration)
    tr = res.trace
    X = np.column_stack([tr["x"], tr["x_dot"], tr["theta"], tr["theta_dot"]])
    return X, np.asarray(tr["x_ref"], float), np.asarray(tr["u"], float), np.asarray(tr["solve_time"], float)


def replay(X, x_d, u_ref, passes: int) -> dict:
    """Controller.step on the recorded states, fresh per pass; the QP part (condense + DAQP +
    prediction) and the DAQP solve timed inside it. The first step (the cold start's warm-up
    QPs) is left out of the statistics."""
    ctrl = _controller("rti")
    qp_ns, daqp_ns, step_ns = [], [], []
    solve, qp = ctrl._daqp_solve, ctrl._qp

    def timed_solve(*a, **k):
        t0 = ns()
        out = solve(*a, **k)
        daqp_ns.append(ns() - t0)
        return out

    def timed_qp(*a):
        t0 = ns()
        out = qp(*a)
        qp_ns.append(ns() - t0)
        return out

    ctrl._daqp_solve, ctrl._qp = timed_solve, timed_qp
    du = 0.0
    for _ in range(passes):
        ctrl.reset()
        for k in range(len(X)):
            n0 = len(qp_ns)
            t0 = ns()
            d = ctrl.step(X[k], float(x_d[k]))
            t1 = ns()
            if k == 0:  # the warm-up: not a step of the steady loop
                del qp_ns[n0:], daqp_ns[n0:]
                continue
            step_ns.append(t1 - t0)
            du = max(du, abs(d.u - u_ref[k]))
    return {"step": stats(step_ns), "qp": stats(qp_ns), "daqp": stats(daqp_ns), "max_du_vs_loop": du,
            "steps": int(len(X)), "passes": passes}


def cases(out: Path) -> dict:
    """The main command on the 24 cases: exit code, verdicts and case A's settle times."""
    cmd = [sys.executable, "-m", "gsmpc.sim", "--scenario", "all", "--controller", "rti", "--jobs", "2", "--no-mcap",
           "--no-rerun", "--no-figure", "--check", "--quiet", "--out", str(out)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    verdicts, settle, medians = {}, {}, []
    for f in sorted(out.glob("*/metrics.json")):
        doc = json.loads(f.read_text())
        for case, m in doc["cases"].items():
            verdicts[f"{f.parent.name} {case}"] = bool(m["passed"])
            medians.append(m["step_time_median"])
            if case == "A":
                settle[f.parent.name] = m["settle_time"]
    return {"returncode": p.returncode, "wall_s": wall, "passed": sum(verdicts.values()), "cases": len(verdicts),
            "failed": [k for k, v in verdicts.items() if not v], "settle_A": settle,
            "loop_step_median_us": 1e6 * float(np.median(medians)) if medians else None,
            "command": " ".join(["python", *cmd[1:-1], "DIR"]), "stderr_tail": p.stderr[-400:]}


def nmpc_settle() -> dict:
    """Case A of the pulse scenarios with the IPOPT NMPC on MuJoCo: settle time [s] and its step."""
    import gsmpc

    out = {}
    for name in SETTLE_SCENARIOS:
        res = gsmpc.run_case(gsmpc.get_scenario(name), "A", gsmpc.make_plant("mujoco"), _controller("nmpc"))
        out[name] = {"settle": res.metrics["settle_time"], "passed": res.passed,
                     "step_median_us": 1e6 * res.metrics["step_time_median"]}
    return out


def rti(quick: bool, passes: int) -> dict:
    """The section's figures; what cannot run says why."""
    from gsmpc.control import rti as rti_mod

    if optional("daqp") is None:
        return {"missing": "daqp is not installed (pip install 'gsmpc[daqp]')"}
    doc: dict = {"numba": rti_mod.compiled()}
    X, x_d, u, loop_s = record(6.0 if quick else None)
    doc["loop"] = stats(1e9 * loop_s[1:])  # the loop's own figures (the first step: the warm-up)
    doc["first_step_ms"] = 1e3 * float(loop_s[0])
    doc["replay"] = replay(X, x_d, u, passes)
    if quick:
        doc["cases"] = {"missing": "not in --quick (the 24 cases take about a minute)"}
        doc["nmpc"] = {"missing": "not in --quick (IPOPT takes minutes)"}
        return doc
    with tempfile.TemporaryDirectory() as tmp:
        doc["cases"] = cases(Path(tmp))
    if optional("casadi") is None:
        doc["nmpc"] = {"missing": "casadi is not installed (pip install 'gsmpc[plan]')"}
    else:
        doc["nmpc"] = nmpc_settle()
    return doc
