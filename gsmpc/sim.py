"""The study: closed-loop runs of the paper's scenarios, and the command line `python -m gsmpc.sim`."""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from .controller import CONTROLLERS, GOVERNOR_LEAD, Controller, ControllerConfig
from .disturbances import Disturbance
from .linearize import ModelKind
from .metrics import CRITERIA, case_metrics, check_case
from .plant import PLANTS, Plant, constant_runs, make_plant
from .records import CSV_COLUMNS, FIELDS, CaseInfo, Recorder
from .scenarios import CASES, SCENARIOS, Scenario, UnknownScenario, get_scenario

__all__ = ["Trace", "closed_loop", "CaseResult", "run_case", "run_scenario", "main"]


class Trace:
    """Per-control-step records of one run, preallocated; ``n`` rows are filled so far."""

    _dtypes = {"number": float, "integer": np.int64, "boolean": bool, "string": object}

    def __init__(self, capacity: int):
        self.n = 0
        self.cols = {f.name: np.zeros(capacity, dtype=self._dtypes[f.kind]) for f in FIELDS}

    def append(self, row: dict) -> None:
        k = self.n
        for name, value in row.items():
            self.cols[name][k] = value
        self.n = k + 1

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: col[: self.n] for name, col in self.cols.items()}


def hold_steps(Ts: float, dt: float) -> int:
    n = round(Ts / dt)
    if n < 1 or abs(n * dt - Ts) > 1e-9 * Ts:
        raise ValueError(f"the control period Ts = {Ts} s must be a whole number of physics steps dt = {dt} s")
    return n


def closed_loop(plant: Plant, controller: Controller, x_d: float, f_m: Disturbance, f_M: Disturbance,
                duration: float, trace: Trace, on_row: Callable[[dict], None] | None = None,
                on_event: Callable[[float, str], None] | None = None, stop_on_fall: bool = False,
                X0=(0.0, 0.0, 0.0, 0.0)) -> Trace:
    """The paper's Figure 6, from X0 (the paper's is 0): at each control step measure the state,
    schedule and solve, then hold u over Ts on the physics step, applying the disturbances at
    every physics step."""
    dt = plant.dt
    n_hold = hold_steps(controller.Ts, dt)
    n_ctrl = round(duration / controller.Ts)
    t_phys = np.arange(n_ctrl * n_hold) * dt
    fm, fM = f_m(t_phys), f_M(t_phys)  # [N] at every physics step
    runs = constant_runs(fm, fM, n_hold)  # ... grouped per control period into constant runs
    events = sorted(f_m.events() + f_M.events())
    plant.reset(np.asarray(X0, dtype=float))
    controller.reset()
    active = None
    for k in range(n_ctrl):
        t, i0 = k * controller.Ts, k * n_hold
        X = plant.state  # measure
        d = controller.step(X, x_d)  # govern, schedule, solve
        plant.hold(d.u, runs[k])  # u held over Ts; f_m, f_M applied at every physics step

        row = {
            "t": t, "x": X[0], "x_dot": X[1], "theta": X[2], "theta_dot": X[3], "u": d.u,
            "f_m": fm[i0], "f_M": fM[i0], "x_ref": x_d, "controller": d.index, "theta_i": d.theta_i,
            "x_target": d.x_target, "qp_status": d.result.status, "solve_time": d.result.solve_time,
            "qp_iter": d.result.iterations, "fallback": d.result.fallback,
        }
        trace.append(row)
        if on_event is not None:
            while events and events[0][0] <= t + 1e-9:
                on_event(*events.pop(0))
            if d.index != active and active is not None:
                on_event(t, f"controller {active} -> {d.index} (theta_i = {math.degrees(d.theta_i):+.1f} deg, "
                            f"theta = {math.degrees(X[2]):+.2f} deg)")
        active = d.index
        if on_row is not None:
            on_row(row)
        if stop_on_fall and abs(X[2]) >= CRITERIA.fall_angle:
            break
    return trace


@dataclass
class CaseResult:
    scenario: str
    case: str
    trace: dict[str, np.ndarray]
    metrics: dict
    failures: list[str]
    wall_time: float
    interrupted: bool = False
    events: list = field(default_factory=list)  # (t, text) of the case's discrete events

    @property
    def passed(self) -> bool:
        return not self.failures and not self.interrupted


def _pulses(f_m: Disturbance, f_M: Disturbance) -> list[tuple[float, float]]:
    return sorted((d.t_start, d.t_end) for d in (f_m, f_M) if hasattr(d, "t_start"))


def package_versions() -> dict[str, str]:
    out = {}
    for pkg in ("gsmpc", "mujoco", "numpy", "scipy", "osqp", "mcap", "rerun-sdk"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def write_csv(path: Path, trace: dict[str, np.ndarray]) -> None:
    """The CSV contract: one row per control step, columns CSV_COLUMNS. Written atomically."""
    tmp = path.with_name(path.name + ".part")
    cols = [trace[c] for c in CSV_COLUMNS]
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for k in range(len(cols[0])):
            w.writerow([_fmt(c[k]) for c in cols])
    tmp.replace(path)


def _fmt(v):
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v


def run_case(scenario: Scenario, case: str, plant: Plant, controller: Controller, duration: float,
             seed: int | None = None, recorders: Sequence[Recorder] = (), info: CaseInfo | None = None,
             progress: Callable[[float], None] | None = None, stop_on_fall: bool = False) -> CaseResult:
    """One case of one scenario. Recorders see every row; on an exception (Ctrl-C included) they are
    told the case was interrupted and the rows so far are returned on the exception as
    ``exc.partial_result`` before it propagates."""
    f_m, f_M = scenario.disturbances(case, seed, duration)
    trace = Trace(round(duration / controller.Ts) + 1)
    n_total = max(1, round(duration / controller.Ts))

    def on_row(row):
        for r in recorders:
            r.record(row)
        if progress is not None and trace.n % 25 == 0:
            progress(trace.n / n_total)

    def on_event(t, text):
        for r in recorders:
            r.event(t, text)

    if info is not None:
        for r in recorders:
            r.begin_case(info)
    t0 = time.perf_counter()
    try:
        closed_loop(plant, controller, scenario.x_d, f_m, f_M, duration, trace, on_row, on_event, stop_on_fall)
    except BaseException as exc:
        arrays = trace.arrays()
        metrics = case_metrics(arrays, scenario.x_d, _pulses(f_m, f_M)) if trace.n > 1 else {}
        for r in recorders:
            r.end_case(metrics, interrupted=True)
        exc.partial_result = CaseResult(scenario.name, case, arrays, metrics, ["interrupted"],
                                        time.perf_counter() - t0, interrupted=True)
        raise
    wall = time.perf_counter() - t0
    arrays = trace.arrays()
    metrics = case_metrics(arrays, scenario.x_d, _pulses(f_m, f_M))
    failures = check_case(metrics, scenario.family, case, scenario.x_d)
    for r in recorders:
        r.end_case(metrics)
    return CaseResult(scenario.name, case, arrays, metrics, failures, wall)


def case_info(scenario: Scenario, case: str, plant: str, config: ControllerConfig, seed: int | None,
              duration: float) -> CaseInfo:
    from .linearize import OPERATING_ANGLES
    from .params import PARAMS

    angles = tuple(float(a) for a in OPERATING_ANGLES) if config.kind == "gsmpc" else (0.0,)
    return CaseInfo(scenario.name, case, plant, config.kind, scenario.seed if seed is None else seed,
                    scenario.x_d, duration, config.mpc.Ts, angles, PARAMS.l,
                    _flatten(config.as_dict()), package_versions())


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# -- reporting ------------------------------------------------------------------------------------

SUMMARY_COLUMNS = (
    ("case", "", lambda r: r.case),
    ("pass", "", lambda r: "yes" if r.passed else "NO"),
    ("settle", "s", lambda r: _num(r.metrics.get("settle_time"), 2)),
    ("overshoot", "m", lambda r: _num(r.metrics.get("overshoot"), 3)),
    ("peak|θ|", "deg", lambda r: _num(math.degrees(r.metrics["peak_theta"]) if r.metrics else None, 1)),
    ("peak|u|", "N", lambda r: _num(r.metrics.get("peak_u"), 1)),
    ("IAE x", "m·s", lambda r: _num(r.metrics.get("iae_x"), 2)),
    ("IAE θ", "rad·s", lambda r: _num(r.metrics.get("iae_theta"), 3)),
    ("final|x-xd|", "m", lambda r: _num(r.metrics.get("final_x_err"), 4)),
    ("final|θ|", "deg", lambda r: _num(math.degrees(r.metrics["final_theta"]) if r.metrics else None, 3)),
    ("switches", "", lambda r: str(r.metrics.get("switches", ""))),
)


def _num(v, digits):
    if v is None:
        return "-"
    return "nan" if (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def summary_table(results: Iterable[CaseResult]) -> str:
    head = [f"{n} [{u}]" if u else n for n, u, _ in SUMMARY_COLUMNS]
    rows = [[f(r) for _, _, f in SUMMARY_COLUMNS] for r in results]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)] if rows else [len(h) for h in head]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(head)] + [line(r) for r in rows])


def _jsonable(v):
    if isinstance(v, float) and math.isnan(v):
        return None
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return _jsonable(v.item())
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    return v


def write_metrics(path: Path, scenario: Scenario, config: ControllerConfig, plant: str, seed, duration,
                  results: list[CaseResult], interrupted: bool) -> None:
    doc = {
        "scenario": scenario.name,
        "description": scenario.description,
        "plant": plant,
        "controller": config.as_dict(),
        "seed": scenario.seed if seed is None else seed,
        "duration": duration,
        "interrupted": interrupted,
        "versions": package_versions(),
        "cases": {
            r.case: {"passed": r.passed, "failures": r.failures, "wall_time": r.wall_time, **r.metrics}
            for r in results
        },
    }
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(_jsonable(doc), indent=2, allow_nan=False) + "\n")
    tmp.replace(path)


class Progress:
    """One status line on stderr: scenario, case and a bar (redrawn in place on a terminal)."""

    def __init__(self, stream=sys.stderr, enabled: bool = True):
        self.stream, self.enabled = stream, enabled
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.label = ""
        self._last = -1

    def start(self, label: str) -> None:
        self.label, self._last = label, -1
        self(0.0)

    def __call__(self, frac: float) -> None:
        if not self.enabled:
            return
        pct = int(frac * 100)
        if self.tty:
            if pct != self._last:
                bar = "#" * (pct // 5) + "." * (20 - pct // 5)
                self.stream.write(f"\r{self.label} [{bar}] {pct:3d}%")
                self.stream.flush()
        elif pct // 25 != self._last // 25 if self._last >= 0 else True:
            self.stream.write(f"{self.label} {pct}%\n")
        self._last = pct

    def done(self, text: str) -> None:
        if self.enabled:
            self.stream.write(("\r" if self.tty else "") + f"{self.label} {text}".ljust(60) + "\n")
            self.stream.flush()


# -- a scenario and the CLI ---------------------------------------------------------------------

@dataclass
class RunOptions:
    out: Path = Path("runs")
    plant: str = "mujoco"
    config: ControllerConfig = field(default_factory=ControllerConfig)
    seed: int | None = None
    duration: float | None = None
    cases: tuple[str, ...] = tuple(CASES)
    mcap: bool = True
    rerun: bool = True
    rerun_connect: str | None = None
    figure: bool = True
    progress: bool = True
    jobs: int = 1
    rerun_ids: dict[str, str] = field(default_factory=dict)  # scenario -> Rerun recording id


class EventLog:
    """A recorder that keeps the events of a case (for the per-scenario Rerun recording)."""

    def __init__(self):
        self.events: list[tuple[float, str]] = []

    def begin_case(self, info):
        self.events = []

    def record(self, row):
        pass

    def event(self, t, text, level="info"):
        self.events.append((t, text))

    def end_case(self, metrics, interrupted=False):
        pass

    def close(self):
        pass


class Stopped(KeyboardInterrupt):
    """Raised inside a worker's loop when the parent asked the run to stop (Ctrl-C)."""


_STOP = None  # the stop flag: a threading.Event here, a multiprocessing.Event in worker processes


@contextlib.contextmanager
def _stop_on_sigint():
    """In this process, Ctrl-C sets the stop flag instead of raising wherever it lands: the loop
    then stops at a control-step boundary, so the CSV and every log hold the same rows."""
    import signal
    import threading

    global _STOP
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stop = threading.Event()
    previous, _STOP = _STOP, stop
    old = signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        _STOP = previous


def _worker_init(stop_event) -> None:
    import signal

    global _STOP
    _STOP = stop_event
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; workers stop via _STOP


_BUILT: dict = {}  # (plant name, ControllerConfig) -> (plant, controller), per process


def _plant_and_controller(plant: str, config: ControllerConfig):
    """Built once per process and reused: closed_loop resets both at the start of every case,
    and a worker runs many cases (building seven MPCs costs 15-150 ms)."""
    key = (plant, config)
    if key not in _BUILT:
        _BUILT[key] = (make_plant(plant), Controller(config))
    return _BUILT[key]


def run_unit(scenario: Scenario, case: str, opts: RunOptions, progress: Progress | None = None) -> CaseResult:
    """One case with its per-case outputs (CSV, MCAP, and the live Rerun stream if asked for).
    Never raises on Ctrl-C: returns what was done with ``interrupted`` set, after the MCAP and
    the CSV are written."""
    out_dir = Path(opts.out) / scenario.name
    out_dir.mkdir(parents=True, exist_ok=True)
    duration = opts.duration or scenario.duration
    events = EventLog()
    recorders: list = [events]
    if opts.mcap:
        from .mcap_log import McapRecorder

        recorders.append(McapRecorder(out_dir))
    if opts.rerun and opts.rerun_connect:  # live: this case streams as it runs; the file comes later
        from .rerun_log import RerunRecorder

        recorders.append(RerunRecorder(None, scenario.name, opts.rerun_connect,
                                       recording_id=opts.rerun_ids.get(scenario.name)))
    info = case_info(scenario, case, opts.plant, opts.config, opts.seed, duration)

    def tick(frac):
        if _STOP is not None and _STOP.is_set():
            raise Stopped()
        if progress is not None:
            progress(frac)

    try:
        plant, controller = _plant_and_controller(opts.plant, opts.config)
        res = run_case(scenario, case, plant, controller, duration, opts.seed, recorders, info, tick)
    except KeyboardInterrupt as exc:
        res = getattr(exc, "partial_result", None)
        if res is None:  # before the loop started: nothing to write
            raise
    finally:
        for r in recorders:
            try:
                r.close()
            except Exception as e:  # a log writer must not hide the run's own outcome
                print(f"warning: closing {type(r).__name__} failed: {e}", file=sys.stderr)
    res.events = events.events
    write_csv(out_dir / f"{case}.csv", res.trace)
    return res


def finish_scenario(scenario: Scenario, opts: RunOptions, results: list[CaseResult]) -> None:
    """The per-scenario outputs: metrics.json, the figure and the Rerun recording."""
    if not results:
        return
    out_dir = Path(opts.out) / scenario.name
    duration = opts.duration or scenario.duration
    interrupted = any(r.interrupted for r in results)
    write_metrics(out_dir / "metrics.json", scenario, opts.config, opts.plant, opts.seed, duration, results,
                  interrupted)
    if opts.figure:
        from .plotting import plot_scenario

        title = f"{scenario.name} — {opts.config.kind} on {opts.plant}\n{scenario.description}"
        plot_scenario({r.case: r.trace for r in results}, title, out_dir / f"{scenario.name}.png", scenario.x_d)
    if opts.rerun:
        from .rerun_log import RerunRecorder

        rec = RerunRecorder(out_dir / f"{scenario.name}.rrd", scenario.name,
                            recording_id=opts.rerun_ids.get(scenario.name))
        try:
            for r in results:
                replay(rec, r, case_info(scenario, r.case, opts.plant, opts.config, opts.seed, duration))
        finally:
            rec.close()


def replay(rec: Recorder, res: CaseResult, info: CaseInfo) -> None:
    """Feed a finished case to a recorder, rows and events in time order."""
    rec.begin_case(info)
    events = list(getattr(res, "events", []))
    tr = res.trace
    names = list(tr)
    for k in range(len(tr["t"])):
        while events and events[0][0] <= tr["t"][k] + 1e-9:
            rec.event(*events.pop(0))
        rec.record({n: tr[n][k].item() if hasattr(tr[n][k], "item") else tr[n][k] for n in names})
    for ev in events:
        rec.event(*ev)
    rec.end_case(res.metrics, interrupted=res.interrupted)


def run_study(scenarios: Sequence[Scenario], opts: RunOptions) -> list[CaseResult]:
    """Every requested case of every scenario, ``opts.jobs`` at a time in worker processes.
    On Ctrl-C the workers stop, and what was done (the cases in progress included) is written."""
    units = [(sc, c) for sc in scenarios for c in opts.cases]
    if opts.rerun:
        import uuid

        opts = RunOptions(**{**opts.__dict__, "rerun_ids": {sc.name: str(uuid.uuid4()) for sc in scenarios}})
        if opts.rerun_connect:
            from .rerun_log import probe_viewer

            reason = probe_viewer(opts.rerun_connect)
            if reason is not None:
                print(f"warning: not streaming to a Rerun viewer at {opts.rerun_connect}: {reason}; "
                      "writing the .rrd files only (start `rerun` first to watch live)", file=sys.stderr)
                opts = RunOptions(**{**opts.__dict__, "rerun_connect": None})
    done: dict[tuple[str, str], CaseResult] = {}
    progress = Progress(enabled=opts.progress)
    t0 = time.perf_counter()

    def report(res):
        done[(res.scenario, res.case)] = res
        if opts.progress:
            verdict = "interrupted" if res.interrupted else ("pass" if res.passed else "FAIL: " + "; ".join(res.failures))
            print(f"[{len(done)}/{len(units)}] {res.scenario} {res.case} {verdict} ({res.wall_time:.1f} s)",
                  file=sys.stderr)

    interrupted = False
    try:
        if opts.jobs <= 1 or len(units) <= 1:
            with _stop_on_sigint():
                for sc, c in units:
                    progress.start(f"{sc.name} {c}")
                    res = run_unit(sc, c, opts, progress)
                    progress.done("")
                    report(res)
                    if res.interrupted:
                        raise KeyboardInterrupt
        else:
            _run_parallel(units, opts, report)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for sc in scenarios:
            finish_scenario(sc, opts, [done[(sc.name, c)] for c in opts.cases if (sc.name, c) in done])
    results = [done[(sc.name, c)] for sc, c in units if (sc.name, c) in done]
    if interrupted:
        raise KeyboardInterrupt
    if opts.progress:
        print(f"{len(units)} cases in {time.perf_counter() - t0:.1f} s with {opts.jobs} job(s)", file=sys.stderr)
    return results


def _run_parallel(units, opts: RunOptions, report) -> None:
    import concurrent.futures as cf
    import multiprocessing as mp

    # Workers start from a fork server that has imported the study once (no inherited MuJoCo or
    # OSQP state, and no interpreter start-up per worker); spawn where there is no fork server.
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["gsmpc.controller", "gsmpc.plant", "gsmpc.metrics", "gsmpc.mcap_log"])
    else:  # pragma: no cover - not POSIX
        ctx = mp.get_context("spawn")
    # One BLAS thread per worker: the workers already fill the cores, and the BLAS pools of two
    # workers contending for them made building a controller 10x slower (tools/bench.py).
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    stop = ctx.Event()
    quiet = RunOptions(**{**opts.__dict__, "progress": False})
    with cf.ProcessPoolExecutor(max_workers=opts.jobs, mp_context=ctx, initializer=_worker_init,
                                initargs=(stop,)) as pool:
        futures = [pool.submit(run_unit, sc, c, quiet) for sc, c in units]
        try:
            for f in cf.as_completed(futures):
                report(f.result())
        except KeyboardInterrupt:
            stop.set()  # running workers finish their files and return partial results
            for f in futures:
                f.cancel()
            for f in futures:
                if not f.cancelled():
                    try:
                        report(f.result())
                    except Exception as e:  # pragma: no cover
                        print(f"warning: a worker failed while stopping: {e}", file=sys.stderr)
            raise


def run_scenario(scenario: Scenario, opts: RunOptions) -> list[CaseResult]:
    """All requested cases of one scenario, outputs in opts.out/NAME/."""
    return run_study([scenario], opts)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m gsmpc.sim",
        description="Run the paper's scenarios: gain-scheduled MPC of a cart-inverted pendulum on MuJoCo.",
    )
    ap.add_argument("--scenario", help=f"one of: {', '.join(SCENARIOS)}, or 'all'")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    ap.add_argument("--case", choices=list(CASES), help="run one case (default: A, B, C and D)")
    ap.add_argument("--out", type=Path, default=Path("runs"), help="output directory (default: runs/)")
    ap.add_argument("--plant", choices=list(PLANTS), default="mujoco", help="simulated plant (default: mujoco)")
    ap.add_argument("--controller", choices=list(CONTROLLERS), default="gsmpc",
                    help="gsmpc: the paper's seven scheduled MPCs; single: one MPC at theta = 0")
    ap.add_argument("--model", choices=[k.value for k in ModelKind], default=ModelKind.AFFINE.value,
                    help="linear models: affine (drift f(X_o) kept, default), paper (A_i X + B_i U, eqs. 27/30) "
                         "or delta (A_i (X - X_o) + B_i U)")
    ap.add_argument("--governor", default=str(GOVERNOR_LEAD),
                    help=f"reference-governor lead in m, or 'none' for the plain step (default: {GOVERNOR_LEAD})")
    ap.add_argument("--qp-solver", choices=["osqp", "daqp"], default="osqp",
                    help="QP backend of every MPC (default: osqp; daqp needs pip install 'gsmpc[daqp]')")
    ap.add_argument("--seed", type=int, help="noise seed (default: the scenario's, 0)")
    ap.add_argument("--duration", type=float, help="simulated seconds per case (default: 30)")
    ap.add_argument("--no-mcap", action="store_true", help="do not write the MCAP logs")
    ap.add_argument("--no-rerun", action="store_true", help="do not write the Rerun recording")
    ap.add_argument("--rerun-connect", metavar="URL",
                    help="also stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    ap.add_argument("--no-figure", action="store_true", help="do not draw the figure")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="cases run in parallel worker processes (default: the number of CPUs)")
    ap.add_argument("--quiet", action="store_true", help="no progress line")
    return ap


def parse_options(argv: Sequence[str] | None = None) -> tuple[list[Scenario], RunOptions, bool]:
    ap = build_parser()
    a = ap.parse_args(argv)
    if a.list:
        return [], RunOptions(), True
    if not a.scenario:
        ap.error(f"--scenario is required; valid scenarios: {', '.join(SCENARIOS)}, all (or use --list)")
    try:
        scenarios = list(SCENARIOS.values()) if a.scenario == "all" else [get_scenario(a.scenario)]
    except UnknownScenario as e:
        ap.error(str(e))
    if a.seed is not None and a.seed < 0:
        ap.error(f"--seed must be a non-negative integer, got {a.seed}")
    if a.rerun_connect and a.no_rerun:
        ap.error("--rerun-connect streams the Rerun log, which --no-rerun switches off: give one of them")
    if a.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {a.jobs}")
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0):
        ap.error(f"--duration must be > 0 seconds, got {a.duration}")
    if a.governor.lower() == "none":
        governor = None
    else:
        try:
            governor = float(a.governor)
        except ValueError:
            ap.error(f"--governor must be a lead in metres (> 0) or 'none', got {a.governor!r}")
        if not (math.isfinite(governor) and governor > 0):
            ap.error(f"--governor must be a lead in metres (> 0) or 'none', got {a.governor!r}")
    if a.qp_solver == "daqp":
        try:
            import daqp  # noqa: F401
        except ImportError:
            ap.error("--qp-solver daqp needs the daqp package: pip install 'gsmpc[daqp]'")
    from .mpc import MPCSettings

    config = ControllerConfig(kind=a.controller, model=a.model, governor=governor,
                              mpc=MPCSettings(solver=a.qp_solver))
    opts = RunOptions(out=a.out, plant=a.plant, config=config, seed=a.seed, duration=a.duration,
                      cases=(a.case,) if a.case else tuple(CASES), mcap=not a.no_mcap, rerun=not a.no_rerun,
                      rerun_connect=a.rerun_connect, figure=not a.no_figure, progress=not a.quiet,
                      jobs=a.jobs)
    return scenarios, opts, False


def main(argv: Sequence[str] | None = None) -> int:
    scenarios, opts, list_only = parse_options(argv)
    if list_only:
        for s in SCENARIOS.values():
            print(f"{s.name:12s} {s.description}")
        return 0
    t0 = time.perf_counter()
    try:
        results = run_study(scenarios, opts)
    except KeyboardInterrupt:
        print("\ninterrupted: the finished cases and the cases in progress were written", file=sys.stderr)
        return 130
    for sc in scenarios:
        print(f"\n{sc.name}: {sc.description}  [{opts.config.kind}, {opts.plant}]")
        print(summary_table([r for r in results if r.scenario == sc.name]))
        print(f"-> {Path(opts.out) / sc.name}/")
    n_pass = sum(r.passed for r in results)
    print(f"\n{n_pass}/{len(results)} cases pass the study's criteria; wall time {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
