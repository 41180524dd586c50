"""The 24 cases for every controller of the registry's study (GSMPC, single MPC, LQR, NMPC, RTI, tracking,
swingup, robust)
beside the time-optimal limit: the table of docs/comparison.md and docs/comparison_xd20.png.

Usage (from the repository root)::

    python -m tools.baselines --jobs 2            # all eight controllers
    python -m tools.baselines --only nmpc --jobs 1  # one of them (the rest from the JSON)
    python -m tools.baselines --render             # table and figure from the JSON only
    python -m tools.baselines --robustness-only --no-limits   # only the off-the-model runs
    python -m tools.baselines --render --sweeps runs/sweeps/eta_M.parquet runs/sweeps/roa_circle.parquet
                                                   # the off-the-model table's map and region columns

Every controller runs through the public API (``gsmpc.run_study`` with ``RunOptions`` and a
``ControllerConfig``) on MuJoCo with no sinks, the linear MPCs on DAQP. The per-case figures
(``CaseResult.metrics``, with the step times the loop measures) and the x_d = 20 case-A traces
are kept in docs/baselines_results.json, so one controller can be rerun alone. The table goes
between the ``<!-- baselines -->`` markers of docs/comparison.md (the rest of the file is kept);
the discussion between ``<!-- baselines-discussion -->`` markers is hand-written and kept.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import gsmpc
from gsmpc.control.trajectory import PlanCache, PlanSettings, plan_move
from gsmpc.study.metrics import CRITERIA, in_band

from .machine import describe, split_load

DOCS = Path("docs")
RESULTS = DOCS / "baselines_results.json"
TABLE_FILE = DOCS / "comparison.md"
FIGURE = DOCS / "comparison_xd20.png"
BEGIN, END = "<!-- baselines -->", "<!-- /baselines -->"
DISC_BEGIN, DISC_END = "<!-- baselines-discussion -->", "<!-- /baselines-discussion -->"

#: The controllers compared: key -> (title, registry kind). The same shipped settings; the linear
#: MPCs on DAQP (the faster backend; the same u as OSQP to 1e-6 N, docs/bench.md).
CONTROLLERS = {
    "gsmpc": ("GSMPC (paper, affine models)", "gsmpc"),
    "single": ("single MPC at θ = 0", "single"),
    "lqr": ("saturated LQR at θ = 0", "lqr"),
    "nmpc": ("nonlinear MPC (IPOPT)", "nmpc"),
    "rti": ("nonlinear MPC by real-time iteration (DAQP)", "rti"),
    "tracking": ("planned move + TV-LQR, then GSMPC", "tracking"),
    "swingup": ("swing-up (energy pump or planned), caught by GSMPC", "swingup"),
    "robust": ("adaptive planned move, funnel, swing-up/GSMPC catcher", "robust"),
}
SOLVER = "daqp"
FIGURE_CASE = ("pulse_xd20", "A")
FIGURE_SPAN = 14.0  # [s] of the figure case kept in the JSON
FIGURE_XLIM = 9.0  # [s] drawn: GSMPC, the slowest that holds the pole, settles at 7.4 s

#: The time-optimal limit: the planner with no force reserve and the pole kept above the
#: horizontal (|theta| <= 85 deg; unbounded, the 40 m move swings the pole over the top).
LIMIT = PlanSettings(force_reserve=0.0, theta_limit=math.radians(85.0), free_intervals=200)


def config_of(key: str):
    """The shipped settings of a compared controller, its linear MPCs on SOLVER."""
    return gsmpc.ControllerConfig(kind=CONTROLLERS[key][1], mpc=gsmpc.MPCSettings(solver=SOLVER))


def run_controller(key: str, jobs: int) -> dict:
    """The 24 cases of one controller: per-case rows and the figure case's trace."""
    title, _ = CONTROLLERS[key]
    cfg = config_of(key)
    scenarios = list(gsmpc.SCENARIOS.values())
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        res = gsmpc.run_study(scenarios, gsmpc.RunOptions(out=Path(out), config=cfg, sinks=(), jobs=jobs))
        wall = time.perf_counter() - t0
    rows, trace = [], None
    for r in res.results:
        m = r.metrics
        rows.append({"scenario": r.scenario, "case": r.case, "passed": r.passed, "fell": bool(m["fell"]),
                     "settle_time": m["settle_time"], "peak_theta_deg": math.degrees(m["peak_theta"]),
                     "peak_u": m["peak_u"], "step_time_median": m.get("step_time_median"),
                     "step_time_p95": m.get("step_time_p95"), "failures": r.failures})
        if (r.scenario, r.case) == FIGURE_CASE:
            keep = np.asarray(r.trace["t"]) <= FIGURE_SPAN
            trace = {k: np.round(np.asarray(r.trace[k], dtype=float)[keep], 5).tolist() for k in ("t", "x", "theta", "u")}
    return {"title": title, "rows": rows, "trace": trace, "wall_time": wall, "machine": describe(),
            "jobs": res.jobs, "robustness": robustness_runs(cfg)}


#: The single runs of the robustness table: (label, scenario, case, plant changes). The issue's
#: +19 % (one step of the eta x M map's geometric grid) on the 20 m move, and the swing-up from hanging.
ROBUSTNESS_RUNS = (("M x 1.19", "pulse_xd20", "A", (("M", 1.189207115002721),)),
                   ("eta x 1.19", "pulse_xd20", "A", (("eta", 11.89207115002721),)),
                   ("swing-up", "swingup_xd0", "A", ()))


def robustness_runs(cfg) -> dict:
    """Each ROBUSTNESS_RUNS case with this controller: settle time, fell, passed."""
    from dataclasses import replace

    out = {}
    for label, name, case, plant in ROBUSTNESS_RUNS:
        sc = gsmpc.get_scenario(name)
        if plant:
            sc = replace(sc, plant=plant)
        with tempfile.TemporaryDirectory() as tmp:
            res = gsmpc.run_study([sc], gsmpc.RunOptions(out=Path(tmp), config=cfg, sinks=(), cases=(case,),
                                                         jobs=1)).results[0]
        out[label] = {"settle_time": res.metrics["settle_time"], "fell": bool(res.metrics["fell"]),
                      "passed": res.passed}
    return out


def sweep_columns(paths) -> dict:
    """Per controller, from sweep datasets (the first that has the controller wins): the eta x M
    map's falls, passes and falls where another controller of the map stands; the region of
    attraction's runs settled with the cart in its bound. A dataset is known by its sweep's name
    (eta_M..., roa_circle...)."""
    from gsmpc.sweep.plots import Results

    out: dict[str, dict] = {}
    for path in paths:
        res = Results(Path(path))
        kind = "eta_M" if res.name.startswith("eta_M") else "roa" if res.name.startswith("roa_circle") else None
        if kind is None:
            continue
        if kind == "eta_M":
            fell = {}
            for c in res.controllers:
                r = res.rows(c)
                fell[c] = {(float(e), float(m)): bool(f) for e, m, f in zip(r["plant.eta"], r["plant.M"], r["fell"])}
            for c in res.controllers:
                others = [o for o in fell if o != c]
                worse = sum(1 for cell, f in fell[c].items() if f and any(not fell[o].get(cell, True) for o in others))
                r = res.rows(c)
                out.setdefault(c, {}).setdefault("eta_M", {"falls": int(np.sum(r["fell"])), "passed": int(np.sum(r["passed"])),
                                                           "n": len(r["fell"]), "falls_where_another_stands": worse,
                                                           "sweep": res.name})
        else:
            for c in res.controllers:
                r = res.rows(c)
                ok = r["passed"].astype(bool) & (r["max_x_err"].astype(float) <= 3.0 + 1e-9)
                out.setdefault(c, {}).setdefault("roa", {"settled": int(np.sum(ok)), "n": len(ok), "sweep": res.name})
    return out


def band_entry(X: np.ndarray, Ts: float, x_d: float) -> float:
    """First time from which a plan stays in the study's settle band (it rests at x_d after)."""
    ok = in_band(X[:, 0], X[:, 2], x_d)
    bad = np.flatnonzero(~ok)
    return float((bad[-1] + 1) * Ts) if len(bad) else 0.0


def limits() -> dict:
    """The time-optimal limit per distance, and the planning cost of the tracking controller's
    default plans: cold (an empty cache) and warm (the same cache again)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        cache = PlanCache(Path(tmp))
        for d in (1.0, 20.0, 40.0):
            lim = plan_move(d, gsmpc.PARAMS, LIMIT)
            t0 = time.perf_counter()
            cold = cache.get(d)
            t_cold = time.perf_counter() - t0
            t0 = time.perf_counter()
            warm = cache.get(d)
            t_warm = time.perf_counter() - t0
            assert warm.cached
            out[str(d)] = {"t_min": lim.t_min, "band_entry": band_entry(lim.X, lim.Ts, d),
                           "peak_theta_deg": math.degrees(float(np.abs(lim.X[:, 2]).max())),
                           "plan_t_min": cold.t_min, "plan_duration": cold.duration,
                           "plan_band_entry": band_entry(cold.X, cold.Ts, d),
                           "plan_cold_s": t_cold, "plan_warm_s": t_warm, "limit_X": lim.X[:, [0, 2]].tolist(),
                           "limit_u": lim.u.tolist(), "Ts": lim.Ts}
    out["machine"] = describe()
    return out


def _n(v, digits=2) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def summary(rows: list[dict]) -> dict:
    settle = {}
    for r in rows:
        if r["case"] == "A" and r["scenario"].startswith("pulse_"):
            settle[r["scenario"]] = r["settle_time"] if r["passed"] or not r["fell"] else math.nan
    st_med = [r["step_time_median"] for r in rows if r["step_time_median"] is not None]
    st_p95 = [r["step_time_p95"] for r in rows if r["step_time_p95"] is not None]
    return {"passed": sum(r["passed"] for r in rows), "n": len(rows), "fell": sum(r["fell"] for r in rows),
            "settle": [settle.get(f"pulse_xd{d}", math.nan) for d in (1, 20, 40)],
            "peak_theta": max(r["peak_theta_deg"] for r in rows), "peak_u": max(r["peak_u"] for r in rows),
            "step_med": float(np.median(st_med)) if st_med else math.nan,
            "step_p95": float(np.max(st_p95)) if st_p95 else math.nan}


def table(results: dict, lim: dict) -> list[str]:
    out = ["| controller | passed | falls | case A settle x_d = 1 / 20 / 40 [s] | peak θ [deg] | peak \\|u\\| [N] "
           "| step median [µs] | step p95 [µs] |", "|---|---|---|---|---|---|---|---|"]
    for key, (title, _) in CONTROLLERS.items():
        if key not in results:
            out.append(f"| {title} (`{key}`) | not run | | | | | | |")
            continue
        s = summary(results[key]["rows"])
        settle = " / ".join("fell" if math.isnan(v) else _n(v) for v in s["settle"])
        out.append(f"| {title} (`{key}`) | {s['passed']}/{s['n']} | {s['fell']} | {settle} | {s['peak_theta']:.1f} "
                   f"| {s['peak_u']:.1f} | {s['step_med'] * 1e6:.0f} | {s['step_p95'] * 1e6:.0f} |")
    if lim:
        d = [lim[str(x)] for x in (1.0, 20.0, 40.0)]
        out.append("| time-optimal limit (\\|u\\| ≤ 100 N, \\|θ\\| ≤ 85°): minimum time (band entry on the 0.02 s grid) | - | - | "
                   + " / ".join(f"{v['t_min']:.2f} ({v['band_entry']:.2f})" for v in d)
                   + f" | {max(v['peak_theta_deg'] for v in d):.1f} | 100.0 | - | - |")
    return out


def robustness_table(results: dict, sweeps: dict) -> list[str]:
    out = ["| controller | η × M map: falls / passes (falls where another stands) | pulse_xd20 A at M × 1.19 / η × 1.19: "
           "settle [s] (× its nominal) | swing-up from hanging (swingup_xd0 A) [s] | region of attraction over the "
           "circle (settled, cart within 3 m) |", "|---|---|---|---|---|"]
    for key, (title, _) in CONTROLLERS.items():
        res = results.get(key)
        if res is None:
            continue
        rob = res.get("robustness") or {}
        nominal = summary(res["rows"])["settle"][1]
        cells = []
        for label in ("M x 1.19", "eta x 1.19"):
            v = rob.get(label)
            if v is None:
                cells.append("-")
            elif v["fell"]:
                cells.append("fell")
            elif not v["passed"]:
                cells.append(f"{_n(v['settle_time'])} (fails)")
            else:
                cells.append(f"{_n(v['settle_time'])} ({v['settle_time'] / nominal:.2f} ×)" if nominal == nominal
                             else _n(v["settle_time"]))
        sw = rob.get("swing-up")
        swing = "-" if sw is None else "fell" if sw["fell"] and not sw["passed"] else \
            (_n(sw["settle_time"]) if sw["passed"] else "not settled")
        em = sweeps.get(key, {}).get("eta_M")
        em_text = "-" if em is None else f"{em['falls']} / {em['passed']} of {em['n']} ({em['falls_where_another_stands']})"
        roa = sweeps.get(key, {}).get("roa")
        roa_text = "-" if roa is None else f"{roa['settled']} / {roa['n']}"
        out.append(f"| `{key}` | {em_text} | {' / '.join(cells)} | {swing} | {roa_text} |")
    return out


def planning(lim: dict) -> list[str]:
    out = ["| x_d [m] | plan T* [s] | plan length [s] | plan enters the band [s] | planning, cold cache [s] "
           "| warm cache [ms] |", "|---|---|---|---|---|---|"]
    for x in (1.0, 20.0, 40.0):
        v = lim[str(x)]
        out.append(f"| {x:g} | {v['plan_t_min']:.3f} | {v['plan_duration']:.2f} | {v['plan_band_entry']:.2f} "
                   f"| {v['plan_cold_s']:.2f} | {v['plan_warm_s'] * 1e3:.1f} |")
    return out


def render(data: dict) -> None:
    results, lim = data.get("controllers", {}), data.get("limits", {})
    lines = [BEGIN, "## All controllers of the registry beside the time-optimal limit", "",
             "Generated by `tools/baselines.py` (MuJoCo plant, the 24 cases and criteria of the study, the "
             f"shipped settings of each controller, linear MPCs on {SOLVER.upper()}). \"settle\" is case A of "
             "the pulse scenarios; falls counts cases where |θ| reached 90°. Step times are the wall time of "
             "`controller.step` measured by the loop: the median over the 24 cases of each case's median, and "
             "the largest per-case p95 (tracking: a case's first step includes fetching the plan, one sample "
             "of 1500 that moves neither figure; the planning table gives that cost).", ""]
    lines += table(results, lim)
    lines += ["", "Peak θ is over all 24 cases; after a fall the run goes on and the pole swings down "
              "(the single MPC's figure). Runs: " + (split_load(next(iter(results.values()))["machine"])[0]
                                                   if results else "") + "; " + "; ".join(
        f"{k} {v['wall_time']:.0f} s with {v['jobs']} job(s) (load {split_load(v['machine'])[1]})"
        for k, v in results.items()) + ". The machine was shared with other work: the step times are "
        "inflated and comparable only with each other.", ""]
    if any(v.get("robustness") for v in results.values()):
        lines += ["### Off the model", "",
                  "The same controllers on plants they were not built for and from hanging (each the shipped "
                  "settings, Table 1 in the controller). The map and the region come from the sweeps "
                  "`eta_M` and `roa_circle` (docs/robustness.md; their datasets given by `--sweeps`); \"falls "
                  "where another stands\" counts the map's cells where this controller drops the pole and "
                  "another controller of the map keeps it; \"-\": not in that sweep (the NMPCs cost minutes a run there). "
                  "Exact state (the estimator of each row: none).", ""]
        lines += robustness_table(results, data.get("sweeps", {}))
        lines.append("")
    if lim:
        lines += ["Planning cost of `tracking` (its default plans: 10 N force reserve, |θ| ≤ 55°, on the Ts = "
                  "0.02 s grid; cold = plan and store, warm = read from the disk cache; the in-memory TV-LQR "
                  f"gains are computed once per move and process on top). {lim['machine']}.", ""]
        lines += planning(lim)
        lines.append("")
    lines += ["![x, θ and u for pulse_xd20 case A](comparison_xd20.png)", "", END]
    text = TABLE_FILE.read_text() if TABLE_FILE.exists() else "# Comparison\n"
    if BEGIN in text and END in text:
        a, b = text.index(BEGIN), text.index(END) + len(END)
        text = text[:a] + "\n".join(lines) + text[b:]
    else:
        head, _, rest = text.partition("\n")
        text = head + "\n\n" + "\n".join(lines) + "\n\n" + DISC_BEGIN + "\n(discussion)\n" + DISC_END + "\n" + rest
    TABLE_FILE.write_text(text)
    figure(results, lim)


def figure(results: dict, lim: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for key, (title, _) in CONTROLLERS.items():
        tr = results.get(key, {}).get("trace")
        if not tr:
            continue
        t, th = np.asarray(tr["t"]), np.asarray(tr["theta"])
        sel = t <= FIGURE_SPAN
        fell = np.flatnonzero(np.abs(th) >= CRITERIA.fall_angle)
        if len(fell):  # drawn up to the fall, marked there
            sel &= t <= t[fell[0]]
            title += f" (fell at {t[fell[0]]:.2f} s)"
        line, = axes[0].plot(t[sel], np.asarray(tr["x"])[sel], label=title, lw=1.2)
        axes[1].plot(t[sel], np.degrees(th[sel]), lw=1.2, color=line.get_color())
        axes[2].plot(t[sel], np.asarray(tr["u"])[sel], lw=1.0, color=line.get_color())
        if len(fell):
            axes[1].plot(t[fell[0]], np.degrees(th[fell[0]]), "x", color=line.get_color(), ms=8)
    v = lim.get("20.0")
    if v:
        X = np.asarray(v["limit_X"])
        tl = np.arange(len(X)) * v["Ts"]
        axes[0].plot(tl, X[:, 0], "k--", lw=1, label="time-optimal limit (|u| ≤ 100 N)")
        axes[1].plot(tl, np.degrees(X[:, 1]), "k--", lw=1)
        axes[2].step(tl[:-1], v["limit_u"], "k--", lw=0.8, where="post")
        for ax in axes:
            ax.axvline(v["t_min"], color="k", lw=0.6, ls=":")
    band = CRITERIA.band_x_frac * 20.0
    axes[0].axhspan(20.0 - band, 20.0 + band, color="0.85", zorder=0)
    axes[0].set_ylabel("x [m]")
    axes[1].set_ylabel("θ [deg]")
    axes[2].set_ylabel("u [N]")
    axes[2].set_xlabel("t [s]")
    axes[2].set_xlim(0.0, FIGURE_XLIM)
    axes[0].legend(fontsize=8, loc="lower right")
    axes[0].set_title("pulse_xd20, case A (no disturbance before 8 s): x_d = 20 m; dotted: minimum time")
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", choices=list(CONTROLLERS), help="run only these (the rest from the JSON)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--render", action="store_true", help="no runs: table and figure from the JSON")
    ap.add_argument("--no-limits", action="store_true", help="keep the limit and planning figures of the JSON")
    ap.add_argument("--robustness-only", action="store_true",
                    help="run only the off-the-model runs (the 24 cases' rows from the JSON)")
    ap.add_argument("--sweeps", nargs="*", default=None, metavar="DATASET",
                    help="sweep datasets (OUT/NAME.parquet) of eta_M and roa_circle for the off-the-model table")
    a = ap.parse_args(argv)
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    data.setdefault("controllers", {})
    if a.sweeps:
        data["sweeps"] = sweep_columns(a.sweeps)
        RESULTS.write_text(json.dumps(data, default=float))
    if not a.render:
        print(describe(), flush=True)
        if not a.no_limits:
            data["limits"] = limits()
            print("limits:", {k: (round(v["t_min"], 3), round(v["plan_cold_s"], 2), round(v["plan_warm_s"] * 1e3, 1))
                              for k, v in data["limits"].items() if k != "machine"}, flush=True)
        for key in a.only or list(CONTROLLERS):
            if a.robustness_only:
                if key not in data["controllers"]:
                    print(f"{key}: no 24-case rows in {RESULTS}; run it without --robustness-only first", flush=True)
                    continue
                data["controllers"][key]["robustness"] = robustness_runs(config_of(key))
                print(key, data["controllers"][key]["robustness"], flush=True)
                RESULTS.write_text(json.dumps(data, default=float))
                continue
            data["controllers"][key] = run_controller(key, a.jobs)
            s = summary(data["controllers"][key]["rows"])
            print(key, s, f"{data['controllers'][key]['wall_time']:.0f} s", flush=True)
            RESULTS.write_text(json.dumps(data, default=float))
    render(data)
    print(f"wrote {TABLE_FILE} and {FIGURE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
