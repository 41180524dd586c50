"""``python -m tools.bench`` (from the repository root): run the benchmark, print the report and the
goals, write the figures as JSON (and the scaling figure).

Usage::

    python -m tools.bench                       # full run, some minutes
    python -m tools.bench --quick               # smoke run: short loops, one repeat
    python -m tools.bench --only latency,main   # some sections: latency, methods, estimators, throughput, main, paper, scaling, jobs, rti, peers, planning
    python -m tools.bench --only rti            # the RTI controller's goals: its step, the 24 cases, case A beside the NMPC
    python -m tools.bench --only planning       # a cached plan's gains, a cold 40 m plan, the robust controller's step
    python -m tools.bench --only sweeps         # the loop with the default estimator, and a sweep's cost per run
    python -m tools.bench --only peers          # optional: other MPC tools side by side (pip install ".[peers]"; skipped without)
    python -m tools.bench --baseline ../old     # also run an older checkout's tools/bench.py, side by side
    python -m tools.bench --profile             # also cProfile the OSQP step at p = 40
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from gsmpc.logs import jsonable

from .common import loadavg, optional, stage
from ..machine import machine
from .report import goals, report

#: The sections; a full run runs every one but ``OPTIONAL`` (only by name: ``--only peers``).
SECTIONS = ("latency", "methods", "estimators", "throughput", "main", "paper", "scaling", "jobs", "rti", "peers",
            "planning", "sweeps")
#: Sections that need packages of no extra but their own (``peers``: lmpc, tinympc)
OPTIONAL = ("peers",)


@dataclass
class Plan:
    quick: bool
    duration: float  # closed-loop seconds for latency / replay
    passes: int
    expensive_passes: int
    warmup: int
    throughput_repeats: int
    logs_repeats: int
    end_to_end_repeats: int
    paper_duration: float | None
    heavy_all_p: bool  # cvxpy / do-mpc at every p (else only p = 40)
    scaling_duration: float
    ab_rounds: int  # before/after comparison: rounds of each side, interleaved


QUICK = Plan(True, 9.0, 2, 1, 10, 1, 1, 1, 2.0, False, 3.0, 1)
#: The full run: closed loops of 9 s (three square-wave half periods: the older bench's quick mode
#: uses the same, so that a --baseline comparison is like for like), more passes and repeats.
FULL = Plan(False, 9.0, 3, 1, 20, 2, 2, 2, None, False, 6.0, 2)


def run(plan: Plan, sections, profile: bool, baseline: Path | None, scaling_png: Path | None) -> dict:
    from . import endtoend, estimators, jobs, latency, methods, scaling, throughput
    from . import rti as rti_section

    doc = {"machine": machine(), "plan": asdict(plan), "sections": list(sections), "latency": {}, "methods": {},
           "breakdown": {}}
    recs = {}
    has_daqp = optional("daqp") is not None
    if "latency" in sections or "methods" in sections:
        for label, s in latency.CONFIGS:
            stage(f"closed loop {label}")
            rec = latency.closed_loop(s, plan.duration)
            recs[label] = rec
            rd = latency.closed_loop(s, plan.duration, solver="daqp") if has_daqp else None
            doc["latency"][label] = latency.latency_entry(rec, rd)
    if "methods" in sections:
        for label, _ in latency.CONFIGS:
            rec = recs[label]
            heavy = plan.heavy_all_p or label == latency.MAIN
            stage(f"methods {label} ({'all' if heavy else 'cheap'})")
            ms, missing = methods.method_list(rec, heavy)
            res = methods.replay(rec, ms, plan.passes, plan.expensive_passes, plan.warmup)
            res.update(missing)
            doc["methods"][label] = res
            if label in (latency.MAIN, latency.DEFAULT):
                doc["breakdown"][label] = methods.step_breakdown(rec, max(1, plan.passes // 2))
        if profile:
            doc["profile"] = methods.profile_step(recs[latency.MAIN], max(1, plan.passes // 2))
    if "estimators" in sections:
        stage("estimators: the filters' update + row on a recorded closed loop")
        doc["estimators"] = estimators.estimators(plan.passes, 10.0 if plan.quick else None)
    if "throughput" in sections:
        stage("throughput")
        floor = throughput.make_floor()
        floor.sample()  # warm-up, not kept
        floor.py.clear()
        floor.c.clear()
        doc["throughput"] = {}
        for solver in ("osqp", "daqp") if has_daqp else ("osqp",):
            doc["throughput"][solver] = throughput.throughput(solver, plan.throughput_repeats, plan.logs_repeats, floor)
        for t in doc["throughput"].values():
            throughput.throughput_ratios(t, floor)
    if baseline is not None:
        from .baseline import compare, interleaved, run_baseline

        stage("the older checkout's bench (--quick --skip-paper)")
        old = run_baseline(baseline, quick=True)  # the older bench in its quick mode: 9 s loops, as ours
        if "error" in old:
            doc["baseline_error"] = old["error"]
        else:
            doc["baseline"] = {"latency": old.get("latency"), "throughput": old.get("throughput"),
                               "machine": old.get("machine"), "bench_wall_s": old.get("bench_wall_s")}
            doc["baseline_comparison"] = compare(doc, old)
        stage(f"before/after interleaved: {plan.ab_rounds} rounds each side")
        ab = interleaved(baseline, plan.ab_rounds)
        if "error" in ab:
            doc["ab_error"] = ab["error"]
        else:
            doc["ab"] = ab
    if "main" in sections:
        doc["main_command"] = {}
        for solver in ("daqp", "osqp") if has_daqp else ("osqp",):
            stage(f"the main command ({solver}), {plan.end_to_end_repeats} interleaved repeats")
            doc["main_command"][solver] = endtoend.main_command(solver, plan.end_to_end_repeats)
    if "paper" in sections:
        doc["paper"] = {}
        for solver in ("daqp", "osqp") if has_daqp else ("osqp",):
            stage(f"the whole paper ({solver})")
            doc["paper"][solver] = endtoend.paper(solver, max(1, plan.end_to_end_repeats - 1), plan.paper_duration)
    if "scaling" in sections:
        stage("scaling with p and the bank")
        doc["scaling"] = scaling.scaling(plan.scaling_duration)
        if scaling_png is not None:
            scaling.draw(doc["scaling"], scaling_png)
            doc["scaling"]["figure"] = scaling_png.name
    if "jobs" in sections:
        stage("--jobs auto: CPU costs and the main command with --jobs 1 and 2")
        doc["jobs"] = {"cpu": jobs.cpu_costs(max(1, plan.end_to_end_repeats - 1)),
                       **jobs.jobs_evidence(max(1, plan.end_to_end_repeats - 1))}
    if "rti" in sections:
        stage("rti: the step on a recorded closed loop, the 24 cases, case A beside the NMPC")
        doc["rti"] = rti_section.rti(plan.quick, plan.passes)
    if "planning" in sections:
        from . import planning

        stage("planning: a cached plan's gains, a cold 40 m plan, the robust controller's step")
        doc["planning"] = planning.planning(plan.quick)
    if "sweeps" in sections:
        from . import sweeps

        stage("sweeps: the loop with the default estimator, a sweep's cost per run on a LocalCluster")
        doc["sweeps"] = sweeps.sweeps(plan.quick, plan.throughput_repeats)
    if "peers" in sections:
        from . import peers

        stage("peers: lmpc and tinympc beside the project's MPC steps")
        doc["peers"] = peers.peers(plan.quick, plan.passes)
    doc["machine"]["loadavg_end"] = loadavg()
    doc["goals"] = goals(doc)
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short smoke run")
    ap.add_argument("--only", help=f"comma-separated sections (default: all but {', '.join(OPTIONAL)}): "
                                   f"{', '.join(SECTIONS)}")
    ap.add_argument("--skip-paper", action="store_true", help="without the whole-paper runs")
    ap.add_argument("--baseline", type=Path, metavar="CHECKOUT",
                    help="an older checkout: run its tools/bench.py in this run and compare step and throughput")
    ap.add_argument("--profile", action="store_true", help="cProfile the OSQP step at p = 40 and print it")
    ap.add_argument("--out", type=Path, default=Path("docs") / "bench_results.json",
                    help="JSON of all figures (default: docs/bench_results.json)")
    ap.add_argument("--scaling-figure", type=Path, default=Path("docs") / "bench_scaling.png",
                    help="the scaling figure (default: docs/bench_scaling.png)")
    a = ap.parse_args(argv)
    sections = tuple(s for s in SECTIONS if s not in OPTIONAL) if not a.only else tuple(
        s.strip() for s in a.only.split(",") if s.strip())
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {', '.join(bad)}; valid: {', '.join(SECTIONS)}")
    if a.skip_paper:
        sections = tuple(s for s in sections if s != "paper")
    if a.baseline is not None and not (a.baseline / "tools" / "bench.py").is_file():
        ap.error(f"--baseline {a.baseline}: no tools/bench.py there")
    if optional("osqp") is None:
        print("osqp is not installed", file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    doc = run(QUICK if a.quick else FULL, sections, a.profile, a.baseline, a.scaling_figure)
    doc["bench_wall_s"] = time.perf_counter() - t0
    print(report(doc))
    print(f"\nbench wall time {doc['bench_wall_s']:.0f} s")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(jsonable(doc), indent=2) + "\n")
    print(f"-> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
