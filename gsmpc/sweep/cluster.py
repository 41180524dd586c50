"""The sweep's cluster: start a LocalCluster whose workers ignore the stop signals, contact and
check an existing scheduler (``scheduler=``), and end what the start left behind.

Used by ``gsmpc.sweep.engine.run_sweep``; nothing here imports Dask before it is called.
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any

__all__ = ["SCHEDULER_TIMEOUT", "START_GRACE", "SchedulerError", "abandon_start", "check_scheduler", "child_pids",
           "dashboard_available", "kill_children", "leave_terminal_group", "local_cluster", "is_stopped"]

#: ``scheduler=``: the peer must have answered as a Dask scheduler (a connection, Dask's handshake
#: and an ``identity`` reply) within this time [s], or the sweep fails with ``SchedulerError``
#: before anything is written: a peer that is not a Dask scheduler (an HTTP server, a service
#: that answers garbage) or does not answer would otherwise hang the client, or fail deep in
#: its decoder.
SCHEDULER_TIMEOUT = 5.0  # [s]

#: How long a second stop signal waits for a LocalCluster that is starting, and then for its close
#: [s]: a start of two workers takes 1-3 s on a loaded 2-core machine.
START_GRACE = 5.0  # [s]


def dashboard_available() -> bool:
    try:
        import bokeh  # noqa: F401  (distributed serves its dashboard with bokeh)
    except ImportError:
        return False
    return True


class SchedulerError(Exception):
    """``scheduler=`` cannot be used: nothing listens there, or the peer is not a Dask scheduler, or
    it did not answer within SCHEDULER_TIMEOUT."""


def is_stopped(stop) -> bool:
    return stop is not None and stop.is_set()


def local_cluster(n: int, stop=None, spare: frozenset = frozenset()):
    """A LocalCluster of n single-threaded worker processes that ignore the stop signals; None
    when ``stop`` was set while it started (it is closed again).

    A terminal's Ctrl-C, ``timeout`` or a closing terminal signals the whole process group, and
    it is this process that stops the sweep (the workers finish their current run and return
    their rows) instead of each worker dying. The cluster is started by a thread of its own
    inside ``helpers_ignore_signals``: the stop signals are blocked in that thread, in the threads
    it creates (Dask's event loop and process watchers) and so in the worker processes they
    spawn; this thread keeps handling signals meanwhile, so a stop works during the start too.
    A second signal while it starts (the handler raises KeyboardInterrupt) ends the workers
    started so far and those the start goes on to start (``abandon_start``; not the children of
    ``spare``, pids started before)."""
    import threading

    from distributed import LocalCluster

    from ..study.pool import helpers_ignore_signals

    # ":0": the scheduler's HTTP server on a free port, not Dask's fixed 8787, so that two sweeps at
    # once do not clash; without bokeh it serves no dashboard but binds the port all the same
    kw = dict(n_workers=n, threads_per_worker=1, processes=True, silence_logs=logging.ERROR, dashboard_address=":0")
    if threading.current_thread() is not threading.main_thread():
        return LocalCluster(**kw)
    box: dict[str, Any] = {}

    def start() -> None:
        try:
            with helpers_ignore_signals():
                box["cluster"] = LocalCluster(**kw)
        except BaseException as e:  # noqa: BLE001 - raised in the caller's thread
            box["error"] = e

    t = threading.Thread(target=start, name="gsmpc-cluster-start", daemon=True)
    t.start()
    try:
        while t.is_alive():
            t.join(0.1)  # signal handlers run in this thread meanwhile
    except BaseException:
        abandon_start(t, box, spare)
        raise
    if "error" in box:
        raise box["error"]
    cluster = box["cluster"]
    if is_stopped(stop):
        cluster.close()
        kill_children(spare)
        return None
    return cluster


def abandon_start(t, box: dict, spare: frozenset = frozenset(), grace: float = START_GRACE) -> None:
    """After a second stop signal while the cluster starts in thread ``t``: the start cannot be cut
    short, and a worker killed under it is started again by its nanny. So wait for the start (at
    most ``grace`` seconds; more signals meanwhile change nothing), close the cluster it made
    (nannies and workers), then kill what is left of this process's children but ``spare``."""
    deadline = time.monotonic() + grace
    while t.is_alive() and time.monotonic() < deadline:
        try:
            t.join(0.1)
        except KeyboardInterrupt:  # a third signal: already stopping
            pass
    cluster = box.get("cluster")
    if cluster is not None:
        try:
            cluster.close(timeout=grace)
        except BaseException:  # noqa: BLE001 - a signal or Dask's own error: what is left is killed below
            pass
    kill_children(spare, until=t if t.is_alive() else None, grace=0.0)


def child_pids() -> frozenset:
    import multiprocessing as mp

    return frozenset(p.pid for p in mp.active_children())


def kill_children(spare: frozenset = frozenset(), until=None, grace: float = 5.0) -> None:
    """SIGKILL this process's multiprocessing children but those in ``spare`` (the LocalCluster's
    worker processes, which ignore SIGTERM) that are still alive, also those a starting thread
    ``until`` spawns before it ends (at most ``grace`` seconds)."""
    import multiprocessing as mp

    deadline = time.monotonic() + grace
    while True:
        # decided before the pass: a child the thread starts just before it ends is still killed
        last = until is None or not until.is_alive() or time.monotonic() > deadline
        for p in mp.active_children():
            if p.pid not in spare:
                p.kill()
                p.join(1.0)
        if last:
            return
        until.join(0.1)


def check_scheduler(address: str, stop=None, timeout: float = SCHEDULER_TIMEOUT) -> bool:
    """That the peer at ``address`` is a Dask scheduler, within ``timeout`` seconds; False when
    ``stop`` was set meanwhile. Raises SchedulerError."""
    import asyncio

    from distributed.comm import connect

    async def identity() -> dict:
        comm = await connect(address, timeout=0.8 * timeout)  # its own error first: refused, unreachable
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded():
        task = asyncio.ensure_future(identity())
        t0 = time.monotonic()
        try:
            while not task.done():
                await asyncio.wait({task}, timeout=0.1)
                if is_stopped(stop):
                    return None
                if time.monotonic() - t0 > timeout:
                    raise SchedulerError(f"{address} did not answer as a Dask scheduler within {timeout:g} s")
            return task.result()
        finally:
            if not task.done():
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)

    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)  # the connector logs each failed attempt with its traceback
    try:
        info = asyncio.run(bounded())
    except SchedulerError:
        raise
    except MemoryError:  # Dask read a frame length out of bytes that are not its protocol
        raise SchedulerError(f"{address} is not a Dask scheduler: it answered bytes that are not Dask's "
                             "protocol") from None
    except Exception as e:  # noqa: BLE001 - refused, reset, or bytes Dask cannot decode
        text = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        raise SchedulerError(f"{address} is not a Dask scheduler that answers ({text[:200]})") from None
    finally:
        quiet.setLevel(level)
    if info is None:
        return False
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        raise SchedulerError(f"{address} answered, but not as a Dask scheduler")
    return True


def leave_terminal_group() -> int:
    """On a LocalCluster worker: its own process group, so that a terminal's Ctrl-C reaches only
    the command (a QP solver that catches SIGINT itself, as OSQP does, would otherwise cut the
    run in progress short)."""
    if hasattr(os, "setpgrp"):
        os.setpgrp()
    return os.getpid()
