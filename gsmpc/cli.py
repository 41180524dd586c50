"""The command line ``python -m gsmpc.sim``: options, validation before any work, the progress
display and the summary table (rich). Exit codes and signals: the commands' skeleton,
``gsmpc.command``."""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Sequence

from .command import EXIT_BAD_INPUT, EXIT_FAILED, StopOnSignals
from .control.base import CONTROLLERS
from .control.estimator import ESTIMATORS
from .control.governor import GOVERNOR_LEAD
from .control.qp import QP_SOLVERS
from .logs.files import WriteError
from .logs.sinks import SINKS
from .model.linearize import ModelKind
from .plant import PLANTS
from .settings import SettingsError, parse_value
from .study.loop import CaseResult, StopToken
from .study.scenarios import (CASES, MAX_DURATION, MIN_DURATION, SCENARIOS, Scenario, ScenarioFileError, UnknownScenario,
                              all_shipped, get_scenario, load_scenarios)

__all__ = ["main", "build_parser", "parse_options", "summary_table", "EXIT_BAD_INPUT", "EXIT_FAILED_CHECK"]

PROG = "gsmpc.sim"
#: --check: a case failed the study's criteria (the skeleton's EXIT_FAILED, like a file that could
#: not be written); kept under this name for scripts.
EXIT_FAILED_CHECK = EXIT_FAILED


#: Headings of the shipped scenario files in --list.
LIST_TITLES = {"paper.toml": ": the paper's six (--scenario all)",
               "beyond.toml": ": constant pushes and real sensors (docs/estimation.md)"}


class BadInput(Exception):
    pass


# -- the summary table --------------------------------------------------------------------------

def _num(v, digits):
    if v is None:
        return "-"
    return "nan" if (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _deg(r: CaseResult, key: str, digits: int) -> str:
    v = r.metrics.get(key)
    return _num(math.degrees(v) if v is not None else None, digits)


SUMMARY_COLUMNS = (
    ("case", "", lambda r: r.case),
    ("pass", "", lambda r: "yes" if r.passed else ("stopped" if r.interrupted else
                                                   "DIVERGED" if r.metrics.get("diverged") is not None else "NO")),
    ("settle", "s", lambda r: _num(r.metrics.get("settle_time"), 2)),
    ("overshoot", "m", lambda r: _num(r.metrics.get("overshoot"), 3)),
    ("peak|θ|", "deg", lambda r: _deg(r, "peak_theta", 1)),
    ("peak|u|", "N", lambda r: _num(r.metrics.get("peak_u"), 1)),
    ("IAE x", "m·s", lambda r: _num(r.metrics.get("iae_x"), 2)),
    ("IAE θ", "rad·s", lambda r: _num(r.metrics.get("iae_theta"), 3)),
    ("final|x-xd|", "m", lambda r: _num(r.metrics.get("final_x_err"), 4)),
    ("final|θ|", "deg", lambda r: _deg(r, "final_theta", 3)),
    ("switches", "", lambda r: str(r.metrics.get("switches", ""))),
)


def summary_table(results: Sequence[CaseResult], title: str = ""):
    """A rich Table of the cases' figures."""
    from rich.table import Table
    from rich.text import Text

    table = Table(title=title or None, title_justify="left", header_style="bold")
    for name, unit, _ in SUMMARY_COLUMNS:
        table.add_column(Text(f"{name} [{unit}]" if unit else name), justify="right")
    for r in results:
        table.add_row(*(Text(f(r)) for _, _, f in SUMMARY_COLUMNS),
                      style=None if r.passed else "red")
    return table


class Terminal:
    """The runner's reporter: a rich progress bar on stderr (when it is a terminal), one line per
    finished case otherwise."""

    def __init__(self, n_units: int, enabled: bool):
        from rich.console import Console

        self.enabled = enabled
        self.err = Console(stderr=True, highlight=False, soft_wrap=True)
        self.n_units, self.n_done = n_units, 0
        self._progress = None
        self._task = None
        if enabled and self.err.is_terminal:
            from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

            self._progress = Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
                                      TimeElapsedColumn(), console=self.err, transient=True)
            self._progress.start()
            self._total = self._progress.add_task("cases", total=n_units)

    def case_started(self, scenario: str, case: str) -> None:
        if self._progress is not None:
            if self._task is not None:
                self._progress.remove_task(self._task)
            self._task = self._progress.add_task(f"{scenario} {case}", total=1.0)

    def case_progress(self, frac: float) -> None:
        if self._progress is not None and self._task is not None:
            self._progress.update(self._task, completed=frac)

    def case_done(self, res: CaseResult) -> None:
        self.n_done += 1
        if not self.enabled:
            return
        verdict = "stopped" if res.interrupted else ("pass" if res.passed else "FAIL: " + "; ".join(res.failures))
        line = f"[{self.n_done}/{self.n_units}] {res.scenario} {res.case} {verdict} ({res.wall_time:.1f} s)"
        if self._progress is not None:
            self._progress.update(self._total, advance=1)
            self._progress.console.print(line, markup=False)
        else:
            self.err.print(line, markup=False)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


# -- options ------------------------------------------------------------------------------------

def build_parser(prog: str = "python -m gsmpc.sim") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=prog,
        description="Run the paper's scenarios (or your own): gain-scheduled MPC of a cart-inverted pendulum "
                    "on MuJoCo.",
    )
    ap.add_argument("--scenario", help=f"one of: {', '.join(SCENARIOS)}, or 'all' (the paper's six), or a "
                                       "scenario beyond the paper's (see --list); with --scenario-file: "
                                       "one of the file's, or all of them")
    ap.add_argument("--scenario-file", type=Path, metavar="FILE",
                    help="a TOML file of [[scenario]] tables (docs/scenarios.md)")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    ap.add_argument("--case", choices=list(CASES), help="run one case (default: the scenario's, A-D)")
    ap.add_argument("--out", type=Path, default=Path("runs"), help="output directory (default: runs/)")
    ap.add_argument("--plant", choices=list(PLANTS), default="mujoco",
                    help="simulated plant: " + "; ".join(f"{k}: {e.help}" for k, e in PLANTS.items())
                    + " (default: mujoco)")
    ap.add_argument("--controller", choices=list(CONTROLLERS), default=None,
                    help="; ".join(f"{k}: {e.help}" for k, e in CONTROLLERS.items())
                    + " (default: the scenario's [scenario.controller] kind, else gsmpc)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting over every scenario's, e.g. controller.horizon=40, controller.plan.force_reserve=5, "
                         "estimator.q_velocity=2e-3 (repeatable; the keys: docs/scenarios.md)")
    ap.add_argument("--policy", metavar="MODULE:CALLABLE",
                    help="with --controller policy: the callable u = f(X, x_d), X = [x, x_dot, theta, theta_dot] "
                         "(default gsmpc.control.policy:lqr_policy); = --set controller.policy=...")
    ap.add_argument("--model", choices=[k.value for k in ModelKind], default=None,
                    help="linear models: affine (drift f(X_o) kept, default), paper (A_i X + B_i U, eqs. 27/30) "
                         "or delta (A_i (X - X_o) + B_i U); = --set controller.model=...")
    ap.add_argument("--governor", default=None,
                    help=f"reference-governor lead in m, or 'none' for the plain step (default: {GOVERNOR_LEAD}); "
                         "= --set controller.governor=...")
    ap.add_argument("--estimator", choices=list(ESTIMATORS), default=None,
                    help="; ".join(f"{k}: {e.help}" for k, e in ESTIMATORS.items())
                    + " (default: the scenario's [scenario.estimator]; without one, none for the exact sensor, "
                      "as the paper ran it, else the controller's own filter)")
    ap.add_argument("--qp-solver", choices=list(QP_SOLVERS), default=None,
                    help="QP backend of every MPC: " + "; ".join(f"{k}: {e.help}" for k, e in QP_SOLVERS.items())
                    + " (default: osqp); = --set controller.solver=...")
    ap.add_argument("--seed", type=int, help="noise seed (default: the scenario's, 0)")
    ap.add_argument("--duration", type=float,
                    help=f"simulated seconds per case (default: the scenario's, 30; at most {MAX_DURATION:g})")
    for name, spec in SINKS.items():
        if spec.optional and spec.default:
            ap.add_argument(f"--no-{name}", action="store_true", help=f"do not write {spec.help}")
        elif spec.optional:
            ap.add_argument(f"--{name}", action="store_true", help=f"also write {spec.help}")
    ap.add_argument("--rerun-connect", metavar="URL",
                    help="also stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    ap.add_argument("--jobs", default="auto",
                    help="worker processes, or 'auto' (default): this process for a short run, else one per CPU "
                         "(gsmpc.study.runner.auto_jobs estimates the run's compute)")
    ap.add_argument("--timings", action="store_true",
                    help="also write wall-clock columns (solve_time) into the CSV and MCAP rows")
    ap.add_argument("--check", action="store_true", help="exit 1 if any case fails the study's criteria")
    ap.add_argument("--quiet", action="store_true", help="no progress display")
    return ap


def _check_out(out: Path) -> None:
    """The output folder can be created and written, before any work starts."""
    try:
        for part in out.resolve().parts:
            if len(part.encode()) > 255:
                raise BadInput(f"--out {out}: a path component is longer than 255 bytes")
        if len(str(out.resolve()).encode()) > 3800:
            raise BadInput(f"--out {out}: the path is too long")
        if out.exists() and not out.is_dir():
            raise BadInput(f"--out {out}: exists and is not a directory")
        parent = out.resolve().parent
        if not out.exists() and not parent.is_dir():
            raise BadInput(f"--out {out}: its parent folder {parent} does not exist (create it first)")
        if not os.access(out if out.exists() else parent, os.W_OK | os.X_OK):
            raise BadInput(f"--out {out}: {out if out.exists() else parent} is not writable")
        out.mkdir(exist_ok=True)
        test = out / f".gsmpc-write-test-{os.getpid()}"
        test.write_bytes(b"")
        test.unlink()
    except OSError as e:
        raise BadInput(f"--out {out}: cannot write there ({e.strerror or e})") from None


def _check_url(url: str) -> str:
    from .logs.rerun_url import RerunURLError, parse_rerun_url

    try:
        return parse_rerun_url(url).url
    except RerunURLError as e:
        raise BadInput(f"--rerun-connect {url!r}: {e}") from None


def parse_options(argv: Sequence[str] | None = None, prog: str = "python -m gsmpc.sim"):
    """(scenarios, RunOptions, list_only, check, quiet, notes). Exits 2 on bad input, the message
    under ``prog``'s name (another command that validates its options here: gsmpc.play)."""
    from .study.runner import RunOptions, controller_config, estimator_settings

    ap = build_parser(prog)
    a = ap.parse_args(argv)
    notes: list[str] = []
    try:
        pool: dict[str, Scenario] = all_shipped()
        if a.scenario_file is not None:
            pool = load_scenarios(a.scenario_file)
        if a.list:
            return (list(pool.values()), None, True, False, a.quiet, notes)
        if a.scenario_file is None and a.scenario == "all":  # 'all' is the paper's six
            pool = dict(SCENARIOS)
        if not a.scenario:
            if a.scenario_file is not None:
                a.scenario = "all"
            else:
                raise BadInput(f"--scenario is required; valid scenarios: {', '.join(SCENARIOS)}, all "
                               "(or use --list)")
        scenarios = list(pool.values()) if a.scenario == "all" else [get_scenario(a.scenario, pool)]
        if a.seed is not None and not 0 <= a.seed < 2**63:
            raise BadInput(f"--seed must be an integer in 0 .. 2**63-1, got {a.seed}")
        if a.rerun_connect and a.no_rerun:
            raise BadInput("--rerun-connect streams the Rerun log, which --no-rerun switches off: give one of them")
        url = _check_url(a.rerun_connect) if a.rerun_connect else None
        cpus = os.cpu_count() or 1
        if a.jobs == "auto":
            jobs = None
        else:
            try:
                jobs = int(a.jobs)
            except ValueError:
                raise BadInput(f"--jobs must be a positive integer or 'auto', got {a.jobs!r}") from None
            if jobs < 1:
                raise BadInput(f"--jobs must be >= 1, got {jobs}")
            if jobs > cpus:
                notes.append(f"--jobs {jobs} is more than the {cpus} CPUs here: using {cpus}")
                jobs = cpus
        settings: list[tuple[str, object]] = []
        for name, key in (("controller", "kind"), ("policy", "policy"), ("model", "model"), ("qp_solver", "solver")):
            if getattr(a, name) is not None:
                settings.append((f"controller.{key}", getattr(a, name)))
        if a.governor is not None:
            if a.governor.lower() == "none":
                governor = None
            else:
                try:
                    governor = float(a.governor)
                except ValueError:
                    governor = math.nan
                if not (math.isfinite(governor) and governor > 0):
                    raise BadInput(f"--governor must be a lead in metres (> 0) or 'none', got {a.governor!r}")
            settings.append(("controller.governor", governor))
        for item in a.set:
            key, eq, text = item.partition("=")
            if not eq or not key.strip():
                raise BadInput(f"--set {item!r}: give KEY=VALUE, e.g. controller.horizon=40")
            try:
                settings.append((key.strip(), parse_value(text)))
            except SettingsError as e:
                raise BadInput(f"--set {item!r}: {e}") from None
        try:
            base = RunOptions(set=tuple(settings))
            configs = {sc.name: controller_config(sc, base) for sc in scenarios}
            for sc in scenarios:
                estimator_settings(sc, base)
        except SettingsError as e:
            raise BadInput(str(e)) from None
        for c in configs.values():
            if c.kind == "policy":
                from .control.policy import check_policy

                check_policy(c.settings.policy)  # importable, callable, a finite force on the upright state
        if any(c.mpc.solver == "daqp" for c in configs.values()):
            try:
                import daqp  # noqa: F401
            except ImportError:
                raise BadInput("--qp-solver daqp needs the daqp package: pip install 'gsmpc[daqp]'") from None
        Ts = max(c.mpc.Ts for c in configs.values())  # the longest period of the run
        if a.duration is not None:
            d = a.duration
            shortest = max(MIN_DURATION, 2 * Ts)
            if not math.isfinite(d) or d < shortest - 1e-12:
                raise BadInput(f"--duration must be at least {shortest:g} s (two control periods of {Ts:g} s, and "
                               f"MIN_DURATION), got {d}")
            if d > MAX_DURATION:
                raise BadInput(f"--duration must be at most {MAX_DURATION:g} s, got {d}")
            whole = round(d / Ts) * Ts
            if abs(whole - d) > 1e-9:
                notes.append(f"--duration {d:g} s is not a whole number of control periods ({Ts:g} s): "
                             f"running {whole:g} s")
        for sc in scenarios:
            if a.case and a.case not in sc.cases:
                raise BadInput(f"--case {a.case}: scenario {sc.name!r} has cases {', '.join(sc.cases)}")
            try:
                sc.sensor.delay_steps(configs[sc.name].mpc.Ts)
            except ValueError as e:
                raise BadInput(f"scenario {sc.name!r}: {e}") from None
            if a.estimator == "none" and not sc.sensor.full:
                raise BadInput(f"--estimator none: scenario {sc.name!r} measures only {list(sc.sensor.measure)}; "
                               "the controller needs the full state, so an estimator must run "
                               f"(one of: {', '.join(k for k in ESTIMATORS if k != 'none')})")
        _check_out(a.out)
    except (BadInput, ScenarioFileError, UnknownScenario, ValueError) as e:
        ap.error(str(e))
    sinks = tuple(n for n, spec in SINKS.items()
                  if (spec.default and not getattr(a, f"no_{n.replace('-', '_')}", False))
                  or (not spec.default and spec.optional and getattr(a, n.replace("-", "_"), False)))
    if "video" in sinks:
        from .logs.video import VideoError, check_video

        try:
            check_video()
        except VideoError as e:
            ap.error(f"--video: {e}")
    opts = RunOptions(out=a.out, plant=a.plant, seed=a.seed, duration=a.duration,
                      cases=(a.case,) if a.case else None, sinks=sinks, rerun_connect=url, jobs=jobs,
                      timings=a.timings, estimator=a.estimator, set=tuple(settings))
    return scenarios, opts, False, a.check, a.quiet, notes


def main(argv: Sequence[str] | None = None) -> int:
    from rich.console import Console

    scenarios, opts, list_only, check, quiet, notes = parse_options(argv)
    out = Console(highlight=False, width=None if sys.stdout.isatty() else 160)
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    if list_only:
        groups: dict[str, list[Scenario]] = {}
        for s in scenarios:
            groups.setdefault(s.source or "paper.toml", []).append(s)
        for n, (source, items) in enumerate(groups.items()):
            if len(groups) > 1 or source != "paper.toml":
                print(f"{chr(10) if n else ''}# {source}{LIST_TITLES.get(source, '')}")
            width = max(12, *(len(s.name) for s in items))
            for s in items:
                print(f"{s.name:{width}s} {s.description}")
        return 0
    for n in notes:
        err.print(f"note: {n}", markup=False)
    from .study.pool import end_helpers
    from .study.runner import controller_config, run_study

    n_units = sum(len(opts.cases or sc.cases) for sc in scenarios)
    stop = StopToken()
    term = Terminal(n_units, enabled=not quiet)
    t0 = time.perf_counter()
    with StopOnSignals(stop, PROG, "stopping at the next control step and writing every file...",
                       say=lambda text: err.print(text, markup=False)) as sig:
        try:
            study = run_study(scenarios, opts, stop, term)
        except WriteError as e:
            term.close()
            err.print(f"error: {e}", markup=False)
            return EXIT_FAILED_CHECK
        finally:
            term.close()
            end_helpers()  # the fork server: no process of the run outlives the command
    for sc in scenarios:
        rows = [r for r in study.results if r.scenario == sc.name]
        if rows:
            out.print()
            kind = controller_config(sc, opts).kind
            out.print(summary_table(rows, f"{sc.name}: {sc.description}  [{kind}, {opts.plant}]"))
            out.print(f"-> {Path(opts.out) / sc.name}/", markup=False, highlight=False)
    n_pass = sum(r.passed for r in study.results)
    wall = time.perf_counter() - t0
    out.print(f"\n{n_pass}/{len(study.results)} cases pass the study's criteria; wall time {wall:.1f} s "
              f"with {study.jobs} job(s)", markup=False)
    if sig.signum is not None:
        err.print(f"interrupted ({signal.Signals(sig.signum).name}): the finished cases and the cases in "
                  "progress were written", markup=False)
    return sig.code(EXIT_FAILED_CHECK if check and n_pass < len(study.results) else 0, stopped=study.interrupted)
