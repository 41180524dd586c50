"""Signals: SIGINT, SIGTERM and SIGHUP to a running sim are a clean stop (every file readable under
its final name, no .part left, exit 128 + signal), and workers never outlive a killed parent."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from rerun_util import verify


def wait_for(pred, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.05)
    return False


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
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
