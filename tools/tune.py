"""Tuning study: run the 24 cases for each candidate controller configuration and record every run.

Usage (from the repository root)::

    python -m tools.tune --grid all --plant mujoco --jobs 2          # -> docs/tuning_results.csv
    python -m tools.tune --grid governor,terminal --out gov_terminal.csv
    python -m tools.tune --list                                      # the grids and their configs
    python -m tools.tune --tables docs/tuning_results.csv            # markdown tables from a CSV

Each candidate is a ``ControllerConfig`` (kind, model, MPCSettings, governor). For each one the
six scenarios x cases A-D are run with ``gsmpc.run_case`` (``stop_on_fall=True``, no sinks);
the CSV holds one row per (config, scenario, case) with every value of the config, the verdict
of ``gsmpc.study.metrics.check_case`` and the figures of ``case_metrics``. A configuration that
appears in several grids (the default appears in five) is run once; its ``grids`` column lists
them all. Work is spread over (config, scenario) pairs with the study's process pool
(``gsmpc.study.pool.run_pool``); Ctrl-C stops at a control step and writes the rows done.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from gsmpc import SCENARIOS, Controller, ControllerConfig, MPCSettings, StopToken, make_plant, run_case
from gsmpc.control import GOVERNOR_LEAD, Terminal
from gsmpc.model.linearize import ModelKind
from gsmpc.plant import PLANTS
from gsmpc.study.metrics import settle_deadline
from gsmpc.study.pool import run_pool, worker_stop
from gsmpc.study.scenarios import CASES

__all__ = ["Candidate", "GRIDS", "candidates", "describe", "run_pair", "run_candidates", "main"]

DEFAULT_OUT = Path("docs") / "tuning_results.csv"

#: Horizon-time window p * Ts of the ts_horizon grid [s], bounds included; Ts x p combinations
#: outside it are skipped (docs/tuning.md: 0.4 s drops the pole, 0.8 s just misses a deadline).
HORIZON_TIME_RANGE = (0.4, 2.5)  # [s]


@dataclass(frozen=True)
class Candidate:
    """One configuration of the sweep: the config, a short label, and the grids it belongs to."""

    label: str
    config: ControllerConfig
    grids: tuple[str, ...]


# -- the grids --------------------------------------------------------------------------------------

DEFAULT_MPC = MPCSettings()
DEFAULT_CONFIG = ControllerConfig()


def _cfg(governor: float | None = GOVERNOR_LEAD, kind: str = "gsmpc", model: str = "affine",
         **mpc) -> ControllerConfig:
    return ControllerConfig(kind=kind, model=model, mpc=DEFAULT_MPC.with_(**mpc), governor=governor)


def grid_ts_horizon() -> list[ControllerConfig]:
    lo, hi = HORIZON_TIME_RANGE
    out = []
    for Ts in (0.01, 0.02, 0.05):
        for p in (20, 30, 50, 80):
            if lo - 1e-9 <= p * Ts <= hi + 1e-9:
                out.append(_cfg(Ts=Ts, horizon=p))
    return out


def grid_weights() -> list[ControllerConfig]:
    return [_cfg(w_du=w_du, w_theta=w_theta, w_u=w_u)
            for w_du in (0.001, 0.01, 0.1) for w_theta in (1.0, 10.0) for w_u in (0.0, 1e-3)]


def grid_terminal() -> list[ControllerConfig]:
    return [_cfg(terminal=Terminal.NONE), _cfg(terminal=Terminal.DARE),
            _cfg(terminal=Terminal.SOFT, terminal_weight=100.0)]


def grid_governor() -> list[ControllerConfig]:
    return [_cfg(governor=g) for g in (1.0, 2.0, 3.0, 5.0, 10.0, None)]


def grid_matlab() -> list[ControllerConfig]:
    """MATLAB MPC Toolbox defaults: p = 10, control horizon 2, OV weight 1, MV 0, MV-rate 0.1."""
    return [_cfg(governor=g, Ts=Ts, horizon=10, control_horizon=2, w_x=1.0, w_theta=1.0, w_u=0.0, w_du=0.1)
            for Ts in (0.02, 0.05) for g in (GOVERNOR_LEAD, None)]


def grid_model_kind() -> list[ControllerConfig]:
    """kind x every ModelKind (affine, paper, delta) x governor {default lead, plain step}. At
    theta = 0 the model kinds coincide, so the single MPC's rows are the same for every model."""
    return [_cfg(governor=g, kind=kind, model=model.value)
            for kind in ("gsmpc", "single") for model in ModelKind for g in (GOVERNOR_LEAD, None)]


def grid_probes() -> list[ControllerConfig]:
    """Follow-ups to the six grids above, around where they put the edges: the governor lead
    between 2 m (too slow at x_d = 40) and 5 m (the pole falls), w_du between 0.001 (falls) and
    0.1 (too slow), horizons between and beyond the ts_horizon points that passed, and the DARE
    terminal with the longer horizons; then Ts = 0.01 s with p = 100 and p = 80 (faster to settle
    than the default) moved towards the edges found at the default Ts/p; and Ts = 0.01 / 0.05 s with
    w_du rescaled to keep the default's rate-to-state weighting."""
    return [
        *(_cfg(governor=g) for g in (2.5, 3.5, 4.0)),
        *(_cfg(w_du=w) for w in (0.003, 0.03)),
        *(_cfg(Ts=0.02, horizon=p) for p in (40, 65)),
        *(_cfg(Ts=0.01, horizon=p) for p in (100, 120)),
        _cfg(horizon=80, terminal=Terminal.DARE),
        _cfg(Ts=0.01, horizon=80, terminal=Terminal.DARE),
        # how close the best of the above sit to the edges found at the default Ts/p
        *(_cfg(Ts=0.01, horizon=100, governor=g) for g in (3.5, 4.0)),
        _cfg(Ts=0.01, horizon=100, w_du=0.003),
        *(_cfg(Ts=0.01, horizon=80, governor=g) for g in (2.5, 3.5)),
        _cfg(Ts=0.01, horizon=80, w_du=0.003),
        # Ts with the input-rate weight rescaled: sum_j (u_j - u_{j-1})^2 ~ Ts * int(du/dt)^2 dt while
        # sum_j |e_j|^2 ~ int|e|^2 dt / Ts, so the same w_du weighs the rate ~ Ts^2 relative to the
        # states; w_du = 0.01 * (0.02 / Ts)^2 keeps the default's balance at another Ts.
        *(_cfg(Ts=0.01, horizon=p, w_du=0.04) for p in (80, 100)),
        *(_cfg(Ts=0.05, horizon=p, w_du=0.0016) for p in (20, 30)),
    ]


GRIDS: dict[str, Callable[[], list[ControllerConfig]]] = {
    "ts_horizon": grid_ts_horizon,
    "weights": grid_weights,
    "terminal": grid_terminal,
    "governor": grid_governor,
    "matlab": grid_matlab,
    "model_kind": grid_model_kind,
    "probes": grid_probes,
}
GRID_NAMES = (*GRIDS, "all")


def describe(config: ControllerConfig) -> str:
    """A short label: what differs from the shipped default ControllerConfig ("default" if nothing)."""
    parts = []
    if config.kind != DEFAULT_CONFIG.kind:
        parts.append(f"kind={config.kind}")
    if config.model != DEFAULT_CONFIG.model:
        parts.append(f"model={config.model.value}")
    short = {"horizon": "p", "control_horizon": "m"}
    for f in fields(MPCSettings):
        if f.name in ("terminal", "terminal_weight"):
            continue
        v = getattr(config.mpc, f.name)
        if v != getattr(DEFAULT_MPC, f.name):
            parts.append(f"{short.get(f.name, f.name)}={_val(v)}")
    t, tw = config.mpc.terminal, config.mpc.terminal_weight
    if t is not DEFAULT_MPC.terminal or (t is Terminal.SOFT and tw != DEFAULT_MPC.terminal_weight):
        parts.append(f"terminal={t.value}" + (f"({_val(tw)})" if t is Terminal.SOFT else ""))
    if config.governor != DEFAULT_CONFIG.governor:
        parts.append(f"governor={_val(config.governor)}")
    if config.hysteresis != DEFAULT_CONFIG.hysteresis:
        parts.append(f"hysteresis={_val(config.hysteresis)}")
    return " ".join(parts) or "default"


def _val(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, float):
        return f"{v:g}"
    if hasattr(v, "value"):
        return str(v.value)
    return str(v)


def candidates(grid_names: Iterable[str]) -> list[Candidate]:
    """The configurations of the named grids, in grid order, each once (its grids listed)."""
    names = list(GRIDS) if "all" in grid_names else list(dict.fromkeys(grid_names))
    order: dict[ControllerConfig, list[str]] = {}
    for g in names:
        for cfg in GRIDS[g]():
            order.setdefault(cfg, [])
            if g not in order[cfg]:
                order[cfg].append(g)
    return [Candidate(describe(cfg), cfg, tuple(gs)) for cfg, gs in order.items()]


# -- running ----------------------------------------------------------------------------------------

def config_columns(config: ControllerConfig) -> dict:
    """Every value of the config, flat, as CSV cells."""
    d = config.as_dict()
    mpc = d.pop("mpc")
    out = {k: _val(v) if v is None else v for k, v in d.items()}
    out.update({k: ("none" if v is None else v) for k, v in mpc.items()})
    return out


CONFIG_COLUMNS = tuple(config_columns(DEFAULT_CONFIG))
RESULT_COLUMNS = (
    "plant", "scenario", "family", "x_d", "case", "passed", "fell", "failures", "duration",
    "settle_time", "overshoot", "peak_theta_deg", "peak_u", "iae_x", "iae_theta", "final_x_err",
    "final_theta_deg", "final_x_dot", "rms_x_last", "rms_theta_last_deg", "recovery_fm", "recovery_fM",
    "switches", "fallbacks", "median_solve_time", "p99_solve_time", "max_solve_time", "wall_time",
)
CSV_COLUMNS = ("config_id", "label", "grids", *CONFIG_COLUMNS, *RESULT_COLUMNS, "code_version")


def code_version() -> str:
    """The checkout's commit (+ "-dirty" with uncommitted changes), or the gsmpc version outside git."""
    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        from importlib import metadata
        return f"gsmpc {metadata.version('gsmpc')}"


def family(scenario) -> str:
    """The paper's two families: "gauss" (noise disturbances) or "pulse"."""
    return "gauss" if scenario.noisy else "pulse"


def _case_row(scenario, case: str, plant: str, res) -> dict:
    m = res.metrics
    on_m, on_M = CASES[case]
    pulse = family(scenario) == "pulse"
    rec = list(m["recovery"])  # pulses in time order: f_m (8-9 s) before f_M (15-16 s)
    rec_fm = rec.pop(0) if (pulse and on_m) else None
    rec_fM = rec.pop(0) if (pulse and on_M) else None
    solve = res.trace.get("solve_time")  # [s] per controller step, wall clock (a scheduled MPC's diagnostic)
    return {
        "plant": plant, "scenario": scenario.name, "family": family(scenario), "x_d": scenario.x_d, "case": case,
        "passed": res.passed, "fell": m["fell"], "failures": "; ".join(res.failures), "duration": m["duration"],
        "settle_time": m["settle_time"], "overshoot": m["overshoot"],
        "peak_theta_deg": math.degrees(m["peak_theta"]), "peak_u": m["peak_u"], "iae_x": m["iae_x"],
        "iae_theta": m["iae_theta"], "final_x_err": m["final_x_err"],
        "final_theta_deg": math.degrees(m["final_theta"]), "final_x_dot": m["final_x_dot"],
        "rms_x_last": m["rms_x_last"], "rms_theta_last_deg": math.degrees(m["rms_theta_last"]),
        "recovery_fm": rec_fm, "recovery_fM": rec_fM, "switches": m["switches"], "fallbacks": m["fallbacks"],
        "median_solve_time": m.get("step_time_median"),
        "p99_solve_time": None if solve is None else float(np.percentile(np.asarray(solve, dtype=float), 99)),
        "max_solve_time": m.get("step_time_max"), "wall_time": res.wall_time,
    }


def run_pair(config: ControllerConfig, scenario_name: str, plant: str, cases: Sequence[str] = tuple(CASES)
             ) -> list[dict]:
    """All cases of one scenario for one config (one worker's job): result rows, in case order.

    An exception (e.g. a setting the MPC rejects) does not stop the sweep: it becomes a failed
    row per case with the error in ``failures``."""
    scenario = SCENARIOS[scenario_name]
    rows = []
    try:
        controller = Controller(config)
        pl = make_plant(plant)
    except Exception as e:  # noqa: BLE001 - recorded, the sweep goes on
        return [_error_row(scenario, c, plant, e) for c in cases]
    stop = worker_stop()  # in a pool worker: the run's stop token
    for case in cases:
        if stop is not None and stop.is_set():
            break
        try:
            res = run_case(scenario, case, pl, controller, scenario.duration, stop=stop, stop_on_fall=True)
            if res.interrupted:
                break
            rows.append(_case_row(scenario, case, plant, res))
        except Exception as e:  # noqa: BLE001
            rows.append(_error_row(scenario, case, plant, e))
    return rows


def _error_row(scenario, case, plant, exc) -> dict:
    row = {k: None for k in RESULT_COLUMNS}
    row.update(plant=plant, scenario=scenario.name, family=family(scenario), x_d=scenario.x_d, case=case,
               passed=False, failures=f"error: {type(exc).__name__}: {exc}")
    return row


def _pair(i: int, config: ControllerConfig, scenario_name: str, plant: str) -> tuple[int, str, list[dict]]:
    """A pool unit: ``run_pair`` with its key."""
    return i, scenario_name, run_pair(config, scenario_name, plant)


def run_candidates(cands: Sequence[Candidate], plant: str, jobs: int, scenarios: Sequence[str] = tuple(SCENARIOS),
                   on_config_done: Callable[[int, Candidate, list[dict]], None] | None = None,
                   stop: StopToken | None = None) -> tuple[list[dict], bool]:
    """Run every (candidate, scenario) pair on ``jobs`` processes (the study's pool); returns the
    rows in candidate/scenario/case order and whether the run was stopped (``stop``: pairs not
    started are dropped, running ones end at a control step and their finished cases are kept).

    ``on_config_done(i, candidate, rows)`` is called as soon as all scenarios of candidate i are in."""
    stop = stop or StopToken()
    pairs = [(i, s) for i in range(len(cands)) for s in scenarios]
    version = code_version()
    done: dict[tuple[int, str], list[dict]] = {}
    left = {i: len(scenarios) for i in range(len(cands))}

    def collect(result) -> None:
        i, s, rows = result
        done[(i, s)] = [{"config_id": i, "label": cands[i].label, "grids": ";".join(cands[i].grids),
                         **config_columns(cands[i].config), **r, "code_version": version} for r in rows]
        left[i] -= 1
        if left[i] == 0 and on_config_done is not None and not stop.is_set():
            on_config_done(i, cands[i], [r for s2 in scenarios for r in done[(i, s2)]])

    if jobs == 1:
        for i, s in pairs:
            if stop.is_set():
                break
            collect(_pair(i, cands[i].config, s, plant))
    else:
        run_pool(_pair, [(i, cands[i].config, s, plant) for i, s in pairs], jobs, stop, collect)
    rows = [r for (i, s) in pairs if (i, s) in done for r in done[(i, s)]]
    return rows, stop.is_set()


# -- output -----------------------------------------------------------------------------------------

def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.7g}"  # 7 significant digits: ample for these figures
    return v


def write_rows(path: Path, rows: list[dict]) -> None:
    """The CSV (atomically): CSV_COLUMNS; empty cell = not applicable, nan = never (e.g. never settled)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: _cell(r.get(k)) for k in CSV_COLUMNS})
    tmp.replace(path)


def read_rows(path: Path) -> list[dict]:
    """The CSV back, numbers as floats, booleans as bools, empty cells as None."""
    def conv(k, v):
        if v == "":
            return None
        if v in ("true", "false"):
            return v == "true"
        if k in ("label", "grids", "failures", "scenario", "family", "case", "plant", "kind", "model", "terminal",
                 "solver", "code_version"):
            return v
        try:
            return float(v)
        except ValueError:
            return v
    with open(path, newline="") as fh:
        return [{k: conv(k, v) for k, v in r.items()} for r in csv.DictReader(fh)]


@dataclass
class ConfigSummary:
    """The figures the summary line and the report tables use, for one config's rows."""

    n_pass: int
    n_cases: int
    n_fell: int
    settle_A: dict[float, float]  # x_d -> worst case-A settle time over the two families [s]
    peak_theta: float  # [deg] over all cases
    peak_theta_A40: float  # [deg] case A, x_d = 40
    peak_u: float  # [N]
    worst_recovery: float  # [s] over the pulse cases
    worst_rms_theta: float  # [deg] gauss cases B-D
    median_solve: float  # [s] median over the cases of each case's median controller step (wall clock)
    wall: float  # [s] summed over the cases
    failures: list[str]

    @classmethod
    def of(cls, rows: list[dict]) -> "ConfigSummary":
        def num(v):
            return math.nan if v is None else float(v)

        def worst(vals):  # nan (never) beats every number
            vals = [num(v) for v in vals]
            if not vals:
                return math.nan
            return math.inf if any(math.isnan(v) for v in vals) else max(vals)

        settle = {}
        for xd in sorted({r["x_d"] for r in rows if r["x_d"] is not None}):
            settle[xd] = worst([r["settle_time"] for r in rows if r["case"] == "A" and r["x_d"] == xd])
        a40 = [num(r["peak_theta_deg"]) for r in rows if r["case"] == "A" and r["x_d"] == 40.0]
        recs = [r[k] for r in rows if r["family"] == "pulse"
                for k, on in zip(("recovery_fm", "recovery_fM"), CASES[r["case"]]) if on]
        fails = [f"{r['scenario']} {r['case']}: {r['failures']}" for r in rows if not r["passed"]]
        return cls(
            n_pass=sum(bool(r["passed"]) for r in rows), n_cases=len(rows),
            n_fell=sum(bool(r["fell"]) for r in rows), settle_A=settle,
            peak_theta=max((num(r["peak_theta_deg"]) for r in rows), default=math.nan),
            peak_theta_A40=max(a40, default=math.nan),
            peak_u=max((num(r["peak_u"]) for r in rows), default=math.nan),
            worst_recovery=worst(recs) if recs else math.nan,
            worst_rms_theta=max((num(r["rms_theta_last_deg"]) for r in rows
                                 if r["family"] == "gauss" and r["case"] != "A"), default=math.nan),
            median_solve=float(np.median([num(r["median_solve_time"]) for r in rows
                                          if r["median_solve_time"] is not None] or [math.nan])),
            wall=sum(num(r["wall_time"]) for r in rows if r["wall_time"] is not None), failures=fails)


def _t(v: float, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if math.isinf(v):
        return "never"
    return f"{v:.{digits}f}"


def summary_line(i: int, n: int, c: Candidate, s: ConfigSummary) -> str:
    st = " ".join(f"xd{xd:g} {_t(s.settle_A.get(xd))}" for xd in (1.0, 20.0, 40.0))
    return (f"[{i + 1:2d}/{n}] {c.label:<44s} {s.n_pass:2d}/{s.n_cases}  settle A {st} s  "
            f"peak θ {_t(s.peak_theta, 1)}°  fell {s.n_fell}  run time {s.wall:5.1f} s")


def markdown_tables(rows: list[dict], grid_names: Sequence[str] | None = None) -> str:
    """One markdown table per grid: config -> passed/24, case-A settle times, peaks, falls."""
    by_id: dict[int, list[dict]] = {}
    for r in rows:
        by_id.setdefault(int(r["config_id"]), []).append(r)
    grids = grid_names or [g for g in GRIDS if any(g in str(rs[0]["grids"]).split(";") for rs in by_id.values())]
    out = []
    head = ("| config | passed | settle A x_d=1 [s] | x_d=20 [s] | x_d=40 [s] | peak θ [deg] | peak θ A, x_d=40 [deg]"
            " | worst pulse recovery [s] | worst RMS θ, noise [deg] | fell | median step [ms] |")
    for g in grids:
        out += [f"### `{g}`", "", head, "|" + "---|" * (head.count("|") - 1)]
        for cid, rs in by_id.items():
            if g not in str(rs[0]["grids"]).split(";"):
                continue
            s = ConfigSummary.of(rs)
            out.append(f"| {rs[0]['label']} | {s.n_pass}/{s.n_cases} | {_t(s.settle_A.get(1.0))} | "
                       f"{_t(s.settle_A.get(20.0))} | {_t(s.settle_A.get(40.0))} | {_t(s.peak_theta, 1)} | "
                       f"{_t(s.peak_theta_A40, 1)} | {_t(s.worst_recovery)} | {_t(s.worst_rms_theta, 3)} | "
                       f"{s.n_fell} | {_t(s.median_solve * 1e3, 2)} |")
        out.append("")
    return "\n".join(out)


# -- CLI --------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m tools.tune", description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", default="all",
                    help=f"grid(s) to run, comma-separated: {', '.join(GRID_NAMES)} (default: all)")
    ap.add_argument("--plant", default="mujoco", help=f"simulated plant: {', '.join(PLANTS)} (default: mujoco)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (default: min(2, CPUs))")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"CSV to write (default: {DEFAULT_OUT})")
    ap.add_argument("--scenario", default="all",
                    help=f"scenario(s), comma-separated, or 'all' (default): {', '.join(SCENARIOS)}")
    ap.add_argument("--list", action="store_true", help="list the grids' configurations and exit")
    ap.add_argument("--tables", type=Path, metavar="CSV", help="print the markdown tables of a results CSV and exit")
    return ap


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    grids = _split(a.grid)
    bad = [g for g in grids if g not in GRID_NAMES]
    if not grids or bad:
        ap.error(f"unknown grid {', '.join(map(repr, bad)) or repr(a.grid)}; valid grids: {', '.join(GRID_NAMES)}")
    if a.plant not in PLANTS:
        ap.error(f"unknown plant {a.plant!r}; valid plants: {', '.join(PLANTS)}")
    if a.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {a.jobs}")
    scen = list(SCENARIOS) if a.scenario == "all" else _split(a.scenario)
    bad = [s for s in scen if s not in SCENARIOS]
    if not scen or bad:
        ap.error(f"unknown scenario {', '.join(map(repr, bad)) or repr(a.scenario)}; "
                 f"valid scenarios: {', '.join(SCENARIOS)}, all")
    if a.tables is not None:
        if not a.tables.is_file():
            ap.error(f"--tables: no such file {a.tables}")
        print(markdown_tables(read_rows(a.tables), None if "all" in grids else grids))
        return 0

    cands = candidates(grids)
    if a.list:
        for i, c in enumerate(cands):
            print(f"{i:2d}  {c.label:<44s} [{', '.join(c.grids)}]")
        return 0

    n = len(cands)
    deadlines = {SCENARIOS[s].x_d: settle_deadline(SCENARIOS[s]) for s in scen}
    print(f"{n} configurations x {len(scen)} scenarios x {len(CASES)} cases on {a.plant}, {a.jobs} worker(s), "
          f"code {code_version()}; "
          f"criteria: gsmpc.study.metrics.CRITERIA (case A settles by "
          + ", ".join(f"{t:g} s at x_d = {xd:g}" for xd, t in sorted(deadlines.items())) + ")", flush=True)
    t0 = time.perf_counter()

    def report(i, c, rows):
        print(summary_line(i, n, c, ConfigSummary.of(rows)), flush=True)

    stop = StopToken()
    old = signal.signal(signal.SIGINT, lambda signum, frame: stop.set("SIGINT"))
    try:
        rows, interrupted = run_candidates(cands, a.plant, a.jobs, scen, report, stop)
    finally:
        signal.signal(signal.SIGINT, old)
    if interrupted:
        write_rows(a.out, rows)
        print(f"\ninterrupted: {len(rows)} rows written to {a.out}", file=sys.stderr)
        return 130
    write_rows(a.out, rows)
    n_full = sum(ConfigSummary.of([r for r in rows if r["config_id"] == i]).n_pass == len(scen) * len(CASES)
                 for i in range(n))
    print(f"\n{n_full}/{n} configurations pass all {len(scen) * len(CASES)} cases; {len(rows)} rows -> {a.out}; "
          f"wall time {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
