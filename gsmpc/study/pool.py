"""The one process pool of the project: units of work in worker processes that stop together.

Workers start from a fork server that has imported the study once (no inherited MuJoCo or OSQP
state, no interpreter start-up per worker). Every helper process of a run (the fork server, the
workers, the background process, multiprocessing's resource tracker) ignores the stop signals
SIGINT, SIGTERM and SIGHUP: a terminal's Ctrl-C, ``timeout`` or a closing terminal signals the
whole process group, and it is the main process that decides (it sets the workers' shared stop
event, and ends them when the run is done). They are created inside ``helpers_ignore_signals``,
so they start with those signals blocked (inherited through fork and exec: no window in which a
group signal could kill one), and their initializer ignores them for good; only a SIGTERM sent
by the run's own main process (``Process.terminate``, as ``ProcessPoolExecutor`` does to a broken
pool) still ends a worker. They die with the run: a watchdog stops a helper whose main process is
gone, and ends it within ``ORPHAN_GRACE`` seconds, so that none ever outlives the run, blocked or
not.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import signal
import threading
from typing import Any, Callable, Iterable

from ..command import stop_signals
from .loop import StopToken

__all__ = ["run_pool", "worker_stop", "background_worker", "helpers_ignore_signals", "ignore_stop_signals",
           "end_helpers", "ORPHAN_GRACE", "PRELOAD", "STOP_SIGNALS"]

#: A worker whose parent died finishes its case's files, and is ended this long after [s]:
#: long enough to close a case's logs, short enough that no process lingers.
ORPHAN_GRACE = 5.0  # [s]

#: Modules the fork server imports once, so that workers start warm.
#: (scipy is imported lazily by the controller's build, so it is named here.)
PRELOAD = ["gsmpc.control.gsmpc", "gsmpc.plant.mujoco", "gsmpc.study.runner", "gsmpc.logs.mcap_sink", "scipy.linalg",
           "scipy.sparse"]

#: The signals that stop a run; its helper processes ignore them (the main process decides).
STOP_SIGNALS = stop_signals()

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


@contextlib.contextmanager
def helpers_ignore_signals():
    """Create helper processes inside this block: they start with the stop signals blocked.

    A blocked signal mask is inherited through fork and kept through exec, so a process created
    here (a spawned or forked child, the fork server and the workers it forks, the resource
    tracker) cannot be killed by a group signal before its initializer ignores the signals for
    good (``ignore_stop_signals``); the fork server and the resource tracker run no initializer
    of ours and keep them blocked all their life. In this process the signals are only held, not
    lost: another thread takes one (a signal to a process goes to any thread that does not block
    it) or it is delivered when the block ends, and the main thread's handler runs as usual.

    The resource tracker is started first: its own start (``resource_tracker.ensure_running``)
    unblocks SIGINT and SIGTERM when it is done, so the block is set again after it. Only the
    calling thread's mask changes; create the helpers from this thread.
    """
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()  # with SIGHUP blocked (it blocks and ignores INT, TERM itself)
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _ignore(signum, frame) -> None:
    pass


def ignore_stop_signals(parent: int) -> None:
    """In a helper process: SIGINT, SIGTERM and SIGHUP are ignored (a signal to the run's process
    group is the main process's to handle), except a SIGTERM from the main process ``parent``
    itself (``Process.terminate``), which stops this process and ends it within ORPHAN_GRACE.

    The signals stay blocked, and one thread waits for them (``sigwaitinfo`` tells who sent one):
    so a library that installs its own handler (OSQP catches SIGINT during a solve) never sees a
    group signal either. Their handler does nothing (should anything unblock them): not SIG_IGN,
    which would discard them before ``sigwaitinfo`` could tell who sent them."""
    if not hasattr(signal, "sigwaitinfo"):  # pragma: no cover - not Linux: ignoring is all
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        return
    for sig in STOP_SIGNALS:
        signal.signal(sig, _ignore)
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)

    def listen() -> None:
        while True:
            info = signal.sigwaitinfo(STOP_SIGNALS)
            if info.si_signo == signal.SIGTERM and info.si_pid == parent:
                _stop_and_exit("terminated by the run")

    threading.Thread(target=listen, name="gsmpc-signal-listen", daemon=True).start()


def end_helpers() -> None:
    """At the end of a command: stop the fork server now (it would otherwise end only when this
    process exits), so that no process of the run is left once the command has returned."""
    try:
        from multiprocessing import forkserver

        stop = getattr(forkserver._forkserver, "_stop", None)  # CPython's own (used by its tests)
        if stop is not None:
            stop()
    except Exception:  # noqa: BLE001 - it ends with this process anyway
        pass


def _init(stop_event, parent, initializer, initargs) -> None:
    global _WORKER_STOP
    _WORKER_STOP = StopToken(stop_event)
    ignore_stop_signals(parent)  # a signal to the group is the parent's: it sets stop_event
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
    error: BaseException | None = None
    with helpers_ignore_signals():
        shared = ctx.Event()
        pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init,
                                      initargs=(shared, os.getpid(), initializer, initargs))
    with pool:
        with helpers_ignore_signals():  # the workers (and the fork server) start on the submissions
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
    ignore_stop_signals(parent)  # the parent decides
    os.environ.setdefault("MPLBACKEND", "Agg")  # a background renderer has no display
    _die_with_parent(parent)
    import importlib

    for name in preload:
        importlib.import_module(name)


def _ready() -> bool:
    return True


def background_worker(preload: tuple[str, ...] = ()) -> cf.ProcessPoolExecutor:
    """One process beside the run, started now so that its imports (``preload``) overlap the
    run's work; it ignores the stop signals and dies with the run like the pool's workers. Submit
    work to it; ``shutdown()`` when done. (Spawned: it needs no fork server and inherits no state.)"""
    with helpers_ignore_signals():
        ex = cf.ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"),
                                    initializer=_init_background, initargs=(os.getpid(), tuple(preload)))
        ex.submit(_ready)  # the process starts on the first submission
    return ex

