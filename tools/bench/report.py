"""The goals (PASS/MISS, from the ratios of one run) and the text report."""

from __future__ import annotations

from .common import NOT_INSTALLED, TOL_U
from .latency import CONFIGS, MAIN
from .methods import DaqpModel, DaqpSolve, DoMpc, OsqpBare
from .planning import planning_goals, planning_report
from .sweeps import sweeps_goals, sweeps_report

__all__ = ["goals", "report", "fmt_table", "NO_WORSE_NOISE"]

#: "No worse than before" allows this much for the machine's noise: the figures of two benches
#: in one run on a shared 2-core machine move by a few per cent between repeats.
NO_WORSE_NOISE = 1.05


def fmt_table(head, rows) -> str:
    rows = [[str(c) for c in r] for r in rows]
    w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.rjust(x) if i else c.ljust(x) for i, (c, x) in enumerate(zip(cells, w)))  # noqa
    return "\n".join([line(head), line(["-" * x for x in w])] + [line(r) for r in rows])


def _f(v, d=1):
    return "-" if v is None else f"{v:.{d}f}"


def _med(doc, label, name):
    r = doc["methods"].get(label, {}).get(name)
    return r["median_us"] if isinstance(r, dict) and "median_us" in r else None


def goal_row(goal, value, limit, ok, detail="") -> dict:
    """One goal of the table: its value against its limit, PASS / MISS (n/a when not measured)."""
    return {"goal": goal, "value": value, "limit": limit,
            "status": "n/a" if ok is None else ("PASS" if ok else "MISS"), "detail": detail}


def goals(doc) -> list[dict]:
    g = []

    def add(goal, value, limit, ok, detail=""):
        g.append(goal_row(goal, value, limit, ok, detail))

    labels = [label for label, _ in CONFIGS if label in doc["methods"]]
    for label in labels:
        step, bare = _med(doc, label, "GSMPC step (osqp)"), _med(doc, label, OsqpBare.name)
        r = step / bare if step and bare else None
        add(f"OSQP step <= 1.5x bare OSQP solve [{label}]", r, 1.5, None if r is None else r <= 1.5,
            f"step {step:.1f} us, bare {bare:.1f} us" if r else "")
    for label in labels:
        dstep = _med(doc, label, "GSMPC step (daqp)")
        floors = [(n, _med(doc, label, n)) for n in (DaqpModel.name, DaqpSolve.name)]
        floors = [(n, v) for n, v in floors if v]
        if dstep and floors:
            n, v = min(floors, key=lambda t: t[1])
            du = doc["methods"][label]["GSMPC step (daqp)"]["max_du"]
            r = dstep / v
            add(f"#14.3 DAQP step <= 1.5x DAQP floor, |du| <= 1e-4 [{label}]", r, 1.5, r <= 1.5 and du <= TOL_U,
                f"step {dstep:.1f} us, floor ({n}) {v:.1f} us, max|du| {du:.1e} N")
        else:
            add(f"#14.3 DAQP step <= 1.5x DAQP floor [{label}]", None, 1.5, None, NOT_INSTALLED)
    for label in labels:
        dstep, dfloor = _med(doc, label, "GSMPC step with d (daqp)"), _med(doc, label, "DAQP Model update+solve (with d)")
        if dstep and dfloor:
            du = doc["methods"][label]["GSMPC step with d (daqp)"]["max_du"]
            add(f"#22.1 DAQP step with d <= 1.5x DAQP floor with d, |du| <= 1e-4 [{label}]", dstep / dfloor, 1.5,
                dstep / dfloor <= 1.5 and du <= TOL_U, f"step {dstep:.1f} us, floor {dfloor:.1f} us, max|du| {du:.1e} N")
    step = _med(doc, MAIN, "GSMPC step (osqp)")
    cvx = [(n, _med(doc, MAIN, n)) for n in ("cvxpy + OSQP", "cvxpy + CLARABEL")]
    cvx = [(n, v) for n, v in cvx if v]
    if cvx and step:
        n, v = min(cvx, key=lambda t: t[1])
        add(f"p=40: >= 30x faster than cvxpy ({n})", v / step, 30, v / step >= 30, f"{n} {v:.0f} us vs step {step:.1f} us")
    dm = _med(doc, MAIN, DoMpc.name)
    if dm and step:
        add("p=40: >= 90x faster than do-mpc", dm / step, 90, dm / step >= 90, f"do-mpc {dm:.0f} us vs step {step:.1f} us")
    est = doc.get("estimators", {})
    for name, limit in (("kalman", 5.0), ("ekf (compiled)", 20.0)):
        r = est.get(name)
        if isinstance(r, dict) and r.get("n"):
            add(f"#22.1 {name.split()[0]} update + row <= {limit:g} us (median)", r["median_us"], limit,
                r["median_us"] <= limit, f"p90 {r['p90_us']:.1f} us over {r['n']} steps")
        elif isinstance(r, dict):
            add(f"#22.1 {name.split()[0]} update + row <= {limit:g} us (median)", None, limit, None, r.get("missing", ""))
    for solver in ("osqp", "daqp"):
        t = doc.get("throughput", {}).get(solver)
        if not isinstance(t, dict):
            continue
        ph = t["physics"]["hold_loop_s"]
        add(f"closed loop ({solver}) logs off <= 1.3x the same physics", t["ratio_logs_off"], 1.3,
            t["ratio_logs_off"] <= 1.3, f"{t['logs_off_s']:.3f} s vs {ph:.3f} s")
        if "mcap_us_per_row" in t:
            add(f"#14.2 MCAP <= 8 us per row ({solver} run)", t["mcap_us_per_row"], 8, t["mcap_us_per_row"] <= 8,
                "measured only here (the MCAP writer is another change's)")
            add(f"#14.2 Rerun <= 3 us per row ({solver} run)", t["rerun_us_per_row"], 3, t["rerun_us_per_row"] <= 3,
                "measured only here (the Rerun writer is another change's)")
    for solver, m in doc.get("main_command", {}).items():
        base = "physics + bare OSQP" if solver == "osqp" else "physics alone"
        add(f"#14.1 main command ({solver}), every output, <= 1.5x {base}", m["ratio_all_outputs"], 1.5,
            m["ratio_all_outputs"] <= 1.5, f"{min(m['all_outputs_s']):.2f} s vs {m['floor_s']:.2f} s")
        add(f"#14.1 main command ({solver}), --no-mcap --no-rerun --no-figure, <= 1.2x {base}", m["ratio_logs_off"],
            1.2, m["ratio_logs_off"] <= 1.2, f"{min(m['logs_off_s']):.2f} s vs {m['floor_s']:.2f} s")
    for solver, p in doc.get("paper", {}).items():
        base = "(physics + bare OSQP)/2" if solver == "osqp" else "physics on two cores"
        ok = p["returncode"] == 0
        add(f"#14.4 whole paper ({solver}, logs off) <= 1.3x {base}", p["ratio"], 1.3, ok and p["ratio"] <= 1.3,
            f"{min(p['wall_s']):.2f} s vs {p['floor_s']:.2f} s" + ("" if ok else " (run failed)"))
    g.extend(rti_goals(doc.get("rti")))
    g.extend(planning_goals(doc.get("planning"), goal_row))
    g.extend(sweeps_goals(doc.get("sweeps"), goal_row))
    for k, a in doc.get("jobs", {}).get("auto", {}).items():
        add(f"#14.1 --jobs auto picks the faster of 1 and 2 ({k})", a["auto_jobs"], a["faster"],
            a["auto_jobs"] == a["faster"], f"estimated work {a['work_cpu_s']:.2f} CPU s")
    for r in (doc.get("ab") or {}).get("rows", []):
        add(f"#8 no worse than before (interleaved): {r['figure']}", r["ratio"], NO_WORSE_NOISE,
            r["ratio"] <= NO_WORSE_NOISE, f"before {r['old']:.3f}, now {r['new']:.3f}")
    for r in [] if doc.get("ab") else doc.get("baseline_comparison", []):
        if r["ratio"] is not None:
            add(f"#8 no worse than before: {r['figure']}", r["ratio"], NO_WORSE_NOISE, r["ratio"] <= NO_WORSE_NOISE,
                f"before {r['old']:.3f}, now {r['new']:.3f}")
    return g


def rti_goals(r) -> list[dict]:
    """The RTI controller's goals (tools/bench/rti.py): its step median, the 24 cases, case A's settle."""
    from .rti import SETTLE_SCENARIOS, SETTLE_TOLERANCE, STEP_GOAL_US

    if not r:
        return []
    g = []

    def add(goal, value, limit, ok, detail=""):
        g.append(goal_row(goal, value, limit, ok, detail))

    goal = f"rti step median <= {STEP_GOAL_US:g} us at Ts = 20 ms (pulse_xd20 A replayed)"
    if "missing" in r:
        add(goal, None, STEP_GOAL_US, None, r["missing"])
        return g
    st = r["replay"]["step"]
    add(goal, st["median_us"], STEP_GOAL_US, st["median_us"] <= STEP_GOAL_US,
        f"p90 {st['p90_us']:.0f} us; in the MuJoCo loop {r['loop']['median_us']:.0f} us")
    c = r["cases"]
    if "missing" in c:
        add("rti passes the 24 cases (main command, exit code and metrics.json)", None, 24, None, c["missing"])
    else:
        add("rti passes the 24 cases (main command, exit code and metrics.json)", c["passed"], c["cases"],
            c["returncode"] == 0 and c["passed"] == c["cases"] == 24,
            f"rc {c['returncode']}" + (f", failed: {', '.join(c['failed'])}" if c["failed"] else ""))
    n = r["nmpc"]
    for name in SETTLE_SCENARIOS:
        goal = f"rti case A settle within {100 * SETTLE_TOLERANCE:g} % of nmpc's ({name})"
        if "missing" in n or "missing" in c:
            add(goal, None, SETTLE_TOLERANCE, None, n.get("missing") or c.get("missing"))
            continue
        a, b = c["settle_A"].get(name), n[name]["settle"]
        ok = a is not None and b is not None and abs(a - b) <= SETTLE_TOLERANCE * b
        add(goal, None if not ok and (a is None or b is None) else abs(a - b) / b, SETTLE_TOLERANCE, ok,
            f"rti {a} s, nmpc {b} s")
    return g


def rti_report(r) -> list[str]:
    if not r:
        return []
    out = ["9. The RTI controller (kind rti): pulse_xd20 case A on MuJoCo, Ts = 20 ms"]
    if "missing" in r:
        return out + [f"   skipped: {r['missing']}", ""]
    rp = r["replay"]
    out.append(fmt_table(["", "median [us]", "p90", "p99", "min", "n"],
                         [[k, _f(s.get("median_us")), _f(s.get("p90_us")), _f(s.get("p99_us")), _f(s.get("min_us")),
                           s.get("n", 0)] for k, s in (("step, in the MuJoCo loop", r["loop"]),
                                                       ("step, replayed", rp["step"]),
                                                       ("  of it: QP (condense + DAQP + prediction)", rp["qp"]),
                                                       ("  of it: DAQP solve (set-up included)", rp["daqp"]))]))
    out.append(f"   replayed {rp['passes']}x over {rp['steps']} steps (the first, cold step left out: "
               f"{r['first_step_ms']:.0f} ms in the loop, warm-up QPs and Numba's cache load); u as in the loop "
               f"to {rp['max_du_vs_loop']:.1e} N; Numba {'on' if r['numba'] else 'off'}")
    c, n = r["cases"], r["nmpc"]
    if "missing" not in c:
        out.append(f"   24 cases: {c['passed']}/{c['cases']} pass, exit code {c['returncode']}, {c['wall_s']:.0f} s; "
                   f"median of the cases' step medians {_f(c['loop_step_median_us'], 0)} us")
        if "missing" not in n:
            out.append("   case A settle [s], rti / nmpc: " + "; ".join(
                f"{k} {c['settle_A'].get(k)} / {v['settle']} (nmpc step {v['step_median_us'] / 1e3:.0f} ms)"
                for k, v in n.items()))
    out.append("")
    return out


def peers_report(pe) -> list[str]:
    if not pe:
        return []
    out = ["10. Peers: other MPC tools on the same state sequences (tools/bench/peers.py), per step [us]"]
    if "missing" in pe:
        return out + [f"   skipped: {pe['missing']}", ""]
    titles = {"a": "(a) lmpc's cart-pole: Ts = 0.01, N = 50, |u| <= 2, soft |theta| <= 0.3, Δu cost, DARE terminal",
              "b": "(b) this project's MPC: linearization at theta = 0, Ts = 0.02, p = 50, |u| <= 100 N"}
    for key, title in titles.items():
        r = pe.get(key)
        if not r:
            continue
        out.append(f"   {title} ({r.get('context', '')})")
        rows = []
        for name, v in r.items():
            if name == "context":
                continue
            if isinstance(v, dict):
                rows.append([name, _f(v.get("median_us")), _f(v.get("p90_us")), _f(v.get("min_us")),
                             f"{v['max_du']:.1e}", v["steps_over_tol"], "yes" if v["agrees"] else "NO",
                             v.get("note", "")])
            else:
                rows.append([name, "-", "-", "-", "-", "-", "-", v])
        out.append(fmt_table(["participant", "median", "p90", "min", "max|Δu0|", "steps > tol", "agrees", "note"], rows))
    out.append(f"   agrees: every first input within {100 * 1e-2:g} % of the input bound of the reference's")
    out.append("")
    return out


def report(doc) -> str:
    m = doc["machine"]
    out = [f"gsmpc benchmark  {m['date']}",
           f"machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), {m['platform']}, Python {m['python']}",
           f"load average: start {m['loadavg_start']}, end {m.get('loadavg_end')} (a shared machine: compare only "
           "ratios of this run); BLAS threads env: " + ", ".join(f"{k}={v}" for k, v in m["blas_threads_env"].items()),
           "versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()),
           f"mode: {'quick' if doc['plan']['quick'] else 'full'}; closed loops of {doc['plan']['duration']:g} s; "
           f"{doc['plan']['passes']} passes per cheap method", ""]
    if doc["latency"] or doc["methods"]:
        out.append("1. Controller.step latency on the MuJoCo closed loop [us] (square-wave reference, no governor)")
        rows = []
        for label, e in doc["latency"].items():
            o, dq = e["osqp"], e.get("daqp")
            rows.append([label, f"{e['Ts']:g}", e["steps"], f"{100 * e['bound_active_frac']:.1f}%", _f(o["median_us"]),
                         _f(o["p90_us"]), _f(o["p99_us"]), f"{e['iterations_median']:.0f}/{e['iterations_max']}",
                         _f(dq["median_us"]) if dq else "-", _f(dq["p90_us"]) if dq else "-", f"{e['peak_theta_deg']:.0f}"])
        out.append(fmt_table(["config", "Ts", "steps", "bound act", "OSQP med", "p90", "p99", "iter med/max", "DAQP med",
                              "p90", "peak|θ|°"], rows))
        out.append("")
        out.append("2. The same MPC problems replayed on the recorded states: median / p90 [us], first move vs the GSMPC")
        for label, res in doc["methods"].items():
            base = _med(doc, label, "GSMPC step (osqp)")
            rows = []
            for name, r in res.items():
                if not isinstance(r, dict):
                    rows.append([name, r, "", "", "", "", ""])
                    continue
                extra = (f"update {r['update_us_median']:.1f} us, inside OSQP {r['inside_osqp_us_median']:.1f} us, "
                         f"{r['iterations_median']:.0f} it") if "inside_osqp_us_median" in r else ""
                rows.append([name, _f(r["median_us"]), _f(r["p90_us"]), r["n"],
                             f"{r['median_us'] / base:.2f}x" if base else "-",
                             f"{r['max_du']:.1e}" + ("" if r["n_over_tol"] == 0 else f" ({r['n_over_tol']} > 1e-4)"), extra])
            out.append(f"  {label}")
            out.append(fmt_table(["method", "median", "p90", "n", "vs step", "max|Δu| [N]", "note"], rows))
            out.append("")
    for label, b in doc.get("breakdown", {}).items():
        out.append(f"  where the OSQP step's time goes, {label} (medians of each part) [us]: " +
                   ", ".join(f"{k} {v:.1f}" for k, v in b.items()))
    out.append("")
    est = doc.get("estimators")
    if est:
        out.append(f"2b. The estimators: update + row per control step [us], {est['steps']} steps of pulse_xd20 D "
                   f"replayed {est['passes']}x (Numba {'installed' if est['numba'] else 'not installed'})")
        rows = [[name, _f(r.get("median_us")), _f(r.get("p90_us")), _f(r.get("p99_us")), r.get("n", 0), r.get("missing", "")]
                for name, r in est.items() if isinstance(r, dict) and "n" in r]
        out.append(fmt_table(["filter", "median", "p90", "p99", "n", "note"], rows))
        fc = est.get("ekf first call")
        if fc:
            out.append(f"   the compiled EKF in a fresh process: import + build {fc['import_and_build_s']:.2f} s, first two "
                       f"steps {fc['first_steps_s']:.2f} s (Numba's disk cache; the first run after an install compiles)")
        out.append("")
    t_all = doc.get("throughput", {})
    if t_all:
        out.append("3. Throughput: pulse_xd20 case D, 30 s, shipped controller, against the same physics (Plant.hold "
                   "with the case's inputs and disturbances) and one mj_step(nstep=N)")
        rows = []
        for solver, t in t_all.items():
            ph = t["physics"]
            rows.append([solver, f"{t['logs_off_s']:.3f}", f"{t['rtf_logs_off']:.0f}",
                         f"{ph['hold_loop_s']:.3f} ({ph['hold_loop_us_per_step']:.2f} us/step)",
                         f"{ph['c_loop_s']:.3f}", f"{t['ratio_logs_off']:.2f} / {t['ratio_logs_off_c']:.2f}",
                         _f(t.get("csv_us_per_row")), _f(t.get("mcap_us_per_row")), _f(t.get("rerun_us_per_row"))])
        out.append(fmt_table(["backend", "logs off [s]", "RTF", "physics hold loop [s]", "C loop [s]", "off / hold / C",
                              "CSV us/row", "MCAP us/row", "Rerun us/row"], rows))
        out.append("   log cost per row: (case with CSV - bare case), (CSV + MCAP - CSV), the .rrd written from the "
                   "result; medians after a first run")
        out.append("")
    mc = doc.get("main_command", {})
    if mc:
        out.append("4. The main command, as a subprocess (start-up included), against its physics alone in one process")
        rows = [[s, ", ".join(f"{x:.2f}" for x in m["all_outputs_s"]), ", ".join(f"{x:.2f}" for x in m["logs_off_s"]),
                 ", ".join(f"{x:.2f}" for x in m["physics_alone_s"]), _f(m.get("bare_osqp_s"), 2),
                 f"{m['ratio_all_outputs']:.2f}", f"{m['ratio_logs_off']:.2f}", m.get("passed_on")]
                for s, m in mc.items()]
        out.append(fmt_table(["backend", "every output [s]", "no mcap/rerun/figure [s]", "physics alone [s]",
                              "bare OSQP [s]", "ratio all", "ratio off", "passed"], rows))
        out.append("   ratios: minimum of each over the interleaved repeats; command: " +
                   next(iter(mc.values()))["command"])
        out.append("")
    pp = doc.get("paper", {})
    if pp:
        out.append("5. The whole paper (--scenario all, logs off, --jobs auto) against its physics in two processes")
        rows = [[s, p["cases"], ", ".join(f"{x:.2f}" for x in p["wall_s"]),
                 ", ".join(f"{x:.2f}" for x in p["physics_two_procs_s"]), _f(p.get("bare_osqp_s"), 2),
                 f"{p['floor_s']:.2f}", f"{p['ratio']:.2f}", p["passed"], p["returncode"]] for s, p in pp.items()]
        out.append(fmt_table(["backend", "cases", "wall [s]", "physics 2 procs [s]", "bare OSQP [s]", "floor [s]",
                              "ratio", "passed", "rc"], rows))
        out.append("")
    sc = doc.get("scaling")
    if sc:
        out.append(f"6. Scaling: median GainSchedule.step [us], Ts = {sc['Ts']:g} s")
        for key, xlabel in (("horizon", "p"), ("bank", "models")):
            for solver, d in sc[key].items():
                out.append(f"   {solver:5s} vs {xlabel:6s}: " + ", ".join(f"{k}: {v:.1f}" for k, v in d["us"].items())
                           + f"   fitted exponent {d['exponent']:.2f}")
        out.append("")
    jb = doc.get("jobs")
    if jb:
        c = jb["cpu"]
        out.append("8. --jobs auto: compute per simulated second [ms CPU / s] and the cost model's constants")
        out.append(f"   physics {1e3 * c['physics']:.1f}; case osqp {1e3 * c['case_osqp']:.1f}, daqp "
                   f"{1e3 * c['case_daqp']:.1f}; + CSV {1e3 * c['case_daqp_csv']:.1f}; + MCAP {1e3 * c['case_daqp_csv_mcap']:.1f}")
        out.append(f"   per step: osqp {1e6 * c['osqp_step_s']:.0f} us, daqp {1e6 * c['daqp_step_s']:.0f} us; per row: CSV "
                   f"{1e6 * c['csv_row_s']:.0f} us, MCAP {1e6 * c['mcap_row_s']:.0f} us; a worker's start "
                   f"{c['worker_start_cpu_s']:.2f} CPU s;  model: {c['model']}")
        rows = [[k, ", ".join(f"{x:.2f}" for x in v)] for k, v in jb["walls_s"].items()]
        out.append(fmt_table(["main command", "wall [s]"], rows))
        out.append("   auto: " + "; ".join(f"{k}: work {a['work_cpu_s']:.2f} CPU s -> {a['auto_jobs']} job(s), faster "
                                           f"here: {a['faster']}" for k, a in jb["auto"].items()))
        out.append("")
    out += rti_report(doc.get("rti"))
    out += planning_report(doc.get("planning"))
    out += sweeps_report(doc.get("sweeps"))
    out += peers_report(doc.get("peers"))
    cmp_rows = doc.get("baseline_comparison")
    if cmp_rows:
        out.append("7. Against the older checkout's bench, run in this same run")
        out.append(fmt_table(["figure", "before", "now", "now/before"],
                             [[r["figure"], _f(r["old"], 3), _f(r["new"], 3), _f(r["ratio"], 2)] for r in cmp_rows]))
        out.append("")
    ab = doc.get("ab")
    if ab:
        out.append(f"7b. Before/after, interleaved in this run ({ab['rounds']} rounds each side, old first; minimum of "
                   "each side)")
        out.append(fmt_table(["figure", "before", "now", "now/before"],
                             [[r["figure"], _f(r["old"], 3), _f(r["new"], 3), _f(r["ratio"], 2)] for r in ab["rows"]]))
        out.append("")
    if doc.get("baseline_error"):
        out.append(f"7. The older checkout's bench failed: {doc['baseline_error'][-400:]}")
    out.append("Goals (ratios from this run)")
    out.append(fmt_table(["", "goal", "value", "limit", "detail"],
                         [[x["status"], x["goal"], _f(x["value"], 2), x["limit"], x["detail"]] for x in doc["goals"]]))
    if doc.get("profile"):
        out += ["", f"cProfile of Controller.step (OSQP), {MAIN}:", doc["profile"]]
    return "\n".join(out)
