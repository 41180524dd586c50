"""The estimation study (docs/estimation.md): the constant pushes and the sensor cases on MuJoCo,
with and without an estimator. Each finished scenario appends its cases' figures to a JSON-lines
file; ``--report`` prints the markdown table of such files.

    python -m tools.estimation --out FILE.jsonl [--scenarios NAME ...]
                                            [--estimators none kalman ekf] [--controller NAME] [--jobs N]
    python -m tools.estimation --report FILE.jsonl ...
    python -m tools.estimation --theory [--scenarios NAME ...]

``--theory`` is the cross-check of the sensor-noise figures (sensors without delay): the loop linearized at the upright
(the plant's ZOH model at theta = 0, the Kalman filter's model and gain there, the GSMPC's local
linear feedback on the estimate and on its previous input, by central differences) driven by the
sensor's white noise, its steady-state covariance from the discrete Lyapunov equation, beside the
same figures from case A on MuJoCo (the last 10 s).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

from gsmpc.control import CONTROLLERS, Controller, ControllerConfig
from gsmpc.control.estimator import ESTIMATORS
from gsmpc.study.metrics import check_case, settle_deadline
from gsmpc.study.runner import RunOptions, run_study
from gsmpc.study.scenarios import SCENARIOS, all_shipped

from .machine import describe, loadavg

#: Goals of the study for a constant push: the run ends within these of the rest state.
GOAL_X = 0.01  # [m] final |x - x_d|
GOAL_THETA = math.radians(0.25)  # [rad] final |theta - theta_rest|


def figures(res, sc, estimator: str) -> dict:
    """One case's row. ``final_*``: the last sample; ``final_mean_*``: the mean of the last
    ``Criteria.final_window``, which the study judges with a noisy sensor (and so does the push
    goal here); ``last_sample_verdict``: the study's criteria as if the last sample were judged."""
    tr, m = res.trace, res.metrics
    mean = "final_mean_" if sc.sensor.noisy else "final_"
    deadline = settle_deadline(sc) if res.case == "A" else None
    old = check_case(m, res.case, sc.noisy, deadline, min_duration=sc.duration)
    return {"scenario": res.scenario, "case": res.case, "estimator": estimator, "passed": bool(res.passed),
            "failures": res.failures, "last_sample_failures": old, "fell": bool(m["fell"]),
            "final_x_err": m["final_x_err"], "final_mean_x_err": m["final_mean_x_err"],
            "final_theta_deg": math.degrees(float(tr["theta"][-1])), "theta_s_deg": math.degrees(m["rest_theta"]),
            "final_mean_theta_deg": math.degrees(m["final_mean_theta"]),
            "final_x_dot": m["final_x_dot"], "final_mean_x_dot": m["final_mean_x_dot"],
            "rms_theta_last_deg": math.degrees(m["rms_theta_last"]), "rms_x_last": m["rms_x_last"],
            "peak_theta_deg": math.degrees(m["peak_theta"]),
            "push_goal": bool(not m["fell"] and m[mean + "x_err"] <= GOAL_X and m[mean + "theta"] <= GOAL_THETA)}


def report(paths) -> None:
    rows = [json.loads(line) for p in paths for line in Path(p).read_text().splitlines() if line.strip()]
    order = {n: i for i, n in enumerate(all_shipped())}
    est_order = {n: i for i, n in enumerate(ESTIMATORS)}
    print("| scenario | case | estimator | final abs(x - x_d) [m] (1 s mean) | final theta [deg] (rest angle) "
          "| abs(theta - rest), 1 s mean [deg] | RMS theta - rest, last 10 s [deg] | peak abs(theta) [deg] | fell "
          "| study criteria | last sample only |")
    print("|---|---|---|---:|---:|---:|---:|---:|---|---|---|")
    for r in sorted(rows, key=lambda r: (order.get(r["scenario"], 999), r["case"], est_order[r["estimator"]])):
        verdict = "pass" if r["passed"] else "FAIL: " + "; ".join(r["failures"])
        old = "pass" if not r["last_sample_failures"] else "FAIL: " + "; ".join(r["last_sample_failures"])
        print(f"| {r['scenario']} | {r['case']} | {r['estimator']} | {r['final_x_err']:.4f} ({r['final_mean_x_err']:.4f}) | "
              f"{r['final_theta_deg']:+.3f} ({r['theta_s_deg']:+.2f}) | {r['final_mean_theta_deg']:.3f} | "
              f"{r['rms_theta_last_deg']:.3f} | {r['peak_theta_deg']:.1f} | {'yes' if r['fell'] else 'no'} | {verdict} "
              f"| {old} |")


def linear_noise_floor(sc, h: float = 1e-4) -> dict:
    """RMS of theta [deg], x [m], x_dot [m/s] and of the estimate's theta error [deg] of the loop
    linearized at the upright under the sensor noise of ``sc``; and the standard deviation of
    their means over ``Criteria.final_window`` (the linear theory of the module docstring)."""
    import numpy as np
    import scipy.linalg as sla

    from gsmpc.control.estimator import make_estimator
    from gsmpc.model.linearize import model_bank
    from gsmpc.study.metrics import CRITERIA

    opts = RunOptions()
    ctl = Controller(opts.config)
    est = make_estimator("kalman", sc.sensor, ctl.Ts, ctl.params, opts.config.model)
    upright = est.active(np.zeros(6))
    Aa, Ba, _ = est.models[upright]
    L, _ = est.gains[upright]
    C = est.C
    (m0,) = model_bank(ctl.Ts, opts.config.model, [0.0], ctl.params)
    Ad, Bu = m0.Ad, m0.Bd[:, 0]

    def u_of(z, u_prev=0.0):
        ctl.reset()
        ctl.u_prev = u_prev
        return ctl.decide(z[:4], 0.0, z[4:]).u

    F = np.array([(u_of(h * e) - u_of(-h * e)) / (2 * h) for e in np.eye(6)])
    Fu = (u_of(np.zeros(6), h) - u_of(np.zeros(6), -h)) / (2 * h)
    # s_k = [X_k, z_k, u_{k-1}]; u_k = F z_k + Fu u_{k-1}; the filter predicts with u_k, corrects with y_{k+1}
    Fs = np.concatenate([np.zeros(4), F, [Fu]])
    Xs = np.hstack([Ad, np.zeros((4, 7))]) + np.outer(Bu, Fs)
    Zs = (np.eye(6) - L @ C) @ (np.hstack([np.zeros((6, 4)), Aa, np.zeros((6, 1))]) + np.outer(Ba, Fs)) \
        + L @ C[:, :4] @ Xs
    Phi = np.vstack([Xs, Zs, Fs])
    V = np.diag(sc.sensor.variances())
    G = np.zeros((11, len(V)))
    G[4:10] = L
    P = sla.solve_discrete_lyapunov(Phi, G @ V @ G.T)
    n = int(round(CRITERIA.final_window / ctl.Ts))

    def mean_std(i):  # the standard deviation of the mean of n consecutive samples of state i
        c = np.zeros(11)
        c[i] = 1.0
        r, M = [], P.copy()
        for _ in range(n):
            r.append(c @ M @ c)
            M = Phi @ M
        r = np.array(r)
        k = np.arange(1, n)
        return math.sqrt((n * r[0] + 2 * np.sum((n - k) * r[1:])) / n ** 2)

    e = np.zeros(11)
    e[2], e[6] = 1.0, -1.0
    return {"spectral_radius": float(max(abs(np.linalg.eigvals(Phi)))),
            "rms_theta_deg": math.degrees(math.sqrt(P[2, 2])), "rms_x": math.sqrt(P[0, 0]),
            "rms_x_dot": math.sqrt(P[1, 1]), "rms_theta_hat_err_deg": math.degrees(math.sqrt(e @ P @ e)),
            "mean_std_theta_deg": math.degrees(mean_std(2)), "mean_std_x_dot": mean_std(1)}


def theory(names) -> None:
    """--theory: the linear noise floor beside case A of each scenario on MuJoCo."""
    import numpy as np

    from gsmpc.control.estimator import make_estimator
    from gsmpc.plant import make_plant
    from gsmpc.study.loop import run_case

    pool = all_shipped()
    print("| scenario | | RMS theta [deg] | RMS x [mm] | RMS x_dot [m/s] | RMS theta_hat - theta [deg] |")
    print("|---|---|---:|---:|---:|---:|")
    for name in names:
        sc = pool[name]
        lin = linear_noise_floor(sc)
        opts = RunOptions()
        ctl = Controller(opts.config)
        est = make_estimator("kalman", sc.sensor, ctl.Ts, ctl.params, opts.config.model)
        tr = run_case(sc, "A", make_plant(opts.plant, sc.plant_params), ctl, estimator=est).trace
        last = tr["t"] >= tr["t"][-1] + ctl.Ts - 10.0 - 1e-9

        def rms(v):
            return float(np.sqrt(np.mean(np.asarray(v)[last] ** 2)))

        print(f"| {name} | linear theory | {lin['rms_theta_deg']:.3f} | {1e3 * lin['rms_x']:.2f} | "
              f"{lin['rms_x_dot']:.4f} | {lin['rms_theta_hat_err_deg']:.3f} |")
        print(f"| {name} | MuJoCo, case A, last 10 s | {math.degrees(rms(tr['theta'])):.3f} | "
              f"{1e3 * rms(tr['x'] - sc.x_d):.2f} | {rms(tr['x_dot']):.4f} | "
              f"{math.degrees(rms(tr['theta_hat'] - tr['theta'])):.3f} |")
        print(f"|  | (theory: closed-loop spectral radius {lin['spectral_radius']:.4f}; the mean over the "
              f"final window has std {lin['mean_std_theta_deg']:.3f} deg and {lin['mean_std_x_dot']:.4f} m/s) | | | | |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    pool = all_shipped()
    ap.add_argument("--scenarios", nargs="+", default=[n for n in pool if n not in SCENARIOS],
                    choices=list(pool), metavar="NAME")
    ap.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=list(ESTIMATORS))
    ap.add_argument("--controller", choices=list(CONTROLLERS), default="gsmpc")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, help="JSON-lines file the figures are appended to")
    ap.add_argument("--report", nargs="+", type=Path, help="print the table of these JSON-lines files")
    ap.add_argument("--theory", action="store_true", help="the linear noise floor beside MuJoCo (sensor cases)")
    a = ap.parse_args(argv)
    if a.theory:
        print(f"# {describe()}")
        names = a.scenarios if a.scenarios != ap.get_default("scenarios") else \
            [n for n, sc in pool.items() if sc.sensor.noisy and not sc.sensor.delay and n.startswith("pulse_")]
        late = [n for n in names if pool[n].sensor.delay]
        if late:
            ap.error(f"--theory models no sensor delay; these scenarios have one: {', '.join(late)}")
        theory(names)
        return 0
    if a.report:
        report(a.report)
        return 0
    if a.out is None:
        ap.error("--out is required (or --report)")
    print(f"# {describe()}", file=sys.stderr)
    for est in a.estimators:
        for name in a.scenarios:
            sc = pool[name]
            if est == "none" and not sc.sensor.full:
                continue  # no velocities to hand the controller
            t0 = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                study = run_study([sc], RunOptions(out=Path(tmp), sinks=(), jobs=a.jobs, estimator=est,
                                                   config=ControllerConfig(kind=a.controller)))
            with open(a.out, "a") as fh:
                for r in study.results:
                    fh.write(json.dumps({"controller": a.controller, **figures(r, sc, est)}) + "\n")
            print(f"{a.controller} {est} {name}: {sum(r.passed for r in study.results)}/{len(study.results)} pass "
                  f"({time.perf_counter() - t0:.0f} s, load {loadavg()})", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
