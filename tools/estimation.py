"""The estimation study (docs/estimation.md): the constant pushes and the sensor cases on MuJoCo,
with and without an estimator; prints a markdown table and writes the figures as JSON.

    PYTHONPATH=. python tools/estimation.py [--scenarios NAME ...] [--estimators none kalman ekf]
                                            [--jobs N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
from pathlib import Path

from gsmpc.control.estimator import ESTIMATORS
from gsmpc.study.metrics import CRITERIA
from gsmpc.study.runner import RunOptions, run_study
from gsmpc.study.scenarios import all_shipped, SCENARIOS

#: Goals of the study (the issue): a constant push must end within these of the rest state.
GOAL_X = 0.01  # [m] final |x - x_d|
GOAL_THETA = math.radians(0.25)  # [rad] final |theta - theta_s|


def rest_angle(f_m: float, p) -> float:
    """The only angle a pole pushed by a constant f_m [N] can rest at: tan(theta) = -f_m / (m g)."""
    return -math.atan2(f_m, p.m * p.g)


def figures(res, sc) -> dict:
    tr, m = res.trace, res.metrics
    f_m_end = float(tr["f_m"][-1])
    th_s = rest_angle(f_m_end, sc.plant_params)
    out = {"scenario": res.scenario, "case": res.case, "passed": bool(res.passed), "failures": res.failures,
           "fell": bool(m["fell"]), "final_x_err": m["final_x_err"], "final_theta_deg": math.degrees(tr["theta"][-1]),
           "theta_s_deg": math.degrees(th_s), "final_theta_err_deg": math.degrees(abs(tr["theta"][-1] - th_s)),
           "rms_theta_last_deg": math.degrees(m["rms_theta_last"]), "rms_x_last": m["rms_x_last"],
           "peak_theta_deg": math.degrees(m["peak_theta"])}
    out["push_goal"] = bool(not m["fell"] and m["final_x_err"] <= GOAL_X
                        and abs(tr["theta"][-1] - th_s) <= GOAL_THETA)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    pool = all_shipped()
    beyond = [n for n in pool if n not in SCENARIOS]
    ap.add_argument("--scenarios", nargs="+", default=beyond)
    ap.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=list(ESTIMATORS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    print(f"# {platform.node()} {platform.machine()} {os.cpu_count()} CPUs, load {os.getloadavg()}", file=sys.stderr)
    rows = []
    for est in a.estimators:
        scs = [pool[n] for n in a.scenarios if est != "none" or pool[n].sensor.full]
        if not scs:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            study = run_study(scs, RunOptions(out=Path(tmp), sinks=(), jobs=a.jobs, estimator=est))
        for r in study.results:
            rows.append({"estimator": est, **figures(r, pool[r.scenario])})
    print("| scenario | case | estimator | final abs(x - x_d) [m] | final theta [deg] (rest angle) | RMS theta last 10 s [deg] | fell | study criteria | push goal |")
    print("|---|---|---|---:|---:|---:|---|---|---|")
    for r in sorted(rows, key=lambda r: (a.scenarios.index(r["scenario"]), r["case"], a.estimators.index(r["estimator"]))):
        print(f"| {r['scenario']} | {r['case']} | {r['estimator']} | {r['final_x_err']:.4f} | "
              f"{r['final_theta_deg']:+.3f} ({r['theta_s_deg']:+.2f}) | {r['rms_theta_last_deg']:.3f} | "
              f"{'yes' if r['fell'] else 'no'} | {'pass' if r['passed'] else 'FAIL: ' + '; '.join(r['failures'])} | "
              f"{'yes' if r['push_goal'] else 'no'} |")
    print(f"\nload after: {os.getloadavg()}", file=sys.stderr)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
