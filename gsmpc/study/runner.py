"""The runner: every requested case of every scenario, with its sinks, in this process or a pool.

Each scenario's files are written into a hidden staging folder and swapped in as a whole when the
scenario is done (``gsmpc.logs.files.swap_in``): ``OUT/NAME/`` always holds one run's files. A
stop (a signal, through the ``StopToken`` the caller passes) ends the cases at a control-step
boundary; their files are completed, and the per-scenario files written, before it returns.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import sys
import time
import uuid
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol, Sequence

from ..control.base import Controller, ControllerConfig, controller_class
from ..control.estimator import Estimator, EstimatorSettings
from ..logs.files import WriteError, flatten, remove_stage, stage_dir, swap_in
from ..logs.records import CaseInfo
from ..logs.sinks import CASE, SCENARIO, SINKS, SinkContext, make_sink
from ..settings import SettingsError, apply
from .loop import CaseResult, StopToken, control_steps, loop_fields, run_case
from .pool import background_worker, run_pool, worker_stop
from .scenarios import Scenario
from .workshop import WORKSHOP, Workshop

__all__ = ["RunOptions", "ScenarioRun", "StudyResult", "Reporter", "run_study", "run_unit", "case_info", "estimator_name",
           "controller_config", "estimator_settings", "SET_PREFIXES",
           "package_versions", "auto_jobs", "work_estimate", "AUTO_JOBS_SECONDS", "default_sinks", "BACKGROUND_SINKS"]

#: --jobs auto: the estimated compute [CPU s] of a run below which it runs in this process. A pool
#: costs one worker start before the first case (the fork server imports the study and a worker
#: builds its controller: 1.0 CPU s measured on the 2-core machine, python -m tools.bench), and
#: two workers save half the work, so a second process pays off above twice that.
AUTO_JOBS_SECONDS = 2.0  # [CPU s]

#: The compute of a simulated second [CPU s per s], by part, measured with
#: ``python -m tools.bench`` (section "jobs", process CPU time of one 30 s case): MuJoCo's 1 ms
#: steps; the controller step per control step at the default horizon (50), scaled by
#: (p / 50) ** exponent (the bench's scaling fit); each per-case sink per control step at Ts = 0.02 s.
PHYSICS_COST = 0.010  # [CPU s / simulated s]
STEP_COST = {"osqp": (120e-6, 1.8), "daqp": (12e-6, 0.45)}  # [CPU s per step at p = 50], exponent in p
SINK_ROW_COST = {n: s.row_cost for n, s in SINKS.items() if s.row_cost}  # [CPU s per row]; SinkSpec.row_cost


#: Per-scenario sinks written each in its own process beside the run, started with it so that
#: their imports overlap the cases (SinkSpec.background): name -> modules that process imports at its start.
BACKGROUND_SINKS: dict[str, tuple[str, ...]] = {n: s.background for n, s in SINKS.items() if s.background}


def default_sinks() -> tuple[str, ...]:
    return tuple(name for name, spec in SINKS.items() if spec.default)


@dataclass(frozen=True)
class RunOptions:
    """How to run: where, on which plant, with which controller, which outputs.

    duration None: each scenario's own; cases None: each scenario's own; jobs None: automatic
    (``auto_jobs``); sinks: names in ``gsmpc.logs.sinks.SINKS``; timings: also write the
    wall-clock diagnostics (solve times) into the CSV and MCAP rows; estimator: a name in
    ``gsmpc.control.estimator.ESTIMATORS`` for every scenario ("none": the controller sees the
    sensor's reading), or None (the default): each scenario's own (``estimator_name``).
    """

    out: Path = Path("runs")
    plant: str = "mujoco"
    config: ControllerConfig = field(default_factory=ControllerConfig)
    seed: int | None = None
    duration: float | None = None
    cases: tuple[str, ...] | None = None
    sinks: tuple[str, ...] = field(default_factory=default_sinks)
    rerun_connect: str | None = None
    jobs: int | None = None
    timings: bool = False
    estimator: str | None = None
    set: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        bad = [k for k, _ in self.set if not k.startswith(SET_PREFIXES)]
        if bad:
            raise SettingsError(f"--set {bad[0]}: a setting is controller.KEY or estimator.KEY")


#: The groups of settings a run may set over every scenario's (``RunOptions.set``, ``--set``).
SET_PREFIXES = ("controller.", "estimator.")


def _set(opts: RunOptions, group: str) -> dict[str, Any]:
    n = len(group) + 1
    return {k[n:]: v for k, v in opts.set if k.startswith(group + ".")}


def controller_config(scenario: Scenario, opts: RunOptions) -> ControllerConfig:
    """The controller a case of ``scenario`` runs: ``opts.config`` with the scenario's
    ``[scenario.controller]`` settings, then the run's own (``opts.set``'s ``controller.*``: the
    CLI's --controller, --set and the options that name a setting). The kind is decided first
    (the run's, else the scenario's, else ``opts.config``'s); every setting then applies to it.
    Raises SettingsError naming a key the kind does not read."""
    ours, run = dict(scenario.controller), _set(opts, "controller")
    kind = run.pop("kind", None) or ours.pop("kind", None) or opts.config.kind
    ours.pop("kind", None)
    cfg = opts.config.with_settings({"kind": kind})
    cfg = cfg.with_settings(ours, prefix=f"scenario {scenario.name!r}: controller.")
    return cfg.with_settings(run, prefix="--set controller.")


def estimator_settings(scenario: Scenario, opts: RunOptions) -> EstimatorSettings:
    """The filter's settings for ``scenario``: the defaults, the scenario's, then the run's."""
    s = apply(EstimatorSettings(), dict(scenario.estimator_settings), f"scenario {scenario.name!r}: estimator.")
    return apply(s, _set(opts, "estimator"), "--set estimator.")


def estimator_name(scenario: Scenario, opts: RunOptions, config: ControllerConfig | None = None) -> str:
    """The estimator a case of ``scenario`` runs with: ``opts.estimator`` when given (the CLI's
    --estimator), else the scenario's (``Scenario.estimator_for``: none for the exact sensor, as
    the paper ran it, else the controller's own filter)."""
    if opts.estimator is not None:
        return opts.estimator
    config = config if config is not None else controller_config(scenario, opts)  # given: already resolved
    return scenario.estimator_for(controller_class(config.kind).ESTIMATOR)


@dataclass
class ScenarioRun:
    """A scenario's finished cases, as the per-scenario sinks see them."""

    scenario: Scenario
    results: list[CaseResult]
    plant: str
    controller: dict  # the ControllerConfig as a dict
    controller_name: str
    seed: int
    duration: float
    interrupted: bool
    meta: dict = field(default_factory=dict)  # versions, start time, ...


@dataclass
class StudyResult:
    results: list[CaseResult]
    interrupted: bool = False
    stop_reason: str | None = None
    folders: list[Path] = field(default_factory=list)
    jobs: int = 1


class Reporter(Protocol):
    """What the runner tells a terminal (all optional no-ops in ``Quiet``)."""

    def case_started(self, scenario: str, case: str) -> None: ...

    def case_progress(self, frac: float) -> None: ...

    def case_done(self, result: CaseResult) -> None: ...


class Quiet:
    def case_started(self, scenario, case):
        pass

    def case_progress(self, frac):
        pass

    def case_done(self, result):
        pass


def package_versions() -> dict[str, str]:
    out = {}
    for pkg in ("gsmpc", "mujoco", "numpy", "scipy", "osqp", "mcap", "rerun-sdk"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def case_info(scenario: Scenario, case: str, opts: RunOptions, controller: Controller, duration: float,
              start_time_ns: int = 0, estimator: Estimator | None = None) -> CaseInfo:
    """The identity of one case for the logs' metadata."""
    settings = flatten(controller.config.as_dict())
    if estimator is not None and estimator.fields:  # only when the run has a sensor or estimator
        settings.update(flatten({"estimator": estimator_name(scenario, opts, controller.config), **estimator.info()}))
    return CaseInfo(scenario.name, case, opts.plant, controller.config.kind,
                    scenario.seed if opts.seed is None else opts.seed, scenario.x_d, duration, controller.Ts,
                    scenario.plant_params.l, loop_fields(controller, estimator), controller.info(),
                    settings, package_versions(), opts.timings, start_time_ns)


def scenario_duration(scenario: Scenario, opts: RunOptions, Ts: float) -> float:
    """The simulated time of a case: whole control periods."""
    requested = scenario.duration if opts.duration is None else opts.duration
    return control_steps(requested, Ts) * Ts


def run_unit(scenario: Scenario, case: str, opts: RunOptions, stage: Path | None = None,
             recording_id: str | None = None, start_time_ns: int = 0, stop: StopToken | None = None,
             reporter: Reporter | None = None, stop_on_fall: bool = False,
             workshop: Workshop = WORKSHOP) -> CaseResult | None:
    """One case, assembled and judged as the study does it everywhere (the CLI, the API and the
    sweeps): this process's plant and controller for ``opts``, the scenario's sensor, the
    estimator of ``estimator_name``, the case's disturbances, ``run_case``'s verdict. With a
    staging folder ``stage``, the per-case sinks of ``opts.sinks`` write into it; without, none
    run. None when the run was stopped before the case started (it leaves no files)."""
    stop = stop if stop is not None else worker_stop()
    if stop is not None and stop.is_set():
        return None
    plant = workshop.plant(opts.plant, scenario.plant_params)
    config = controller_config(scenario, opts)
    controller = workshop.controller(config)
    if stop is not None and stop.is_set():  # stopped while building: the case never started
        return None
    duration = scenario_duration(scenario, opts, controller.Ts)
    estimator = workshop.estimator(estimator_name(scenario, opts, config), scenario.sensor, config,
                                   estimator_settings(scenario, opts))
    sinks: tuple = ()
    info = None
    if stage is not None:
        ctx = SinkContext(Path(stage), scenario.name, recording_id, opts.rerun_connect)
        names = [n for n in opts.sinks if SINKS[n].scope == CASE]
        if opts.rerun_connect and "rerun-live" not in names:
            names.append("rerun-live")
        sinks = tuple(make_sink(n, ctx) for n in names)
        info = case_info(scenario, case, opts, controller, duration, start_time_ns, estimator)
    progress = reporter.case_progress if reporter is not None else None
    return run_case(scenario, case, plant, controller, duration, opts.seed, sinks, info, stop, progress,
                    stop_on_fall=stop_on_fall, estimator=estimator)


def work_estimate(simulated: float, opts: RunOptions) -> float:
    """The compute of ``simulated`` seconds of cases with these options [CPU s] (the cost model
    of PHYSICS_COST, STEP_COST and SINK_ROW_COST)."""
    mpc = opts.config.mpc
    per_step, exponent = STEP_COST.get(mpc.solver, STEP_COST["osqp"])
    steps_per_s = 1.0 / mpc.Ts
    rows = sum(SINK_ROW_COST.get(n, 0.0) for n in opts.sinks if SINKS[n].scope == CASE)
    return simulated * (PHYSICS_COST + steps_per_s * (per_step * (mpc.horizon / 50) ** exponent + rows))


def auto_jobs(n_units: int, work: float, cpus: int | None = None) -> int:
    """Worker processes for a run of ``work`` estimated CPU seconds (``work_estimate``): 1 (the
    cases run in this process) below AUTO_JOBS_SECONDS, else one per CPU, at most one per case."""
    cpus = cpus or os.cpu_count() or 1
    if work < AUTO_JOBS_SECONDS:
        return 1
    return max(1, min(cpus, n_units))


def run_study(scenarios: Sequence[Scenario], opts: RunOptions, stop: StopToken | None = None,
              reporter: Reporter | None = None) -> StudyResult:
    """Every requested case of every scenario; the per-scenario outputs when a scenario is done.
    Returns what was done, also when stopped (``interrupted``). Raises WriteError when a file
    cannot be written (the staging folders are removed, and no final folder is touched)."""
    stop = stop or StopToken()
    reporter = reporter or Quiet()
    if opts.rerun_connect and "rerun" in opts.sinks:
        opts = _probe_viewer(opts)
    units = [(sc, c) for sc in scenarios for c in (opts.cases or sc.cases)]
    simulated = sum(opts.duration if opts.duration is not None else sc.duration for sc, _ in units)
    jobs = opts.jobs or auto_jobs(len(units), work_estimate(simulated, opts))
    jobs = max(1, min(jobs, len(units)))
    rec_ids = {sc.name: str(uuid.uuid4()) for sc in scenarios}
    bg = {n: background_worker(BACKGROUND_SINKS[n]) for n in opts.sinks if n in BACKGROUND_SINKS}
    start_ns = time.time_ns()
    stages: dict[str, Path] = {}
    try:
        for sc in scenarios:
            stages[sc.name] = stage_dir(Path(opts.out) / sc.name)
    except OSError as e:
        for st in stages.values():
            remove_stage(st)
        raise WriteError(f"could not create a folder in {opts.out}: {e.strerror or e}") from e
    done: dict[tuple[str, str], CaseResult] = {}
    remaining = {sc.name: sum(1 for s, _ in units if s.name == sc.name) for sc in scenarios}
    folders: list[Path] = []
    by_name = {sc.name: sc for sc in scenarios}

    def finish(sc: Scenario) -> None:
        results = [done[(sc.name, c)] for c in (opts.cases or sc.cases) if (sc.name, c) in done]
        if results:
            _write_scenario(sc, results, opts, stages[sc.name], rec_ids[sc.name], start_ns, bg)
            try:
                folders.append(swap_in(stages[sc.name], Path(opts.out) / sc.name))
            except OSError as e:
                raise WriteError(f"could not put {Path(opts.out) / sc.name} in place: {e.strerror or e}") from e
            stages.pop(sc.name)

    def on_result(res: CaseResult | None) -> None:
        if res is None:
            return
        done[(res.scenario, res.case)] = res
        reporter.case_done(res)
        remaining[res.scenario] -= 1
        if remaining[res.scenario] == 0:
            finish(by_name[res.scenario])

    try:
        if jobs == 1:
            for sc, c in units:
                if stop.is_set():
                    break
                reporter.case_started(sc.name, c)
                on_result(run_unit(sc, c, opts, stages[sc.name], rec_ids[sc.name], start_ns, stop, reporter))
        else:
            run_pool(run_unit, [(sc, c, opts, stages[sc.name], rec_ids[sc.name], start_ns) for sc, c in units],
                     jobs, stop, on_result)
        for sc in scenarios:  # stopped early: what was done is written too
            if sc.name in stages:
                finish(sc)
    except WriteError as e:  # name the file as the user knows it, not its staging folder
        text = str(e)
        for name, st in stages.items():
            text = text.replace(str(st), str(Path(opts.out) / name))
        raise WriteError(text) from e
    finally:
        for ex in bg.values():  # waited for: no process of the run outlives it
            ex.shutdown(wait=True, cancel_futures=True)
        for st in stages.values():
            remove_stage(st)
    if folders:  # the report page of the whole output folder (gsmpc.report)
        from ..report import write_report

        write_report(Path(opts.out))
    results = [done[(sc.name, c)] for sc, c in units if (sc.name, c) in done]
    interrupted = stop.is_set() or any(r.interrupted for r in results)
    return StudyResult(results, interrupted, stop.reason, folders, jobs)


def _probe_viewer(opts: RunOptions) -> RunOptions:
    """One bounded check per run that something listens at --rerun-connect; if not, one warning
    and the run goes on with the .rrd files only."""
    from dataclasses import replace

    from ..logs.viewer_probe import viewer_problem

    reason = viewer_problem(opts.rerun_connect)
    if reason is None:
        return opts
    print(f"gsmpc: warning: not streaming to a Rerun viewer at {opts.rerun_connect}: {reason}; writing the "
          ".rrd files only (start `rerun` first to watch live)", file=sys.stderr, flush=True)
    return replace(opts, rerun_connect=None)


def _write_background(name: str, ctx: SinkContext, run: ScenarioRun) -> None:
    make_sink(name, ctx).write(run)


def _write_scenario(sc: Scenario, results: list[CaseResult], opts: RunOptions, stage: Path,
                    recording_id: str, start_ns: int, bg: dict[str, cf.Executor] | None = None) -> None:
    duration = results[0].info.duration if results[0].info else sc.duration
    requested = sc.duration if opts.duration is None else opts.duration
    meta: dict[str, Any] = {"versions": package_versions(), "start_time_ns": start_ns}
    if not math.isclose(requested, duration, rel_tol=0, abs_tol=1e-9):
        meta["duration_requested"] = requested
    if sc.source and sc.source != "paper.toml":
        meta["scenario_file"] = sc.source
    meta["estimator"] = estimator_name(sc, opts)
    if not sc.sensor.exact:
        meta["sensor"] = sc.sensor.as_dict()
    config = controller_config(sc, opts)
    run = ScenarioRun(sc, results, opts.plant, config.as_dict(), config.kind,
                      sc.seed if opts.seed is None else opts.seed, duration,
                      any(r.interrupted for r in results), meta)
    ctx = SinkContext(stage, sc.name, recording_id, opts.rerun_connect)
    names = [n for n in opts.sinks if SINKS[n].scope == SCENARIO]
    bg = bg or {}
    aside = {}
    for n in names:
        if n in bg:
            try:
                aside[n] = bg[n].submit(_write_background, n, ctx, run)
            except (cf.process.BrokenProcessPool, RuntimeError):  # it is gone (or shut down): written here
                pass
    for name in names:
        if name not in aside:
            make_sink(name, ctx).write(run)
    for name, future in aside.items():
        try:
            future.result()
        except cf.process.BrokenProcessPool:  # the process beside the run died: write it here
            make_sink(name, ctx).write(run)


