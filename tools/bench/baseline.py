"""The same figures by an older checkout's benchmark, in the same run: its ``tools/bench.py``
(``--quick --skip-paper``, or ``--skip-paper``) run as a subprocess with that checkout on
PYTHONPATH from a temporary folder, its JSON read back. The step latencies and the throughput
of both are then set side by side (``compare``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from .common import ns

__all__ = ["run_baseline", "compare", "interleaved"]


def run_baseline(checkout: Path, quick: bool) -> dict:
    checkout = Path(checkout).resolve()
    with tempfile.TemporaryDirectory(prefix="gsmpc-bench-old-") as tmp:
        out = Path(tmp) / "old.json"
        cmd = [sys.executable, str(checkout / "tools" / "bench.py"), "--skip-paper", "--out", str(out)]
        if quick:
            cmd.append("--quick")
        env = dict(os.environ, PYTHONPATH=str(checkout))
        t0 = ns()
        p = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True)
        wall = (ns() - t0) / 1e9
        if p.returncode or not out.is_file():
            return {"error": p.stderr[-2000:], "returncode": p.returncode}
        doc = json.loads(out.read_text())
    doc["bench_wall_s"] = wall
    return doc


def _lat(doc, label, solver):
    e = doc.get("latency", {}).get(label, {}).get(solver)
    return e.get("median_us") if isinstance(e, dict) else None


def compare(new: dict, old: dict) -> list[dict]:
    """Rows (figure, old, new, new/old) of the step latencies and the throughput."""
    rows = []
    for label in new.get("latency", {}):
        for solver in ("osqp", "daqp"):
            rows.append({"figure": f"Controller.step median [us], {label}, {solver}",
                         "old": _lat(old, label, solver), "new": _lat(new, label, solver)})
    for solver in ("osqp", "daqp"):
        o, n = old.get("throughput", {}).get(solver), new.get("throughput", {}).get(solver)
        if isinstance(o, dict) and isinstance(n, dict):
            rows.append({"figure": f"throughput: pulse_xd20 D logs off [s], {solver}", "old": o.get("logs_off_s"),
                         "new": n.get("logs_off_s")})
            rows.append({"figure": f"throughput: Controller.step median in run_case [us], {solver}",
                         "old": o.get("step_median_us"), "new": n.get("step_median_us")})
    for r in rows:
        r["ratio"] = r["new"] / r["old"] if r["old"] and r["new"] else None
    return rows


def interleaved(checkout: Path, rounds: int) -> dict:
    """``tools.bench.ab`` run alternately with the older checkout and with this one on PYTHONPATH
    (``rounds`` times each, old first), from a temporary folder; per figure the minimum over the
    rounds of each side, and now/before."""
    from .common import REPO

    sides = {"old": str(Path(checkout).resolve()), "new": str(REPO)}
    got: dict[str, list[dict]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="gsmpc-bench-ab-") as tmp:
        for r in range(rounds):
            for side, root in sides.items():
                out = Path(tmp) / f"{side}{r}.json"
                env = dict(os.environ, PYTHONPATH=root)  # gsmpc from that side; ab.py run as a file
                p = subprocess.run([sys.executable, str(Path(__file__).with_name("ab.py")), str(out)], cwd=tmp,
                                   env=env, capture_output=True, text=True)
                if p.returncode:
                    return {"error": p.stderr[-2000:]}
                got[side].append(json.loads(out.read_text()))
    rows = []
    for key in ("latency_us", "throughput_s"):
        for name in got["new"][0][key]:
            old = min(d[key][name] for d in got["old"])
            new = min(d[key][name] for d in got["new"])
            rows.append({"figure": f"{'Controller.step median [us]' if key == 'latency_us' else 'run_case pulse_xd20 D, logs off [s]'}"
                                   f", {name}", "old": old, "new": new, "ratio": new / old,
                         "old_runs": [d[key][name] for d in got["old"]], "new_runs": [d[key][name] for d in got["new"]]})
    return {"rounds": rounds, "rows": rows}
