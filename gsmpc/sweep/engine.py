"""The sweep engine on Dask ``distributed``: batches of closed-loop runs on a cluster's workers.

By default the command starts a ``LocalCluster`` (one single-threaded worker process per core) and
stops it at the end; ``scheduler=`` runs on an existing cluster instead (its workers need gsmpc
importable). Each task is a batch of runs: a worker builds a plant per plant-parameter set and a
controller per kind once (``WorkerCache``) and reuses them for every run of every batch, and the
batches are sized so that a task's overhead is a small share of its compute (``batch_size``). The
client writes each finished batch as a part of the Parquet dataset (``dataset.write_part``), so a
stop keeps every finished row, and ``resume`` skips the rows already written. One sweep at a time
writes a dataset (its lock), a fresh run replaces the previous dataset only when it commits (a
staging folder), and ``resume`` goes on only in the same sweep (``_sweep.json``'s fingerprint).
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from ..study.loop import CaseResult
from ..study.runner import RunOptions, estimator_name, run_unit
from ..study.scenarios import Scenario
from ..study.workshop import WORKSHOP, Workshop
from . import dataset
from .cluster import (SCHEDULER_TIMEOUT, SchedulerError, check_scheduler, child_pids,  # noqa: F401
                      dashboard_available, kill_children, leave_terminal_group, local_cluster, is_stopped)
from .spec import SweepSpec

__all__ = ["WORKER_CACHE", "Run", "Batch", "run_batch", "run_one", "row_of", "options", "plan", "batch_size",
           "SweepResult", "run_sweep", "TASK_SECONDS", "SECONDS_PER_SIMULATED_SECOND", "BATCHES_PER_WORKER",
           "STOP_GRACE", "FLUSH_SECONDS", "FLUSH_ROWS", "SCHEDULER_TIMEOUT", "SchedulerError", "FINGERPRINT_VERSION"]

#: Target compute per task [s]. A Dask task costs of the order of 1-10 ms (scheduling, pickling a
#: batch of scenarios and its rows); 4 s of runs puts that well under the 5 % goal, and is short
#: enough that a stop loses little and the progress bar moves.
TASK_SECONDS = 4.0  # [s]
#: Estimated wall time per simulated second of one run [s/s], for sizing batches only: some 17 ms
#: on MuJoCo with GSMPC on one core here (0.5 s for a 30 s case, tools/bench_sweep.py).
SECONDS_PER_SIMULATED_SECOND = 0.017
#: At least this many batches per worker when the sweep is small, so that the workers share the
#: tail of the sweep (the last batches) evenly.
BATCHES_PER_WORKER = 4
#: The client writes the finished rows as a part file of each controller at most this often [s]
#: (and at the end, at a stop, at an error): one file per batch would be some 4 kB of Parquet
#: footer per file, more than its rows at the cluster's rate.
FLUSH_SECONDS = 10.0  # [s]
#: ... or as soon as this many rows are waiting (the memory of the client stays small).
FLUSH_ROWS = 20_000
#: After a stop, how long to wait for the running batches to end their current run [s].
STOP_GRACE = 30.0  # [s]
#: This worker's plants, controllers and estimators: the study's own workshop, so that a sweep's
#: run is assembled exactly as the CLI assembles a case (``gsmpc.study.runner.run_unit``).
WORKER_CACHE = WORKSHOP


@dataclass(frozen=True)
class Run:
    """One row to compute: its controller, its axis values and its scenario."""

    controller: str
    values: tuple
    scenario: Scenario


@dataclass(frozen=True)
class Batch:
    """One task: runs of one case on one kind of plant. ``stop_event`` names a Dask Event that,
    once set, ends the batch after its current run."""

    plant: str
    case: str
    stop_on_fall: bool
    keys: tuple[str, ...]
    runs: tuple[Run, ...]
    stop_event: str | None = None


def options(controller: str, batch: Batch) -> RunOptions:
    """The run options of one sweep run: the CLI's defaults for this controller and plant, no
    outputs (a sweep's output is its row)."""
    return RunOptions(plant=batch.plant, sinks=(), set=(("controller.kind", controller),))


def row_of(result: CaseResult, keys: Sequence[str], values: Sequence[Any], estimator: str) -> dict[str, Any]:
    """The dataset row of one run: its axis values, its metrics and verdict (``dataset.METRICS``)
    and the estimator it ran with."""
    m = result.metrics

    def num(key: str) -> float:  # a run that diverged in its first period has no figures
        v = m.get(key)
        return math.nan if v is None else float(v)

    row: dict[str, Any] = dict(zip(keys, values))
    row.update({
        "fell": bool(m.get("fell", False)),
        "settle_time": num("settle_time"),
        "peak_theta": num("peak_theta"), "peak_u": num("peak_u"), "iae_x": num("iae_x"),
        "final_x_err": num("final_x_err"), "final_theta": num("final_theta"),
        "rms_x": num("rms_x_last"), "rms_theta": num("rms_theta_last"),
        "wall_time": result.wall_time,
        "passed": result.passed,
        "sim_time": num("duration"),
        "diverged": num("diverged"),
        "step_time_median": num("step_time_median"),
        "estimator": estimator,
        "max_x_err": num("max_x_err"),
    })
    return row


def run_one(run: Run, batch: Batch, cache: Workshop = WORKER_CACHE) -> tuple[CaseResult, str]:
    """One run as the study runs a case (``run_unit``, no outputs) on this process's plant and
    controller; with the estimator it ran with."""
    opts = options(run.controller, batch)
    res = run_unit(run.scenario, batch.case, opts, stop_on_fall=batch.stop_on_fall, workshop=cache)
    return res, estimator_name(run.scenario, opts)


def run_batch(batch: Batch) -> dict[str, Any]:
    """A task: every run of the batch (or those before a stop). Returns the rows by controller,
    the batch's wall and CPU time [s] and the wall time spent in ``run_case``."""
    t0, c0 = time.perf_counter(), time.process_time()
    stop = None
    if batch.stop_event is not None:
        from distributed import Event
        stop = Event(batch.stop_event)
    rows: dict[str, list] = defaultdict(list)
    busy = 0.0
    for run in batch.runs:
        if stop is not None and stop.is_set():
            break
        res, estimator = run_one(run, batch)
        busy += res.wall_time
        rows[run.controller].append(row_of(res, batch.keys, run.values, estimator))
    return {"rows": dict(rows), "wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "busy": busy,
            "pid": os.getpid()}


def batch_size(duration: float, n_runs: int, workers: int) -> int:
    """Runs per task: about TASK_SECONDS of compute, but at least BATCHES_PER_WORKER batches per
    worker when the sweep is small."""
    per_run = max(duration, 1e-3) * SECONDS_PER_SIMULATED_SECOND
    by_time = max(1, math.ceil(TASK_SECONDS / per_run))
    by_share = max(1, math.ceil(n_runs / (BATCHES_PER_WORKER * max(1, workers))))
    return max(1, min(by_time, by_share))


def plan(spec: SweepSpec, skip: set[tuple] | frozenset = frozenset(), workers: int = 1,
         size: int | None = None, stop_event: str | None = None) -> list[Batch]:
    """The batches of a sweep, without the rows in ``skip`` (``dataset.row_key``). Runs on one
    plant follow each other (every controller at a point, then the next point with the same plant
    parameters), so that a worker builds each plant once."""
    runs = [Run(c, p, sc) for p, sc in zip(spec.points, spec.scenarios) for c in spec.controllers
            if dataset.row_key(c, p) not in skip]
    order = {}
    for r in runs:
        order.setdefault(r.scenario.plant_params, len(order))
    runs.sort(key=lambda r: order[r.scenario.plant_params])  # stable: point order within one plant
    if not runs:
        return []
    duration = max(sc.duration for sc in spec.scenarios)
    n = size or batch_size(duration, len(runs), workers)
    return [Batch(spec.plant, spec.case, spec.stop_on_fall, spec.keys, tuple(runs[i:i + n]), stop_event)
            for i in range(0, len(runs), n)]


@dataclass
class SweepResult:
    """What a sweep did: rows written now, rows skipped (already there), whether it was stopped."""

    path: Any
    written: int = 0
    skipped: int = 0
    total: int = 0
    stopped: bool = False
    stop_reason: str | None = None
    wall: float = 0.0  # the whole call, cluster start and stop included [s]
    run_wall: float = 0.0  # from the first task submitted to the last result written [s]
    busy: float = 0.0  # sum of run_case wall times [s]
    task_wall: float = 0.0  # sum of task wall times on the workers [s]
    task_cpu: float = 0.0  # sum of task CPU times on the workers [s]
    workers: int = 0
    batches: int = 0
    dashboard: str | None = None
    parts: list = field(default_factory=list)
    complete: bool = False  # every row of the sweep is in the dataset (its _sweep.json says so too)


#: The version of ``_sweep.json``'s ``fingerprint``: what ``--resume`` compares.
FINGERPRINT_VERSION = 1


def _digest(doc: Any) -> str:
    import hashlib
    import json

    from ..logs.files import jsonable

    text = json.dumps(jsonable(doc), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _scenario_doc(sc: Scenario) -> dict:
    """A scenario's contents as a canonical dict: every field that changes a run (not where it
    was read from, nor its description)."""
    import dataclasses

    d = dataclasses.asdict(sc)
    for k in ("source", "text", "figure"):
        d.pop(k, None)
    for k, default in (("allow_fall", False), ("cart_bound", None)):  # keys newer than the fingerprint:
        if d.get(k) == default:  # at their defaults they are left out, so that older datasets still resume
            d.pop(k)
    return d


def _fingerprint(spec: SweepSpec) -> dict:
    """What makes two sweeps the same one, for ``--resume``: the points (a hash of the set of
    points with the axis keys), the controllers (as a set: their order changes no row), a hash of
    the settings (``sweep.set``), a hash of the resolved scenario of every point (the base
    scenario's contents: an edited ``scenario_file`` changes it), the case, the plant and
    ``stop_on_fall``."""
    import json

    from ..logs.files import jsonable

    point_docs = [json.dumps(jsonable(p), separators=(",", ":")) for p in spec.points]
    return {
        "version": FINGERPRINT_VERSION,
        "points": _digest({"keys": list(spec.keys), "points": sorted(point_docs)}),
        "n_points": len(spec.points),
        "controllers": sorted(spec.controllers),
        "set": _digest(dict(spec.settings)),
        "scenarios": _digest(sorted([d, _scenario_doc(sc)] for d, sc in zip(point_docs, spec.scenarios))),
        "case": spec.case,
        "plant": spec.plant,
        "stop_on_fall": spec.stop_on_fall,
    }


def _meta(spec: SweepSpec, scheduler: str | None, workers: int, complete: bool = False) -> dict:
    """``_sweep.json``: the sweep file, its fingerprint (``--resume`` compares it), whether every
    row of the sweep is in the dataset (``complete``; false after a stop), the versions."""
    from ..study.runner import package_versions

    return {"name": spec.name, "scenario": spec.scenario, "case": spec.case, "controllers": list(spec.controllers),
            "axes": {a.key: dataset.axis_type(a.values) for a in spec.axes}, "points": len(spec.points),
            "rows": spec.runs, "complete": complete, "fingerprint": _fingerprint(spec),
            "plant": spec.plant, "stop_on_fall": spec.stop_on_fall, "set": dict(spec.settings),
            "source": spec.source, "sweep_file": spec.document, "scheduler": scheduler or "local",
            "workers": workers, "versions": package_versions(), "metrics": dataset.METRICS}


def _check_resumable(root, spec: SweepSpec) -> bool:
    """Whether ``--resume`` can go on in the dataset at ``root``: False when there is none (the run
    is a fresh one); True when it holds this very sweep. Raises DatasetMismatch naming what
    differs otherwise, also for a dataset without a fingerprint (an older version's) or with a
    row twice."""
    root = Path(root)
    if not root.exists():
        return False
    again = "--resume needs the same sweep, or run without --resume to replace it"
    try:
        meta = dataset.read_meta(root)
    except (OSError, ValueError) as e:
        raise dataset.DatasetMismatch(f"{root}: its {dataset.META_FILE} cannot be read ({e}); {again}") from None
    if not meta:
        raise dataset.DatasetMismatch(f"{root} has no {dataset.META_FILE}: it is not a sweep's dataset that "
                                      f"--resume can check; {again}")
    have = meta.get("fingerprint")
    if not isinstance(have, dict) or have.get("version") != FINGERPRINT_VERSION:
        raise dataset.DatasetMismatch(
            f"{root} was written by an older gsmpc, without the sweep's fingerprint in {dataset.META_FILE}: "
            f"--resume cannot check that it is the same sweep; run without --resume to replace it")
    want = _fingerprint(spec)
    differ = []
    if have.get("points") != want["points"]:
        n = have.get("n_points")
        differ.append(f"the points ({n} there, {want['n_points']} here)" if n != want["n_points"]
                      else f"the points ({n} each, but not the same values)")
    if have.get("controllers") != want["controllers"]:
        differ.append(f"the controllers ({', '.join(have.get('controllers') or [])} there, "
                      f"{', '.join(want['controllers'])} here)")
    if have.get("set") != want["set"]:
        differ.append(f"the settings sweep.set ({meta.get('set')!r} there, {dict(spec.settings)!r} here)")
    for k in ("case", "plant", "stop_on_fall"):
        if have.get(k) != want[k]:
            differ.append(f"{k} ({have.get(k)!r} there, {want[k]!r} here)")
    if meta.get("scenario") != spec.scenario:
        differ.append(f"the base scenario ({meta.get('scenario')!r} there, {spec.scenario!r} here)")
    if have.get("scenarios") != want["scenarios"] and not differ:
        differ.append(f"the contents of the base scenario {spec.scenario!r} (its scenario file was edited, or "
                      "a shipped scenario changed)")
    axes = {a.key: dataset.axis_type(a.values) for a in spec.axes}
    if meta.get("axes") != axes and not differ:
        differ.append(f"the axes' types ({meta.get('axes')!r} there, {axes!r} here)")
    if list(meta.get("metrics", {})) != list(dataset.METRICS):  # written by another version's columns
        differ.append(f"the columns ({', '.join(meta.get('metrics', {}))} there, {', '.join(dataset.METRICS)} here)")
    if differ:
        raise dataset.DatasetMismatch(f"{root} holds a different sweep: {'; '.join(differ)} differ; {again}")
    rows = dataset.count_rows(root)
    keys = dataset.done_keys(root, spec.keys)
    if rows != len(keys):
        raise dataset.DatasetMismatch(f"{root} holds {rows - len(keys)} row(s) twice (written by an older gsmpc "
                                      "without the writer's lock); run without --resume to replace it")
    return True


def run_sweep(spec: SweepSpec, out, scheduler: str | None = None, workers: int | None = None, resume: bool = False,
              stop=None, on_start: Callable[[dict], None] | None = None,
              on_batch: Callable[[int, int], None] | None = None, batch: int | None = None,
              flush_seconds: float = FLUSH_SECONDS) -> SweepResult:
    """Run a sweep into ``out/NAME.parquet``. ``stop`` (anything with ``is_set()``) ends it: the
    running batches finish their current run, and every finished row is written. ``on_start``
    gets {dashboard, workers, todo, skipped, batches}; ``on_batch(done_rows, todo_rows)`` follows
    progress. ``batch`` fixes the runs per task (default ``batch_size``); the finished rows are
    written every ``flush_seconds`` (0: after every batch).

    The dataset is never lost, mixed or duplicated: the run holds the dataset's lock throughout
    (``dataset.writer_lock``; another run raises ``dataset.DatasetBusy`` at once). Without
    ``resume`` the rows go to a hidden staging folder that replaces the dataset as a whole at the
    end, and also at a stop when it holds rows (then marked ``"complete": false`` in
    ``_sweep.json``, for ``resume`` to finish); a run that fails (an exception) removes its staging
    folder and leaves the previous dataset as it was. With ``resume`` the dataset must hold the
    same sweep (``_check_resumable``; else ``dataset.DatasetMismatch``) and only its missing rows
    are run and added."""
    root = dataset.dataset_path(out, spec.name)
    res = SweepResult(root, total=spec.runs)
    if is_stopped(stop):  # stopped before it began
        res.stopped, res.stop_reason = True, getattr(stop, "reason", None)
        return res
    with dataset.writer_lock(root):
        return _run_locked(spec, root, res, scheduler, workers, resume, stop, on_start, on_batch, batch,
                           flush_seconds)


def _run_locked(spec: SweepSpec, root: Path, res: SweepResult, scheduler, workers, resume, stop, on_start,
                on_batch, batch, flush_seconds) -> SweepResult:
    """``run_sweep`` once the dataset's lock is held."""
    from distributed import Client, Event, wait

    from ..logs.files import remove_stage, stage_dir, swap_in

    in_place = resume and _check_resumable(root, spec)  # else a fresh run, staged
    t0 = time.perf_counter()
    # The cluster first: nothing in the dataset is touched when it cannot be contacted (or the
    # sweep is stopped meanwhile).
    cluster = None
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        spare = child_pids()
        cluster = local_cluster(n, stop, spare)
        if cluster is None:
            res.stopped, res.stop_reason = True, getattr(stop, "reason", None)
            res.wall = time.perf_counter() - t0
            return res
        client = Client(cluster)
        client.run(leave_terminal_group)
    else:
        if not check_scheduler(scheduler, stop):
            res.stopped, res.stop_reason = True, getattr(stop, "reason", None)
            res.wall = time.perf_counter() - t0
            return res
        client = Client(scheduler, timeout="10s")
    flush = None
    target = root  # where the parts go: the dataset itself under resume, else the staging folder
    staged: Path | None = None  # a fresh run's staging folder until it is swapped in

    def commit(complete: bool) -> None:
        """The dataset's ``_sweep.json`` and, for a fresh run, the swap of the staging folder."""
        nonlocal target, staged
        dataset.write_meta(target, _meta(spec, scheduler, workers or 0, complete))
        if staged is not None:
            swap_in(staged, root)
            res.parts = [root / Path(p).relative_to(staged) for p in res.parts]
            target, staged = root, None
        res.complete = complete

    def discard() -> None:
        nonlocal staged
        if staged is not None:
            remove_stage(staged)
            staged = None

    try:
        if in_place:
            skip = dataset.done_keys(root, spec.keys)
            dataset.write_meta(root, _meta(spec, scheduler, workers or 0, complete=False))  # until it ends
        else:
            staged = target = stage_dir(root)
            skip = set()
        res.skipped = sum(1 for p in spec.points for c in spec.controllers if dataset.row_key(c, p) in skip)
        axes = {a.key: dataset.axis_type(a.values) for a in spec.axes}
        if scheduler is not None and workers:
            client.wait_for_workers(workers, timeout=60)
        n_workers = len(client.scheduler_info(n_workers=-1)["workers"]) or 1
        res.workers = n_workers
        event_name = f"gsmpc-sweep-stop-{uuid.uuid4().hex}"
        event = Event(event_name, client=client)
        batches = plan(spec, skip, n_workers, batch, event_name)
        todo = sum(len(b.runs) for b in batches)
        res.batches = len(batches)
        res.dashboard = client.dashboard_link if (cluster is None or dashboard_available()) else None
        if on_start is not None:
            on_start({"dashboard": res.dashboard, "workers": n_workers, "todo": todo, "skipped": res.skipped,
                      "batches": len(batches), "scheduler": scheduler or client.scheduler.address})
        t_submit = time.perf_counter()
        pending = set(client.map(run_batch, batches, pure=False))
        done_rows = 0
        stopping_since = None

        buffer: dict[str, list] = defaultdict(list)
        last_flush = [time.perf_counter()]

        def flush() -> None:
            for ctrl in list(buffer):
                rows = buffer.pop(ctrl)  # popped first: a failed write is never written twice
                if rows:
                    res.parts.append(dataset.write_part(target, ctrl, rows, axes))
                    res.written += len(rows)
            last_flush[0] = time.perf_counter()

        def take(fut) -> None:
            nonlocal done_rows
            out_ = fut.result()
            for ctrl, rows in out_["rows"].items():
                buffer[ctrl].extend(rows)
                done_rows += len(rows)
            res.busy += out_["busy"]
            res.task_wall += out_["wall"]
            res.task_cpu += out_["cpu"]
            if time.perf_counter() - last_flush[0] >= flush_seconds or sum(map(len, buffer.values())) >= FLUSH_ROWS:
                flush()
            if on_batch is not None:
                on_batch(done_rows, todo)

        while pending:
            if stop is not None and stop.is_set() and stopping_since is None:
                stopping_since = time.perf_counter()
                event.set()  # every batch ends after its current run; those not started return at once
            try:
                finished, rest = wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:  # none ended meanwhile: the grace below still counts
                finished, rest = (), pending
            pending = set(rest)
            for f in finished:
                if f.status == "finished":
                    take(f)
                elif f.status == "error":
                    raise f.exception()
            if stopping_since is not None and time.perf_counter() - stopping_since > STOP_GRACE:
                break
        flush()
        res.run_wall = time.perf_counter() - t_submit
        if stop is not None and stop.is_set():
            res.stopped = True
            res.stop_reason = getattr(stop, "reason", None)
        complete = res.written + res.skipped == res.total
        if in_place or res.written or complete:
            commit(complete)  # a stopped fresh run without a finished row keeps the previous dataset
        else:
            discard()
    except Exception:
        if in_place:
            if flush is not None:
                flush()  # the rows finished are this sweep's: kept, also when a task failed
        else:
            discard()  # a failed fresh run: the previous dataset stays as it was
        raise
    except BaseException:  # a second stop signal while it waits (KeyboardInterrupt): a stop
        if flush is not None:
            flush()
        if in_place or res.written:
            commit(False)
        else:
            discard()
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
            kill_children(spare)  # any worker process the close left: none outlives the sweep
        discard()
    res.wall = time.perf_counter() - t0
    return res
