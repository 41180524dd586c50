"""The estimation study (docs/estimation.md): the constant pushes and the sensor cases on MuJoCo,
with and without an estimator. Each finished scenario appends its cases' figures to a JSON-lines
file; ``--report`` prints the markdown table of such files.

    PYTHONPATH=. python tools/estimation.py --out FILE.jsonl [--scenarios NAME ...]
                                            [--estimators none kalman ekf] [--jobs N]
    PYTHONPATH=. python tools/estimation.py --report FILE.jsonl ...
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from gsmpc.control.estimator import ESTIMATORS
from gsmpc.study.runner import RunOptions, run_study
from gsmpc.study.scenarios import SCENARIOS, all_shipped

#: Goals of the study for a constant push: the run ends within these of the rest state.
GOAL_X = 0.01  # [m] final |x - x_d|
GOAL_THETA = math.radians(0.25)  # [rad] final |theta - theta_s|


def rest_angle(f_m: float, p) -> float:
    """The only angle a pole pushed by a constant f_m [N] can rest at: tan(theta) = -f_m / (m g)."""
    return -math.atan2(f_m, p.m * p.g)


def figures(res, sc, estimator: str) -> dict:
    tr, m = res.trace, res.metrics
    th_s = rest_angle(float(tr["f_m"][-1]), sc.plant_params) if not sc.noisy else 0.0
    th_end = float(tr["theta"][-1])
    return {"scenario": res.scenario, "case": res.case, "estimator": estimator, "passed": bool(res.passed),
            "failures": res.failures, "fell": bool(m["fell"]), "final_x_err": m["final_x_err"],
            "final_theta_deg": math.degrees(th_end), "theta_s_deg": math.degrees(th_s),
            "rms_theta_last_deg": math.degrees(m["rms_theta_last"]), "rms_x_last": m["rms_x_last"],
            "peak_theta_deg": math.degrees(m["peak_theta"]),
            "push_goal": bool(not m["fell"] and m["final_x_err"] <= GOAL_X and abs(th_end - th_s) <= GOAL_THETA)}


def report(paths) -> None:
    rows = [json.loads(line) for p in paths for line in Path(p).read_text().splitlines() if line.strip()]
    order = {n: i for i, n in enumerate(all_shipped())}
    est_order = {n: i for i, n in enumerate(ESTIMATORS)}
    print("| scenario | case | estimator | final abs(x - x_d) [m] | final theta [deg] (rest angle) "
          "| RMS theta, last 10 s [deg] | peak abs(theta) [deg] | fell | study criteria |")
    print("|---|---|---|---:|---:|---:|---:|---|---|")
    for r in sorted(rows, key=lambda r: (order.get(r["scenario"], 999), r["case"], est_order[r["estimator"]])):
        verdict = "pass" if r["passed"] else "FAIL: " + "; ".join(r["failures"])
        print(f"| {r['scenario']} | {r['case']} | {r['estimator']} | {r['final_x_err']:.4f} | "
              f"{r['final_theta_deg']:+.3f} ({r['theta_s_deg']:+.2f}) | {r['rms_theta_last_deg']:.3f} | "
              f"{r['peak_theta_deg']:.1f} | {'yes' if r['fell'] else 'no'} | {verdict} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    pool = all_shipped()
    ap.add_argument("--scenarios", nargs="+", default=[n for n in pool if n not in SCENARIOS],
                    choices=list(pool), metavar="NAME")
    ap.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=list(ESTIMATORS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, help="JSON-lines file the figures are appended to")
    ap.add_argument("--report", nargs="+", type=Path, help="print the table of these JSON-lines files")
    a = ap.parse_args(argv)
    if a.report:
        report(a.report)
        return 0
    if a.out is None:
        ap.error("--out is required (or --report)")
    print(f"# {platform.node()} {platform.machine()} {os.cpu_count()} CPUs, load {os.getloadavg()}", file=sys.stderr)
    for est in a.estimators:
        for name in a.scenarios:
            sc = pool[name]
            if est == "none" and not sc.sensor.full:
                continue  # no velocities to hand the controller
            t0 = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                study = run_study([sc], RunOptions(out=Path(tmp), sinks=(), jobs=a.jobs, estimator=est))
            with open(a.out, "a") as fh:
                for r in study.results:
                    fh.write(json.dumps(figures(r, sc, est)) + "\n")
            print(f"{est} {name}: {sum(r.passed for r in study.results)}/{len(study.results)} pass "
                  f"({time.perf_counter() - t0:.0f} s, load {os.getloadavg()[0]:.1f})", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
