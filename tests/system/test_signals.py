"""Signals: SIGINT, SIGTERM and SIGHUP to a running sim are a clean stop (every file readable under
its final name, no .part left, exit 128 + signal), and workers never outlive a killed parent.

A stop signal to the run's whole process group (a terminal's Ctrl-C, ``timeout``, a CI runner's
cancel) ends a run exactly like one to its main process: exit 128 + the signal, every started
case's files valid, one line on stderr and no traceback, and no process of the run left 5 s after
it exited (its helpers ignore the signal; the main process ends them). The same for
``python -m gsmpc.sweep`` on a real LocalCluster, also while the cluster starts; and its
``--scheduler`` fails in bounded time when the peer is not a Dask scheduler."""

import json
import os
import shutil
import signal
import socket
import socketserver
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rerun_util import verify

# The signal table's tool and these tests read a run's processes alike (a session started with
# ``start_new_session=True`` holds everything the command starts).
from tools.signal_matrix import LINGER, session_members, sweep_file, wait_for

#: The tests that read /proc (the processes of a run).
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def start(out, jobs, *extra):
    # long cases, so that the signal surely lands in the middle of the run
    # long cases (the longest allowed), so that the signal surely lands in the middle of a case,
    # however fast the machine
    cmd = [sys.executable, "-m", "gsmpc.sim", "--scenario", "gauss_xd20", "--out", str(out), "--duration", "3600",
           "--jobs", str(jobs), "--quiet", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def running_parts(out):
    """The MCAPs of the running cases: each case writes ``<case>.mcap.part`` in the staging
    folder from the moment its sinks begin, right before its first control step."""
    return list(out.glob(".gauss_xd20.*.tmp/*.mcap.part"))


def cases_begun(out, n):
    return lambda: len(running_parts(out)) >= n


def cases_with_rows(out, n):
    """``n`` cases are running: their ``.part`` files exist (a case's sinks begin right before its
    first control step, and a started case always records that step, gsmpc.study.loop). The MCAP
    writer keeps a case's rows until the case ends, so the file's size says nothing before."""
    return cases_begun(out, n)


@pytest.mark.parametrize("sig, jobs, times", [(signal.SIGINT, 1, 1), (signal.SIGINT, 2, 1), (signal.SIGTERM, 1, 1),
                                              (signal.SIGTERM, 2, 1), (signal.SIGHUP, 2, 1), (signal.SIGINT, 2, 2)])
def test_a_signal_leaves_every_file_readable(tmp_path, sig, jobs, times):
    out = tmp_path / "runs"
    proc = start(out, jobs, *([] if times > 1 else ["--no-figure"]))
    try:
        # generous: under load (two suites at once) the start-up alone can take seconds
        # every worker in the middle of a case, rows recorded, when the signal lands
        assert wait_for(cases_with_rows(out, jobs), 120), f"{jobs} case(s) did not get going"
        time.sleep(0.5)
        for _ in range(times):  # a second Ctrl-C while the files are being written changes nothing
            proc.send_signal(sig)
            time.sleep(0.2)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert_every_file_valid(out, figure=times > 1)


def assert_every_file_valid(out, figure=True, name="gauss_xd20"):
    """Every started case's MCAP (summary, /state rows) and CSV (the same rows), metrics.json
    (interrupted, the same cases), the .rrd (``rerun rrd verify``) and, with ``figure``, the PNG;
    no .part file or staging folder left."""
    d = out / name
    assert not list(out.rglob("*.part")) and not list(out.glob(".*.tmp")), list(out.rglob("*"))
    mcaps = sorted(d.glob("*.mcap"))
    assert mcaps, list(d.iterdir())
    for f in mcaps:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary() is not None
            n = sum(1 for _ in reader.iter_messages(topics=["/state"]))
        assert n > 0
        csv = f.with_suffix(".csv")
        assert csv.is_file() and len(csv.read_text().splitlines()) == n + 1  # the CSV has the same rows
    m = json.loads((d / "metrics.json").read_text())
    assert m["interrupted"] is True and set(m["cases"]) == {f.stem for f in mcaps}
    verify(d / f"{name}.rrd")
    if figure:
        assert (d / f"{name}.png").stat().st_size > 10_000


def _children(pid):
    """PIDs whose parent chain leads to ``pid`` (the fork server and its workers)."""
    kids, frontier = set(), {pid}
    procs = {}
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                with open(f"/proc/{p}/stat") as fh:
                    procs[int(p)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                pass
    while frontier:
        nxt = {c for c, parent in procs.items() if parent in frontier}
        kids |= nxt
        frontier = nxt
    return kids


@linux_only
def test_workers_stop_soon_after_the_parent_is_killed(tmp_path):
    out = tmp_path / "runs"
    proc = start(out, 2)
    try:
        assert wait_for(cases_begun(out, 2), 120), "2 cases did not start"
        workers = _children(proc.pid)
        assert workers, "no worker processes"
        proc.kill()  # SIGKILL: no handler runs in the parent
        proc.wait(timeout=10)

        def gone():
            return not any(os.path.exists(f"/proc/{w}") and "zombie" not in _state(w) for w in workers)

        assert wait_for(gone, 20), [(w, _state(w)) for w in workers if os.path.exists(f"/proc/{w}")]
    finally:
        if proc.poll() is None:
            proc.kill()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass


def _state(pid):
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("State:"):
                    return line.split(None, 1)[1].strip().lower()
    except OSError:
        return "gone"
    return ""


ROOT = Path(__file__).resolve().parents[2]


def finish(proc, timeout=120):
    """The exit code and stderr; then, 5 s after the exit, the processes of its session left
    (killed, so that a failing test leaves nothing behind)."""
    try:
        _, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    wait_for(lambda: not session_members(proc.pid), LINGER)
    left = session_members(proc.pid)
    for p in left:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass
    return proc.returncode, err, left


def signal_run(proc, sig, target):
    if target == "group":
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)


# -- python -m gsmpc.sim ------------------------------------------------------------------------

# The fast suite: the combination that lost every file (the background figure process died);
# SIGINT to the group with 2 jobs is test_under_timeout's.
SIM = [(signal.SIGTERM, 1, "group"),
       pytest.param(signal.SIGHUP, 2, "group", marks=pytest.mark.slow),
       pytest.param(signal.SIGINT, 1, "group", marks=pytest.mark.slow),
       pytest.param(signal.SIGINT, 2, "group", marks=pytest.mark.slow),
       pytest.param(signal.SIGTERM, 2, "group", marks=pytest.mark.slow),
       pytest.param(signal.SIGHUP, 1, "group", marks=pytest.mark.slow),
       pytest.param(signal.SIGHUP, 1, "main", marks=pytest.mark.slow)]


@linux_only
@pytest.mark.parametrize("sig, jobs, target", SIM)
def test_a_group_signal_ends_the_run_like_one_to_the_main_process(tmp_path, sig, jobs, target):
    out = tmp_path / "runs"
    proc = start(out, jobs)  # with the figure, written by the background process
    try:
        assert wait_for(cases_begun(out, jobs), 120), f"{jobs} case(s) did not get going"
        time.sleep(0.5)
        signal_run(proc, sig, target)
    finally:
        code, err, left = finish(proc)
    assert code == 128 + sig, err
    assert f"interrupted ({sig.name})" in err and "Traceback" not in err, err
    assert not left, f"processes of the run left {LINGER} s after it exited: {left}"
    assert_every_file_valid(out)


@linux_only
@pytest.mark.skipif(shutil.which("timeout") is None, reason="GNU timeout is not installed")
@pytest.mark.parametrize("preserve", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_under_timeout(tmp_path, preserve):
    """GNU ``timeout -s INT``: when the time is up (SIGALRM, sent here so that the cases have surely
    begun) it signals the command and then its own process group, i.e. the command's helpers
    too. The run stops cleanly; ``timeout`` exits 124, or with --preserve-status the run's 130."""
    out = tmp_path / "runs"
    cmd = [sys.executable, "-m", "gsmpc.sim", "--scenario", "gauss_xd20", "--out", str(out), "--duration", "3600",
           "--jobs", "2", "--quiet"]
    proc = subprocess.Popen(["timeout", *(["--preserve-status"] if preserve else []), "-s", "INT", "3600", *cmd],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert wait_for(cases_begun(out, 2), 120), "2 cases did not get going"
        time.sleep(0.5)
        proc.send_signal(signal.SIGALRM)  # timeout's own timer: "the time is up"
    finally:
        code, err, left = finish(proc)
    assert code == (128 + signal.SIGINT if preserve else 124), err
    assert "interrupted (SIGINT)" in err and "Traceback" not in err, err
    assert not left, left
    assert_every_file_valid(out)


# -- python -m gsmpc.sweep ----------------------------------------------------------------------

SWEEP = sweep_file("small", 100)


def start_sweep(tmp_path, *extra):
    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "gsmpc.sweep", str(spec), "--out", str(tmp_path / "out"),
                             "--batch", "1", "--flush", "0", "--quiet", *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def rows(root):
    import pyarrow.dataset as ds

    assert not list(root.rglob("*.tmp"))
    return ds.dataset(root, format="parquet", partitioning="hive", exclude_invalid_files=True).count_rows()


# In the slow suite: the fast suite's group signal to a sweep is the one while its cluster starts.
SWEEPS = [pytest.param(signal.SIGINT, 2, "group", marks=pytest.mark.slow),
          pytest.param(signal.SIGTERM, 1, "group", marks=pytest.mark.slow),
          pytest.param(signal.SIGHUP, 2, "group", marks=pytest.mark.slow),
          pytest.param(signal.SIGINT, 1, "main", marks=pytest.mark.slow)]


@linux_only
@pytest.mark.parametrize("sig, workers, target", SWEEPS)
def test_a_group_signal_stops_a_sweep_and_keeps_the_rows(tmp_path, sig, workers, target):
    pytest.importorskip("distributed")
    root = tmp_path / "out" / "small.parquet"
    proc = start_sweep(tmp_path, "--workers", str(workers))
    try:
        # a fresh run writes into its staging folder beside the dataset until it commits
        assert wait_for(lambda: list(root.parent.glob(".small.parquet.*.tmp/controller=*/part-*.parquet")), 120), \
            "no batch finished"
        signal_run(proc, sig, target)
    finally:
        code, err, left = finish(proc)
    assert code == 128 + sig, err
    assert "Traceback" not in err and err.count(f"{sig.name}: stopping") == 1, err
    assert not left, left
    assert 0 < rows(root) < 200


@linux_only
def test_ctrl_c_while_the_cluster_starts_and_workers_capped(tmp_path):
    """--workers above the cores is capped (one note), and a Ctrl-C to the group while the
    LocalCluster starts stops the command at once: 130, nothing left, the dataset untouched."""
    pytest.importorskip("distributed")
    root = tmp_path / "out" / "small.parquet"
    root.mkdir(parents=True)
    (root / "keep.txt").write_text("an earlier sweep")
    proc = start_sweep(tmp_path, "--workers", "1000")
    lines = []
    try:
        # the line printed right before the cluster starts
        for line in proc.stderr:
            lines.append(line)
            if "point(s) x" in line:
                break
        time.sleep(0.3)
        os.killpg(proc.pid, signal.SIGINT)
        t0 = time.monotonic()
        proc.wait(timeout=30)
        assert time.monotonic() - t0 < 15
    finally:
        code, err, left = finish(proc)
    err = "".join(lines) + err
    assert code == 128 + signal.SIGINT, err
    assert "Traceback" not in err and err.count("note: --workers 1000") == 1, err
    assert not left, left
    assert (root / "keep.txt").is_file()


class _Http(BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(200)
        self.end_headers()

    def log_message(self, *args):
        pass


class _Garbage(socketserver.BaseRequestHandler):
    def handle(self):
        try:
            self.request.sendall(os.urandom(4096))
            time.sleep(20)
        except OSError:
            pass


@linux_only
@pytest.mark.parametrize("kind", ["http", "garbage", pytest.param("closed", marks=pytest.mark.slow)])
def test_a_scheduler_that_is_not_dask_fails_in_bounded_time(tmp_path, kind):
    pytest.importorskip("distributed")
    from gsmpc.sweep.engine import SCHEDULER_TIMEOUT

    server = None
    if kind == "http":
        server = ThreadingHTTPServer(("127.0.0.1", 0), _Http)
    elif kind == "garbage":
        server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), _Garbage)
        server.daemon_threads = True
    if server is not None:
        threading.Thread(target=server.serve_forever, daemon=True).start()
        port = server.server_address[1]
    else:
        with socket.socket() as s:  # a port nothing listens on
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
    root = tmp_path / "out" / "small.parquet"
    root.mkdir(parents=True)
    (root / "keep.txt").write_text("an earlier sweep")
    t0 = time.monotonic()
    proc = start_sweep(tmp_path, "--scheduler", f"tcp://127.0.0.1:{port}")
    try:
        proc.wait(timeout=60)
        took = time.monotonic() - t0
        code, err, left = finish(proc)
    finally:
        if server is not None:
            server.shutdown()
            server.server_close()
    assert took < 15 and SCHEDULER_TIMEOUT <= 15, took
    assert code == 1, err
    errors = [ln for ln in err.splitlines() if "error" in ln]
    assert len(errors) == 1 and "--scheduler" in errors[0] and "Traceback" not in err, err
    assert not left, left
    assert (root / "keep.txt").is_file(), "the dataset was touched before the cluster answered"


@linux_only
@pytest.mark.slow  # ORPHAN_GRACE of waiting
def test_a_helper_ignores_stop_signals_but_not_its_parents_terminate():
    """The background process (as every helper): SIGINT, SIGTERM and SIGHUP from elsewhere (here
    a `kill` process, as a group signal from a terminal) leave it running; a SIGTERM from the
    run's main process itself (``Process.terminate``) ends it within ORPHAN_GRACE."""
    from gsmpc.study.pool import ORPHAN_GRACE, background_worker

    ex = background_worker()
    try:
        assert ex.submit(os.getpid).result(timeout=60) != os.getpid()
        (proc,) = ex._processes.values()
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            subprocess.run(["kill", f"-{sig.name[3:]}", str(proc.pid)], check=True)
        time.sleep(0.5)
        assert proc.is_alive() and ex.submit(int, "7").result(timeout=10) == 7
        t0 = time.monotonic()
        proc.terminate()
        proc.join(ORPHAN_GRACE + 5)
        assert not proc.is_alive() and time.monotonic() - t0 < ORPHAN_GRACE + 2
    finally:
        ex.shutdown(wait=False, cancel_futures=True)
