"""The sweep's cluster (sweep/cluster.py): the LocalCluster the command starts (single-threaded
worker processes that hold the stop signals), the check of an existing scheduler against real and
false peers (nothing there, an HTTP server, a peer that hangs up, one that says nothing, a Dask
worker), and the ending of child processes.

One LocalCluster serves the file (``local``): the command's own, as run_sweep starts it."""

import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
import warnings

import pytest

pytest.importorskip("distributed", reason="the sweep extra is not installed: pip install '.[sweep]'")

from gsmpc.study.pool import STOP_SIGNALS  # noqa: E402
from gsmpc.study.loop import StopToken  # noqa: E402
from gsmpc.sweep import cluster  # noqa: E402
from gsmpc.sweep.cluster import (SCHEDULER_TIMEOUT, START_GRACE, SchedulerError, abandon_start,  # noqa: E402
                                 check_scheduler, child_pids, dashboard_available, is_stopped, kill_children,
                                 leave_terminal_group, local_cluster)


@pytest.fixture(scope="module")
def local():
    """The command's LocalCluster of one worker process, for the module."""
    spare = child_pids()
    c = local_cluster(1)
    try:
        yield c
    finally:
        c.close()
        kill_children(spare)


def peer(reply):
    """A TCP server on a free local port that answers each connection with ``reply`` (None: says
    nothing and keeps it open; b"": hangs up); its address."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)
    conns = []

    def serve():
        while True:
            try:
                c, _ = s.accept()
            except OSError:
                return
            conns.append(c)
            if reply is not None:
                try:
                    c.sendall(reply)
                except OSError:
                    pass
                if reply == b"":
                    c.close()

    threading.Thread(target=serve, daemon=True).start()
    return s, f"tcp://127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def silent():
    s, address = peer(None)
    yield address
    s.close()


def free_address():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


# -- the command's LocalCluster (the first test of the fixture: mutmut counts its start as that test's)

def worker_log_level():
    return logging.getLogger("distributed.nanny").level


def test_the_local_cluster_has_single_threaded_worker_processes_that_hold_the_stop_signals(local):
    from distributed import Client

    (info,) = local.scheduler_info["workers"].values()
    assert info["nthreads"] == 1
    with Client(local) as client:
        ((_, pid),) = client.run(os.getpid).items()
        ((_, held),) = client.run(signal.pthread_sigmask, signal.SIG_BLOCK, []).items()
        ((_, level),) = client.run(worker_log_level).items()
    assert level == logging.ERROR  # the workers' logs: errors only
    assert pid != os.getpid() and pid in child_pids()
    assert set(STOP_SIGNALS) <= set(held), held
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])  # this thread: as it was
    # a link with or without bokeh (distributed formats it either way; the engine reports it only
    # where dashboard_available()), on a free port
    assert local.dashboard_link.startswith("http://127.0.0.1:") and ":8787/" not in local.dashboard_link


def test_the_start_runs_in_a_named_daemon_thread_and_the_dashboard_on_a_free_port(local, monkeypatch):
    """The start's own thread is named (thread dumps, py-spy) and a daemon (a Ctrl-C that ends the
    command does not wait for a start still under way); the dashboard takes a free port, not
    Dask's fixed 8787, so that two sweeps at once each have one."""
    import distributed

    seen = []
    real = distributed.LocalCluster

    class Recording(real):
        def __init__(self, *args, **kw):
            t = threading.current_thread()
            seen.append((t.name, t.daemon, t is threading.main_thread()))
            super().__init__(*args, **kw)

    monkeypatch.setattr(distributed, "LocalCluster", Recording)
    held = socket.socket()  # Dask's fixed port taken: a start that asked for it would say so and move
    try:
        held.bind(("", 8787))
        held.listen(1)
    except OSError:  # another process holds it: as good
        pass
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            clusters = [local_cluster(0), local_cluster(0)]
    finally:
        held.close()
    try:
        assert seen == [("gsmpc-cluster-start", True, False)] * 2
        assert not [w for w in caught if "8787" in str(w.message)], [str(w.message) for w in caught]
        # the fixture's cluster too: the first to start would get a fixed port (with or without
        # bokeh the scheduler's HTTP server binds one)
        ports = [int(c.dashboard_link.split(":")[2].split("/")[0]) for c in (local, *clusters)]
        assert 8787 not in ports and len(set(ports)) == 3
    finally:
        for c in clusters:
            c.close()


# -- an existing scheduler --------------------------------------------------------------------------

def test_the_documented_timeout():
    """docs/robustness.md and the CLI's help: a peer must answer as a Dask scheduler within 5 s."""
    import inspect

    assert SCHEDULER_TIMEOUT == 5.0
    assert inspect.signature(check_scheduler).parameters["timeout"].default == SCHEDULER_TIMEOUT


def test_nothing_listening_is_not_a_scheduler():
    address = free_address()
    with pytest.raises(SchedulerError) as e:
        check_scheduler(address, timeout=0.5)
    assert str(e.value) == (f"{address} is not a Dask scheduler that answers (OSError: Timed out trying to connect "
                            f"to {address} after 0.4 s)")  # the connection's own limit: 0.8 of the timeout


def test_an_http_server_is_not_a_scheduler():
    s, address = peer(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
    try:
        with pytest.raises(SchedulerError) as e:
            check_scheduler(address, timeout=2.0)
    finally:
        s.close()
    assert str(e.value) == f"{address} is not a Dask scheduler: it answered bytes that are not Dask's protocol"


def test_a_peer_that_hangs_up_or_answers_garbage_is_not_a_scheduler():
    for reply, cause in [(b"", "CommClosedError: "), (b"\xff" * 64, "ValueError: ")]:
        s, address = peer(reply)
        try:
            with pytest.raises(SchedulerError) as e:
                check_scheduler(address, timeout=2.0)
        finally:
            s.close()
        assert str(e.value).startswith(f"{address} is not a Dask scheduler that answers ({cause}")
        assert str(e.value).endswith(")") and len(str(e.value)) <= len(address) + 45 + 200


def test_an_error_without_a_message_is_named_alone(monkeypatch):
    """A failure whose text is empty (a reset without a message) is named by its type alone, not
    "ConnectionResetError: "."""
    import distributed.comm

    async def reset(*args, **kw):
        raise ConnectionResetError()

    monkeypatch.setattr(distributed.comm, "connect", reset)
    address = free_address()
    with pytest.raises(SchedulerError) as e:
        check_scheduler(address, timeout=0.5)
    assert str(e.value) == f"{address} is not a Dask scheduler that answers (ConnectionResetError)"
    assert e.value.__cause__ is None and e.value.__suppress_context__


def test_a_long_cause_is_cut_to_200_characters():
    address = "tcp://" + ".".join(c * 60 for c in "abc") + ":1"  # a name that does not resolve
    with pytest.raises(SchedulerError) as e:
        check_scheduler(address, timeout=0.5)
    head, cause = str(e.value).split(" is not a Dask scheduler that answers (", 1)
    assert head == address and cause.endswith(")") and len(cause) == 200 + 1


def test_a_peer_that_says_nothing_times_out(silent):
    t0 = time.monotonic()
    with pytest.raises(SchedulerError) as e:
        check_scheduler(silent, timeout=0.3)
    assert str(e.value) == f"{silent} did not answer as a Dask scheduler within 0.3 s"
    assert time.monotonic() - t0 < 1.0  # polled every 0.1 s


def test_a_stop_ends_the_wait(silent):
    stop = StopToken()
    threading.Timer(0.3, stop.set, ("test",)).start()
    t0 = time.monotonic()
    assert check_scheduler(silent, stop, timeout=10.0) is False
    assert 0.25 < time.monotonic() - t0 < 1.0  # polled every 0.1 s
    stop = StopToken()
    stop.set("before")
    assert check_scheduler(silent, stop, timeout=10.0) is False


def test_the_connectors_log_is_quiet_and_restored(silent):
    log = logging.getLogger("distributed")
    log.setLevel(logging.INFO)
    seen = []

    class Spy(logging.Handler):
        def emit(self, record):
            seen.append(record.levelno)

    spy = Spy(level=logging.DEBUG)
    log.addHandler(spy)
    try:
        with pytest.raises(SchedulerError):
            check_scheduler(free_address(), timeout=0.3)
        assert log.level == logging.INFO
        with pytest.raises(SchedulerError):
            check_scheduler(silent, timeout=0.2)
        assert log.level == logging.INFO
    finally:
        log.removeHandler(spy)
        log.setLevel(logging.NOTSET)
    assert all(lv >= logging.CRITICAL for lv in seen), seen


def test_the_connector_logs_at_critical_only_while_it_checks():
    """While the peer is contacted, Dask's loggers ("distributed" and below) let only CRITICAL
    through; the level set before is back after."""
    log = logging.getLogger("distributed")
    log.setLevel(logging.INFO)
    seen = []
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)

    def serve():
        c, _ = s.accept()
        seen.append(logging.getLogger("distributed.comm").getEffectiveLevel())  # as the connector sees it
        c.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        with pytest.raises(SchedulerError):
            check_scheduler(f"tcp://127.0.0.1:{s.getsockname()[1]}", timeout=2.0)
        t.join(5)
        assert seen == [logging.CRITICAL] and log.level == logging.INFO
    finally:
        s.close()
        log.setLevel(logging.NOTSET)


def test_a_scheduler_is_one_and_a_worker_is_not(local):
    assert check_scheduler(local.scheduler_address) is True
    assert check_scheduler(local.scheduler_address, StopToken()) is True
    (worker,) = local.scheduler_info["workers"]
    with pytest.raises(SchedulerError) as e:
        check_scheduler(worker, timeout=2.0)
    assert str(e.value) == f"{worker} answered, but not as a Dask scheduler"


def test_a_cluster_stopped_while_it_starts_is_closed_again():
    stop = StopToken()
    stop.set("test")
    before = child_pids()
    assert local_cluster(0, stop, spare=before) is None  # no worker process: the start is quick
    assert child_pids() == before


def test_a_second_signal_while_it_starts_kills_the_workers_started_so_far():
    """The handler of a second stop signal raises KeyboardInterrupt in the waiting thread: the
    worker processes started so far are killed (not the children that were there before)."""
    keep = sleeper()
    before = child_pids()

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGUSR1, interrupt)
    try:
        threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGUSR1)).start()
        with pytest.raises(KeyboardInterrupt):
            local_cluster(1, spare=before)
    finally:
        signal.signal(signal.SIGUSR1, old)
    try:
        assert child_pids() == before and keep.is_alive()
        assert not [t for t in threading.enumerate() if t.name == "gsmpc-cluster-start" and t.is_alive()]  # ended ...
        time.sleep(2.0)
        assert child_pids() == before  # ... and no nanny started its worker again
    finally:
        keep.kill()
        keep.join(5)


def test_a_third_signal_while_the_start_is_abandoned_changes_nothing(monkeypatch):
    """abandon_start waits for the starting thread through more KeyboardInterrupts, closes the
    cluster the start made, and kills the children left but the spared."""
    keep = sleeper()
    spare = child_pids()
    extra = sleeper()
    closed = []

    class Made:
        def close(self, timeout):
            closed.append(timeout)
            raise KeyboardInterrupt  # a signal during the close: what is left is killed all the same

    box = {}
    t = threading.Thread(target=lambda: (time.sleep(0.5), box.update(cluster=Made())), daemon=True)
    t.start()
    calls = []
    join = t.join

    def interrupted_join(timeout=None):
        calls.append(timeout)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return join(timeout)

    monkeypatch.setattr(t, "join", interrupted_join)
    try:
        abandon_start(t, box, spare, grace=3.0)
        assert not t.is_alive() and closed == [3.0] and len(calls) >= 3
        assert not extra.is_alive() and keep.is_alive() and child_pids() == spare
    finally:
        for p in (keep, extra):
            p.kill()
            p.join(5)


def test_an_abandoned_start_that_hangs_is_given_its_grace_only():
    keep = sleeper()
    spare = child_pids()
    go = threading.Event()
    t = threading.Thread(target=go.wait, daemon=True)
    t.start()
    t0 = time.monotonic()
    try:
        abandon_start(t, {}, spare, grace=0.5)
        assert 0.5 <= time.monotonic() - t0 < 5.0 and t.is_alive() and keep.is_alive()  # its grace, not the start's end
    finally:
        go.set()
        keep.kill()
        keep.join(5)


def test_the_start_grace_is_5_seconds():
    assert START_GRACE == 5.0


def test_from_another_thread_the_cluster_is_started_there():
    box = {}

    def start():
        box["cluster"] = local_cluster(0)

    t = threading.Thread(target=start)
    t.start()
    t.join(60)
    c = box["cluster"]
    try:
        from distributed import LocalCluster

        assert isinstance(c, LocalCluster) and c.scheduler_address.startswith("tcp://")
    finally:
        c.close()


def test_a_start_that_fails_raises_in_the_callers_thread():
    with pytest.raises(TypeError, match="'float' object cannot be interpreted as an integer"):
        local_cluster(1.5)  # Dask's own error, raised here


def test_dashboard_available_is_whether_bokeh_imports(monkeypatch):
    import importlib.util
    import sys

    assert dashboard_available() == (importlib.util.find_spec("bokeh") is not None)
    monkeypatch.setitem(sys.modules, "bokeh", None)  # an import of it fails
    assert dashboard_available() is False


def test_is_stopped():
    stop = StopToken()
    assert is_stopped(None) is False and is_stopped(stop) is False
    stop.set("x")
    assert is_stopped(stop) is True


# -- child processes --------------------------------------------------------------------------------

CTX = mp.get_context("forkserver")


def sleeper(seconds=30.0):
    p = CTX.Process(target=time.sleep, args=(seconds,), daemon=True)
    p.start()
    return p


def test_kill_children_spares_the_given_pids():
    keep, other = sleeper(), sleeper()
    try:
        assert {keep.pid, other.pid} <= child_pids()
        kill_children(frozenset({keep.pid}))
        assert not other.is_alive() and keep.is_alive()
        assert keep.pid in child_pids() and other.pid not in child_pids()
    finally:
        keep.kill()
        keep.join(5)
    kill_children()  # nothing left: nothing happens


def test_kill_children_waits_for_a_starting_thread():
    started = []

    def spawn():
        time.sleep(0.3)
        started.append(sleeper())

    t = threading.Thread(target=spawn)
    t.start()
    t0 = time.monotonic()
    kill_children(until=t)
    assert not t.is_alive() and started and not started[0].is_alive()
    assert time.monotonic() - t0 < 5

    t = threading.Thread(target=time.sleep, args=(1.0,))  # a start that outlives the grace
    t.start()
    t0 = time.monotonic()
    kill_children(until=t, grace=0.3)
    assert 0.25 < time.monotonic() - t0 < 0.9 and t.is_alive()
    t.join()


def test_kill_children_gives_a_start_5_seconds_by_default(monkeypatch):
    """A start that does not end: the passes stop once 5 s of the clock (here a clock that moves
    1 s per reading) have gone by."""
    import types

    clock = iter(range(100))
    monkeypatch.setattr(cluster, "time", types.SimpleNamespace(monotonic=lambda: float(next(clock))))
    done = threading.Event()
    t = threading.Thread(target=done.wait, args=(30,))
    t.start()
    try:
        kill_children(until=t)
        assert next(clock) == 7  # the deadline's reading (0), then a pass at 1, ..., 5, and the last at 6 > 5
        assert t.is_alive()
    finally:
        done.set()
        t.join()


def test_a_worker_leaves_the_terminals_process_group():
    with CTX.Pool(1) as pool:
        pid = pool.apply(leave_terminal_group)
        assert pid != os.getpid() and os.getpgid(pid) == pid
        assert os.getpgid(0) != pid
    if os.getsid(0) != os.getpid():  # here too, and back (a session leader cannot change its group)
        old = os.getpgrp()
        try:
            assert leave_terminal_group() == os.getpid() == os.getpgrp()
        finally:
            os.setpgid(0, old)
        assert os.getpgrp() == old


def test_nothing_of_dask_is_imported_before_it_is_called():
    import subprocess
    import sys

    code = ("import sys, gsmpc.sweep.cluster\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('distributed', 'dask')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    assert cluster.__all__ == ["SCHEDULER_TIMEOUT", "START_GRACE", "SchedulerError", "abandon_start", "check_scheduler",
                               "child_pids", "dashboard_available", "kill_children", "leave_terminal_group",
                               "local_cluster", "is_stopped"]
