"""The swing-up from hanging beside the time-optimal one: the numbers of docs/robustness.md
("Swing-up from hanging") and the figure docs/img/swingup.png.

Usage (from the repository root)::

    python -m tools.swingup            # solve, run, draw (a few minutes)
    python -m tools.swingup --render   # the figure from docs/swingup_results.json

1. The minimum-time swing-up (``gsmpc.control.swingup_plan.time_optimal_swingup``, every start
   of ``GUESSES``): hanging at rest at x = 0 to upright at rest at x = 0 (and at 5 m, both ways
   round; with x free; with the plant's M x 1.7), |u| <= 100 N, Table 1's friction.
2. Case A of the shipped swing-ups ``swingup_xd0`` and ``swingup_xd5`` (beyond.toml) with the
   ``swingup`` controller on MuJoCo through the public API: its default (the planned swing-up)
   and the pump alone (``planned = false``), and with M x 1.7 / eta x 0.7 / M x 1.25 and
   eta x 0.85 in the plant. Settle times are the study's (``case_metrics``).

The results go to docs/swingup_results.json; the figure draws x, theta and u against time for
x_d = 0 and 5 m, the runs beside the time-optimal swing-up.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

import gsmpc
from gsmpc.control.swingup_plan import time_optimal_swingup
from gsmpc.study.scenarios import get_scenario

from .machine import describe

DOCS = Path("docs")
RESULTS = DOCS / "swingup_results.json"
FIGURE = DOCS / "img" / "swingup.png"
SPAN = 5.0  # [s] of each run kept and drawn
#: The plant mismatches tried (the controller keeps Table 1).
MISMATCH = {"M x 1.7": {"M": 1.7}, "eta x 0.7": {"eta": 7.0}, "M x 1.25, eta x 0.85": {"M": 1.25, "eta": 8.5}}


def optimum(distance, **kw) -> dict:
    o = time_optimal_swingup(distance, **kw)

    def r6(a):
        return [round(float(v), 6) for v in a]

    return {"T": o.T, "t": r6(o.t), "x": r6(o.X[:, 0]), "theta": r6(o.X[:, 2]), "u": r6(o.u), "solve_time": o.solve_time}


def run(name: str, settings: dict, plant: dict | None = None) -> dict:
    """Case A of a shipped swing-up with the swingup controller; the trace (up to SPAN) only on
    the nominal plant (the figure's)."""
    sc = get_scenario(name)
    if plant:
        sc = replace(sc, plant=tuple(sorted(plant.items())))
    overrides = {"controller.kind": "swingup", **{f"controller.{k}": v for k, v in settings.items()}}
    with tempfile.TemporaryDirectory() as out:
        opts = gsmpc.RunOptions(out=Path(out), sinks=(), plant="mujoco", cases=("A",), jobs=1,
                                set=tuple(overrides.items()))
        res = gsmpc.run_study([sc], opts).results[0]
    m, tr = res.metrics, res.trace
    keep = np.asarray(tr["t"]) <= SPAN
    modes = list(tr["mode"])
    switches = [(float(tr["t"][k]), modes[k]) for k in range(1, len(modes)) if modes[k] != modes[k - 1]]
    out = {"settle_time": m["settle_time"], "max_x_err": m["max_x_err"], "peak_u": m["peak_u"],
           "passed": res.passed, "failures": res.failures, "step_time_median": m["step_time_median"],
           "switches": switches}
    if not plant:
        out["trace"] = {k: np.round(np.asarray(tr[k], dtype=float)[keep], 5).tolist() for k in ("t", "x", "theta", "u")}
    return out


def compute() -> dict:
    out = {"machine": describe(), "optimum": {}, "runs": {}}
    print("time-optimal swing-ups ...", file=sys.stderr)
    out["optimum"]["x_d = 0"] = optimum(0.0)
    out["optimum"]["x_d = 5"] = optimum(5.0, both_ways=True)
    out["optimum"]["x free"] = optimum(None)
    out["optimum"]["x_d = 0, M x 1.7"] = optimum(0.0, p=gsmpc.PARAMS.replace(M=1.7))
    for name in ("swingup_xd0", "swingup_xd5"):
        for label, settings in (("planned", {}), ("pump", {"planned": False})):
            print(f"{name} {label} ...", file=sys.stderr)
            out["runs"][f"{name} {label}"] = run(name, settings)
            for what, plant in MISMATCH.items():
                out["runs"][f"{name} {label}, {what}"] = run(name, settings, plant)
    return out


def table(data: dict) -> str:
    o, r = data["optimum"], data["runs"]
    lines = ["| | time-optimal [s] | planned swing-up: settled [s] | pump: settled [s] |", "|---|---|---|---|"]
    for xd, name in (("0", "swingup_xd0"), ("5", "swingup_xd5")):
        T = o[f"x_d = {xd}"]["T"]
        for what in ("", *MISMATCH):
            key = f", {what}" if what else ""
            a, b = r[f"{name} planned{key}"], r[f"{name} pump{key}"]
            lines.append(f"| x_d = {xd} m{key} | {T:.3f} | {a['settle_time']:.2f} ({a['settle_time'] / T:.2f}×) | "
                         f"{b['settle_time']:.2f} ({b['settle_time'] / T:.2f}×) |" if not what else
                         f"| x_d = {xd} m, plant {what} | | {a['settle_time']:.2f} | {b['settle_time']:.2f} |")
    return "\n".join(lines)


def figure(data: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True)
    for j, (xd, name) in enumerate((("0", "swingup_xd0"), ("5", "swingup_xd5"))):
        o = data["optimum"][f"x_d = {xd}"]
        for label, style in (("planned", "-"), ("pump", "-")):
            r = data["runs"][f"{name} {label}"]
            tr = r["trace"]
            t = np.asarray(tr["t"])
            title = {"planned": "swingup (planned swing-up, TV-LQR, then GSMPC)", "pump": "swingup, planned = false (energy pump, then GSMPC)"}[label]
            line, = axes[0, j].plot(t, tr["x"], style, lw=1.3, label=f"{title}: settled {r['settle_time']:.2f} s")
            axes[1, j].plot(t, np.degrees(tr["theta"]), style, lw=1.3, color=line.get_color())
            axes[2, j].step(t, tr["u"], where="post", lw=1.0, color=line.get_color())
            axes[0, j].axvline(r["settle_time"], color=line.get_color(), lw=0.6, ls=":")
        t = np.asarray(o["t"])
        axes[0, j].plot(t, o["x"], "k--", lw=1.1, label=f"time-optimal (|u| ≤ 100 N): {o['T']:.3f} s")
        axes[1, j].plot(t, np.degrees(o["theta"]), "k--", lw=1.1)
        axes[2, j].step(t[:-1], o["u"], "k--", lw=0.9, where="post")
        axes[0, j].set_title(f"{name}, case A: from hanging at rest to x_d = {xd} m")
        axes[0, j].legend(fontsize=7.5, loc="lower right" if xd == "5" else "upper right")
        axes[2, j].set_xlabel("t [s]")
        axes[2, j].set_xlim(0.0, 4.0)
    axes[0, 0].set_ylabel("x [m]")
    axes[1, 0].set_ylabel("θ [deg] (continuous)")
    axes[2, 0].set_ylabel("u [N]")
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--render", action="store_true", help="no solves or runs: the figure from the JSON")
    args = ap.parse_args(argv)
    if args.render:
        data = json.loads(RESULTS.read_text())
    else:
        data = compute()
        RESULTS.write_text(json.dumps(data, indent=1) + "\n")
    figure(data)
    o = data["optimum"]
    print("time-optimal: " + "; ".join(f"{k} {v['T']:.3f} s" for k, v in o.items()))
    print(table(data))
    for k, r in data["runs"].items():
        print(f"{k}: settle {r['settle_time']:.2f} s, max |x - x_d| {r['max_x_err']:.2f} m, peak |u| {r['peak_u']:.1f} N, "
              f"step median {r['step_time_median'] * 1e6:.0f} us, switches {r['switches']}, passed {r['passed']}")
    print(data["machine"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
