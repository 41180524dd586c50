"""The one process pool of the project: units of work in worker processes that stop together.

Workers start from a fork server that has imported the study once (no inherited MuJoCo or OSQP
state, no interpreter start-up per worker). They ignore SIGINT (the parent decides), turn SIGTERM
and SIGHUP (a closing terminal signals the whole process group) into the shared stop event, and
die with the run: a watchdog stops a worker whose main process is gone, and ends it within
``ORPHAN_GRACE`` seconds, so that no worker ever outlives the run, blocked or not.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import signal
import threading
from typing import Any, Callable, Iterable

from .loop import StopToken

__all__ = ["run_pool", "worker_stop", "background_worker", "ORPHAN_GRACE", "PRELOAD"]

#: A worker whose parent died finishes its case's files, and is ended this long after [s]:
#: long enough to close a case's logs, short enough that no process lingers.
ORPHAN_GRACE = 5.0  # [s]

#: Modules the fork server imports once, so that workers start warm.
#: (scipy is imported lazily by the controller's build, so it is named here.)
PRELOAD = ["gsmpc.control.gsmpc", "gsmpc.plant.mujoco", "gsmpc.study.runner", "gsmpc.logs.mcap_sink", "scipy.linalg",
           "scipy.sparse"]

_WORKER_STOP: StopToken | None = None  # this worker process's stop token (set by the initializer)


def worker_stop() -> StopToken | None:
    """In a worker process, the stop token every unit should pass to its loop; None elsewhere."""
    return _WORKER_STOP


def _die_with_parent(parent: int) -> None:
    """Watch the run's main process (not the fork server, which every worker keeps alive): when it
    is gone, stop, and end within ORPHAN_GRACE."""

    def alive() -> bool:
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def watch() -> None:
        while alive():
            threading.Event().wait(0.5)
        _stop_and_exit("parent gone")

    threading.Thread(target=watch, name="gsmpc-orphan-watch", daemon=True).start()


def _stop_and_exit(reason: str) -> None:
    if _WORKER_STOP is not None:
        _WORKER_STOP.set(reason)
    t = threading.Timer(ORPHAN_GRACE, lambda: os._exit(1))
    t.daemon = True
    t.start()


def _init(stop_event, parent, initializer, initargs) -> None:
    global _WORKER_STOP
    _WORKER_STOP = StopToken(stop_event)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent decides
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda signum, frame: _WORKER_STOP.set(signal.Signals(signum).name))
    _die_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def _context():
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        return ctx
    return mp.get_context("spawn")  # pragma: no cover - not POSIX


def run_pool(fn: Callable[..., Any], units: Iterable[tuple], jobs: int, stop: StopToken,
             on_result: Callable[[Any], None], initializer: Callable | None = None, initargs: tuple = ()) -> None:
    """Run ``fn(*unit)`` for every unit on ``jobs`` worker processes, calling ``on_result`` in this
    process as each finishes. When ``stop`` is set (by a signal handler of the caller) the workers'
    stop event is set: units not started are dropped, running ones return what they did. An
    exception in a unit stops the others and is raised here once they have returned."""
    # One BLAS thread per worker: the workers already fill the cores, and the BLAS pools of two
    # workers contending for them made building a controller 10x slower (tools/bench).
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ctx = _context()
    shared = ctx.Event()
    error: BaseException | None = None
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init,
                                initargs=(shared, os.getpid(), initializer, initargs)) as pool:
        futures = [pool.submit(fn, *u) for u in units]
        pending = set(futures)
        while pending:
            done, pending = cf.wait(pending, timeout=0.1, return_when=cf.FIRST_COMPLETED)
            for f in done:
                if f.cancelled():
                    continue
                exc = f.exception()
                if exc is not None:
                    error = error or exc
                    stop.set("error")
                else:
                    on_result(f.result())
            if stop.is_set() and not shared.is_set():
                shared.set()
                for f in pending:
                    f.cancel()
    if error is not None:
        raise error


def _init_background(parent: int, preload: tuple[str, ...]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides
    os.environ.setdefault("MPLBACKEND", "Agg")  # a background renderer has no display
    _die_with_parent(parent)
    import importlib

    for name in preload:
        importlib.import_module(name)


def _ready() -> bool:
    return True


def background_worker(preload: tuple[str, ...] = ()) -> cf.ProcessPoolExecutor:
    """One process beside the run, started now so that its imports (``preload``) overlap the
    run's work; it ignores SIGINT and dies with the run like the pool's workers. Submit work to
    it; ``shutdown()`` when done. (Spawned: it needs no fork server and inherits no state.)"""
    ex = cf.ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"), initializer=_init_background,
                                initargs=(os.getpid(), tuple(preload)))
    ex.submit(_ready)  # the process starts on the first submission
    return ex

