"""The command line `python -m gsmpc.sweep` (sweep/cli.py): its options and their checks, the exit
status of each way a sweep ends (0 done, 2 bad input, 1 a failure, 128 + N a signal), what it
prints (the plan, the progress, the summary), and `plot`.

Most exits come before any cluster (a bad option or file, a held lock, another sweep's dataset, a
scheduler that does not answer). One sweep runs to its end on the command's own LocalCluster
(``done``, once for the module); one is stopped by SIGTERM in a real process."""

import contextlib
import io
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")

from gsmpc.sweep import cli, dataset  # noqa: E402
from gsmpc.sweep.cli import build_parser, build_plot_parser, main  # noqa: E402
from gsmpc.sweep.engine import SweepResult  # noqa: E402
from gsmpc.sweep.spec import load_sweep, shipped_sweeps  # noqa: E402
from sweep_util import SMALL  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

ONE = """
[sweep]
name = "one"
scenario = "pulse_xd1"
case = "A"
controllers = ["gsmpc"]
set = { duration = 0.5 }

[[sweep.axis]]
key = "initial.theta"
values = [0.0, 1.2]
"""


def write(tmp_path, text=ONE, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


class Flushed(io.StringIO):
    """A stream that keeps what it held at its last flush, and each line that more output followed
    before a flush (``late``: a line not flushed as it was written)."""

    flushed = ""
    late: tuple = ()

    def write(self, s):
        pending = self.getvalue()[len(self.flushed):]
        if pending.endswith("\n"):  # a whole line, then more output without a flush
            self.late = (*self.late, pending)
        return super().write(s)

    def flush(self):
        self.flushed = self.getvalue()


class CapFlush:
    """capsys's readouterr, and what the command wrote on stderr was flushed as it was written
    (each line is seen at once through a pipe or in a log file while a sweep runs)."""

    def __init__(self, monkeypatch):
        self.monkeypatch = monkeypatch
        self.out, self.err = io.StringIO(), Flushed()

    def start(self):
        """In the test's body: pytest sets its own streams again for the call."""
        self.monkeypatch.setattr(sys, "stdout", self.out)
        self.monkeypatch.setattr(sys, "stderr", self.err)

    def readouterr(self):
        err, out = self.err.getvalue(), self.out.getvalue()
        assert self.err.flushed == err, "a line on stderr was not flushed"
        assert self.err.late == (), f"lines on stderr not flushed before the next: {self.err.late}"
        for s in (self.out, self.err):
            s.seek(0)
            s.truncate()
        self.err.flushed = ""
        self.err.late = ()
        return type("Captured", (), {"out": out, "err": err})


@pytest.fixture
def capflush(monkeypatch):
    return CapFlush(monkeypatch)


def errors(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("gsmpc.sweep: error: ")]


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """ONE run to its end through the command, on its own LocalCluster of one worker: (exit
    status, stderr, the dataset, the spec)."""
    tmp = tmp_path_factory.mktemp("done")
    spec = write(tmp)
    err = Flushed()
    with contextlib.redirect_stderr(err):
        code = main([str(spec), "--out", str(tmp / "out"), "--workers", "1", "--quiet"])
    assert err.flushed == err.getvalue(), "a line on stderr was not flushed"
    assert err.late == (), f"lines on stderr not flushed before the next: {err.late}"
    return code, err.getvalue(), dataset.dataset_path(tmp / "out", "one"), load_sweep(spec)


# -- a sweep to its end ---------------------------------------------------------------------------

def test_a_sweep_exits_0_and_says_what_it_did(done):
    code, err, root, spec = done
    assert code == 0, err
    lines = err.splitlines()
    assert lines[0] == "gsmpc.sweep: one: 2 point(s) x 1 controller(s) (gsmpc) on pulse_xd1 case A"
    assert lines[1].startswith("gsmpc.sweep: 1 worker(s) at tcp://127.0.0.1:") and "; dashboard: " in lines[1]
    assert lines[2] == "gsmpc.sweep: 2 run(s) in 2 batch(es)"
    assert lines[3].startswith("gsmpc.sweep: 2 row(s) written in ") and lines[3].endswith(f" s -> {root}")
    rows = dataset.read_table(root).to_pylist()
    fell, passed = sum(r["fell"] for r in rows), sum(r["passed"] for r in rows)
    assert lines[4] == f"       gsmpc: 2 rows, {fell} fell, {passed} passed the study's criteria"
    assert len(lines) == 5  # --quiet: no progress lines
    assert dataset.read_meta(root)["workers"] == 1 and dataset.read_meta(root)["complete"] is True


def test_resume_with_every_row_there_runs_nothing(done, tmp_path, capflush):
    capflush.start()
    _, _, root, _ = done
    import shutil

    out = tmp_path / "out"
    shutil.copytree(root, out / "one.parquet")
    spec = write(tmp_path)
    with dataset.writer_lock(out / "one.parquet"):  # held: refused before any cluster
        assert main([str(spec), "--out", str(out), "--resume", "--quiet"]) == 1
    capflush.readouterr()
    # --resume with every row there: nothing to run
    assert main([str(spec), "--out", str(out), "--resume", "--workers", "1", "--quiet"]) == 0
    err = capflush.readouterr().err
    assert "gsmpc.sweep: 0 run(s) in 0 batch(es), 2 already done" in err
    assert "gsmpc.sweep: 0 row(s) written, 2 kept from before in " in err


# -- exit 2: bad input, before anything runs --------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--workers", "-3"], "--workers must be >= 1, got -3"),
    (["--batch", "0"], "--batch must be >= 1, got 0"),
    (["--flush", "-1"], "--flush must be >= 0 seconds, got -1.0"),
    (["--flush", "nan"], "--flush must be >= 0 seconds, got nan"),
    (["--scheduler", "127.0.0.1:8786"], "--scheduler must be an address such as tcp://HOST:8786, got '127.0.0.1:8786'"),
])
def test_a_bad_option_exits_2_naming_it(tmp_path, capflush, args, message):
    capflush.start()
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "out"), *args]) == 2
    err = capflush.readouterr().err
    assert errors(err) == [f"gsmpc.sweep: error: {message}"], err
    assert not (tmp_path / "out").exists()


def test_the_edges_of_the_options_are_accepted(tmp_path, capflush):
    capflush.start()
    spec = write(tmp_path)
    with dataset.writer_lock(dataset.dataset_path(tmp_path / "out", "one")):  # stops each before a cluster
        for args in (["--workers", "1"], ["--batch", "1"], ["--flush", "0"], ["--scheduler", "tcp://h:1"]):
            code = main([str(spec), "--out", str(tmp_path / "out"), "--quiet", *args])
            err = capflush.readouterr().err
            assert "is being written by another sweep" in err or "--scheduler:" in err, (args, err)
            assert code == 1, (args, err)


def test_a_bad_sweep_file_exits_2_with_its_message(tmp_path, capflush):
    capflush.start()
    assert main([str(write(tmp_path, ONE.replace('case = "A"', 'case = "E"')))]) == 2
    assert errors(capflush.readouterr().err) == [
        f"gsmpc.sweep: error: {tmp_path / 's.toml'}: sweep.case must be one of A, B, C, D, got 'E'"]
    assert main([str(tmp_path / "nope.toml")]) == 2
    assert errors(capflush.readouterr().err) == [
        f"gsmpc.sweep: error: {tmp_path / 'nope.toml'}: cannot read the sweep file (No such file or directory); "
        f"shipped sweeps: {', '.join(shipped_sweeps())}"]


def test_resume_into_another_sweeps_dataset_exits_2(tmp_path, capflush):
    capflush.start()
    root = dataset.dataset_path(tmp_path / "out", "one")
    dataset.write_meta(root, {"name": "one"})
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "out"), "--resume"]) == 2
    (line,) = errors(capflush.readouterr().err)
    assert line.startswith(f"gsmpc.sweep: error: {root} was written by an older gsmpc")


def test_without_the_sweep_extra_exits_2_naming_it(tmp_path, capflush, monkeypatch):
    capflush.start()
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if it were not installed
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "out")]) == 2
    assert errors(capflush.readouterr().err) == [
        'gsmpc.sweep: error: pyarrow is missing: install the sweep extra, pip install ".[sweep]"']


# -- exit 1: the input is fine, running or writing failed ---------------------------------------------

def test_a_dataset_being_written_exits_1(tmp_path, capflush):
    capflush.start()
    root = dataset.dataset_path(tmp_path / "out", "one")
    with dataset.writer_lock(root):
        t0 = time.monotonic()
        code = main([str(write(tmp_path)), "--out", str(tmp_path / "out"), "--quiet"])
    err = capflush.readouterr().err
    assert code == 1 and time.monotonic() - t0 < 5
    assert errors(err) == [f"gsmpc.sweep: error: {root} is being written by another sweep (pid {os.getpid()}); one "
                           "sweep at a time per dataset: wait for it to end, or give another --out"]
    assert "Traceback" not in err


def test_a_scheduler_that_does_not_answer_exits_1(tmp_path, capflush):
    capflush.start()
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:1"]) == 1
    (line,) = errors(capflush.readouterr().err)
    assert line.startswith("gsmpc.sweep: error: --scheduler: tcp://127.0.0.1:1 is not a Dask scheduler that answers")


def test_an_out_that_cannot_be_written_exits_1(tmp_path, capflush):
    capflush.start()
    (tmp_path / "file").write_text("not a folder")
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "file" / "out"), "--quiet"]) == 1
    (line,) = errors(capflush.readouterr().err)
    assert line.startswith("gsmpc.sweep: error: ") and "file" in line


def test_more_workers_than_cores_are_capped_and_said(tmp_path, capflush):
    capflush.start()
    cpus = os.cpu_count() or 1
    spec = write(tmp_path)
    with dataset.writer_lock(dataset.dataset_path(tmp_path / "out", "one")):  # stops it before a cluster
        assert main([str(spec), "--out", str(tmp_path / "out"), "--workers", str(cpus + 5), "--quiet"]) == 1
        err = capflush.readouterr().err
        assert (f"gsmpc.sweep: note: --workers {cpus + 5} is more than the {cpus} cores here: using {cpus}"
                in err.splitlines())
        assert main([str(spec), "--out", str(tmp_path / "out"), "--workers", str(cpus), "--quiet"]) == 1
        assert "note:" not in capflush.readouterr().err
        # an existing cluster's workers are not this machine's cores: no cap
        main([str(spec), "--out", str(tmp_path / "out"), "--workers", str(cpus + 5), "--scheduler",
              "tcp://127.0.0.1:1", "--quiet"])
        assert "note:" not in capflush.readouterr().err


# -- what reaches the engine (its run_sweep replaced: no cluster) ------------------------------------

@pytest.fixture
def engine_calls(monkeypatch):
    """run_sweep replaced by one that records its arguments and returns a result of 2 rows (or
    raises ``calls.raises``)."""
    from gsmpc.sweep import engine

    calls = []

    def record(spec, out, scheduler, workers, resume, stop, on_start, on_batch, batch, flush_seconds):
        calls.append({"spec": spec, "out": out, "scheduler": scheduler, "workers": workers, "resume": resume,
                      "stop": stop, "on_start": on_start, "on_batch": on_batch, "batch": batch,
                      "flush": flush_seconds})
        if getattr(record, "raises", None) is not None:
            raise record.raises
        return SweepResult(dataset.dataset_path(out, spec.name), written=2, total=2, wall=0.5,
                           stopped=getattr(record, "stopped", False))

    monkeypatch.setattr(engine, "run_sweep", record)
    record.calls = calls
    return record


def test_the_options_reach_the_engine(tmp_path, capflush, engine_calls):
    capflush.start()
    spec = write(tmp_path)
    assert main([str(spec), "--out", str(tmp_path / "o"), "--workers", "1", "--resume", "--batch", "3",
                 "--flush", "2.5", "--quiet"]) == 0
    assert main([str(spec), "--scheduler", "tcp://h:1", "--workers", str((os.cpu_count() or 1) + 3)]) == 0
    from gsmpc.study.loop import StopToken
    from gsmpc.sweep.engine import FLUSH_SECONDS

    given, default = engine_calls.calls
    assert given["spec"] == load_sweep(spec) and given["out"] == tmp_path / "o"
    assert (given["scheduler"], given["workers"], given["resume"], given["batch"], given["flush"]) == (
        None, 1, True, 3, 2.5)
    assert (default["out"], default["scheduler"], default["workers"], default["resume"], default["batch"],
            default["flush"]) == (Path("runs") / "sweeps", "tcp://h:1", (os.cpu_count() or 1) + 3, False, None,
                                  FLUSH_SECONDS)
    for call, quiet in ((given, True), (default, False)):
        assert isinstance(call["stop"], StopToken) and not call["stop"].is_set()
        progress = call["on_start"].__self__
        assert isinstance(progress, cli._Progress) and progress.quiet is quiet
        assert call["on_start"].__func__ is cli._Progress.start
        assert call["on_batch"].__self__ is progress and call["on_batch"].__func__ is cli._Progress.update
    assert given["stop"] is not default["stop"]
    err = capflush.readouterr().err.splitlines()
    assert err[0] == "gsmpc.sweep: one: 2 point(s) x 1 controller(s) (gsmpc) on pulse_xd1 case A"
    assert err[1] == f"gsmpc.sweep: 2 row(s) written in 0.5 s -> {dataset.dataset_path(tmp_path / 'o', 'one')}"


def test_a_big_sweep_says_how_its_points_are_built(tmp_path, capflush, engine_calls, monkeypatch):
    """From PROGRESS_POINTS points on, building them is said every tenth (here from 2 points)."""
    from gsmpc.sweep import spec

    capflush.start()
    monkeypatch.setattr(spec, "PROGRESS_POINTS", 2)
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    built = [ln.split(" (")[0] for ln in capflush.readouterr().err.splitlines() if "building the points" in ln]
    assert built == ["gsmpc.sweep: building the points: 0/2", "gsmpc.sweep: building the points: 1/2"]


def test_where_the_cores_are_unknown_one_is_assumed(tmp_path, capflush, engine_calls, monkeypatch):
    capflush.start()
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "o"), "--workers", "2", "--quiet"]) == 0
    assert ("gsmpc.sweep: note: --workers 2 is more than the 1 cores here: using 1"
            in capflush.readouterr().err.splitlines())
    assert engine_calls.calls[0]["workers"] == 1


def test_the_plan_names_every_controller(tmp_path, capflush, engine_calls):
    capflush.start()
    assert main([str(write(tmp_path, SMALL)), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert capflush.readouterr().err.splitlines()[0] == (
        "gsmpc.sweep: small: 6 point(s) x 2 controller(s) (gsmpc, single) on pulse_xd1 case A")


def test_a_run_stopped_without_a_signal_here_exits_130(tmp_path, capflush, engine_calls):
    """A run that says it was stopped (a KeyboardInterrupt in a helper) but no signal reached the
    command: 128 + SIGINT."""
    capflush.start()
    engine_calls.stopped = True
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "o"), "--quiet"]) == 128 + signal.SIGINT


@pytest.mark.parametrize("error, code, message", [
    (OSError("disk full"), 1, "disk full"),
    (dataset.DatasetMismatch("another sweep"), 2, "another sweep"),
    (dataset.DatasetBusy("held"), 1, "held"),
])
def test_each_failure_of_the_engine_exits_with_its_status_and_stops_the_bar(tmp_path, monkeypatch, engine_calls,
                                                                           error, code, message):
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bars = []
    real_start = cli._Progress.start

    def start(self, info):
        real_start(self, info)
        bars.append(self.bar)

    monkeypatch.setattr(cli._Progress, "start", start)

    def failing(*args):
        engine_calls(*args)
        args[6]({"workers": 1, "scheduler": "tcp://h:1", "dashboard": None, "todo": 2, "batches": 1, "skipped": 0})
        raise error

    from gsmpc.sweep import engine

    monkeypatch.setattr(engine, "run_sweep", failing)
    assert main([str(write(tmp_path)), "--out", str(tmp_path / "o")]) == code
    (bar,) = bars
    assert bar is not None and not bar.live.is_started  # stopped: the terminal's cursor is back
    assert f"gsmpc.sweep: error: {message}\n" in term.getvalue()


# -- 128 + N: a signal ---------------------------------------------------------------------------------

def test_a_signal_stops_the_sweep_with_128_plus_its_number(tmp_path, capflush):
    """SIGTERM as soon as the command handles the signals (before its cluster starts): the sweep
    stops, nothing is written, the exit status is 143."""
    capflush.start()
    def send_when_handled():
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:
            handler = signal.getsignal(signal.SIGTERM)
            if getattr(handler, "__self__", None).__class__.__name__ == "StopOnSignals":
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(0.0005)

    before = signal.getsignal(signal.SIGTERM)
    t = threading.Thread(target=send_when_handled, daemon=True)
    t.start()
    code = main([str(write(tmp_path)), "--out", str(tmp_path / "out"), "--quiet"])
    t.join(5)
    err = capflush.readouterr().err
    assert code == 128 + signal.SIGTERM, err
    assert "gsmpc.sweep: SIGTERM: stopping; the finished rows are kept (--resume runs the rest)" in err
    assert "gsmpc.sweep: 0 row(s) written in " in err and err.rstrip().endswith("(the dataset is as it was)")
    assert not dataset.dataset_path(tmp_path / "out", "one").exists()
    assert signal.getsignal(signal.SIGTERM) == before  # the command's handlers are gone


def test_a_second_signal_ends_the_wait_for_workers(tmp_path, capflush):
    """The first SIGTERM asks the sweep to stop, but it waits for workers that never come (an
    existing scheduler without any): the second one ends the wait; exit 143, nothing written."""
    import logging

    from distributed import LocalCluster

    capflush.start()
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None, silence_logs=logging.ERROR) as empty:
        def twice():
            time.sleep(1.0)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.5)
            os.kill(os.getpid(), signal.SIGTERM)

        t = threading.Thread(target=twice, daemon=True)
        t.start()
        t0 = time.monotonic()
        code = main([str(write(tmp_path)), "--out", str(tmp_path / "out"), "--scheduler", empty.scheduler_address,
                     "--workers", "1", "--quiet"])
        t.join(5)
    err = capflush.readouterr().err
    assert code == 128 + signal.SIGTERM and time.monotonic() - t0 < 20, err
    assert err.count("SIGTERM: stopping") == 1 and "Traceback" not in err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".one.parquet.lock"]  # no dataset, no stage


def test_sigterm_exits_128_plus_15_and_keeps_the_rows(tmp_path):
    # Many 1 s runs, one per task, so that SIGTERM lands in the middle of the sweep.
    text = ONE.replace("values = [0.0, 1.2]", "grid = { start = -0.3, stop = 0.3, num = 60 }") \
        .replace("duration = 0.5", "duration = 1.0")
    spec = write(tmp_path, text)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "gsmpc.sweep", str(spec), "--out", str(out), "--workers", "2",
                             "--batch", "1", "--flush", "0", "--quiet"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    root = dataset.dataset_path(out, "one")
    try:
        t0 = time.monotonic()
        # a fresh run writes into its staging folder beside the dataset until it commits
        while not list(out.glob(".one.parquet.*.tmp/controller=*/part-*.parquet")) and time.monotonic() - t0 < 120:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err, err
    n = len(dataset.read_table(root))
    assert 0 < n < 60, err
    assert f"gsmpc.sweep: {n} row(s) written in " in err and "(incomplete: --resume runs the rest)" in err
    assert not list(root.rglob("*.tmp"))


# -- what it prints -----------------------------------------------------------------------------------

INFO = {"workers": 2, "scheduler": "tcp://h:1", "dashboard": "http://h:2/status", "todo": 20, "batches": 5,
        "skipped": 0}


def test_the_start_is_two_lines(capflush):
    capflush.start()
    p = cli._Progress(quiet=True)
    p.start(INFO)
    assert capflush.readouterr().err.splitlines() == [
        "gsmpc.sweep: 2 worker(s) at tcp://h:1; dashboard: http://h:2/status",
        "gsmpc.sweep: 20 run(s) in 5 batch(es)"]
    p.start({**INFO, "dashboard": None, "skipped": 7})
    assert capflush.readouterr().err.splitlines() == [
        "gsmpc.sweep: 2 worker(s) at tcp://h:1; dashboard: none (pip install bokeh to serve it)",
        "gsmpc.sweep: 20 run(s) in 5 batch(es), 7 already done"]
    p.update(20, 20)
    p.stop()
    assert capflush.readouterr().err == ""  # quiet: no progress


def test_progress_off_a_terminal_is_a_line_per_tenth(capflush):
    capflush.start()
    p = cli._Progress(quiet=False)
    p.start(INFO)
    capflush.readouterr()
    for done in (1, 2, 3, 9, 10, 20):
        p.update(done, 20)
    lines = capflush.readouterr().err.splitlines()
    assert [ln.split(" (")[0] for ln in lines] == ["gsmpc.sweep: 2/20 runs", "gsmpc.sweep: 9/20 runs",
                                                    "gsmpc.sweep: 10/20 runs", "gsmpc.sweep: 20/20 runs"]
    assert all(ln.endswith(" s)") for ln in lines)
    p.update(20, 20)
    p.update(0, 0)  # nothing to do: no line, no division by zero
    assert capflush.readouterr().err == ""
    q = cli._Progress(quiet=False)
    q.update(3, 3)  # 100 % at once: one line
    assert capflush.readouterr().err.startswith("gsmpc.sweep: 3/3 runs (")
    assert q.next_pct == 110
    p.stop()


def test_progress_lines_come_at_each_tenth_exactly(capflush):
    """Of 101 runs, 10 are 9.9 %: no line; 20 are 19.8 %, past the first tenth: a line, and the
    next is due at 20 %, which 21 runs (20.8 %) pass."""
    capflush.start()
    p = cli._Progress(quiet=False)
    for done in (10, 20, 21):
        p.update(done, 101)
    lines = capflush.readouterr().err.splitlines()
    assert [ln.split(" (")[0] for ln in lines] == ["gsmpc.sweep: 20/101 runs", "gsmpc.sweep: 21/101 runs"]
    assert p.next_pct == 30


def test_progress_lines_say_the_time_since_the_start(capflush):
    capflush.start()
    p = cli._Progress(quiet=False)
    p.t0 = time.perf_counter() - 42.2  # started 42 s ago
    p.update(5, 10)
    assert capflush.readouterr().err == "gsmpc.sweep: 5/10 runs (42 s)\n"


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_on_a_terminal_is_a_bar(monkeypatch):
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    p = cli._Progress(quiet=False)
    p.start(INFO)
    assert p.bar is not None and p.bar.tasks[0].total == 20
    p.update(5, 20)
    assert p.bar.tasks[0].completed == 5
    p.update(20, 20)
    p.stop()
    assert p.bar.tasks[0].completed == 20 and p.bar.finished
    text = term.getvalue()
    assert "gsmpc.sweep: 20 run(s) in 5 batch(es)" in text and "gsmpc.sweep: 5/20 runs" not in text  # a bar, not lines
    import re

    plain = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text)
    last = plain.rstrip("\n").split("\r")[-1]
    # its description, the bar, done/total, the time elapsed and the time left; kept when it ends
    assert re.fullmatch(r"runs ━+ 20/20 \d+:\d\d:\d\d \d+:\d\d:\d\d", last), repr(last)
    assert text.endswith("\n\x1b[?25h")
    quiet = cli._Progress(quiet=True)
    quiet.start(INFO)
    assert quiet.bar is None
    quiet.stop()


def result(tmp_path, **kw):
    return SweepResult(tmp_path / "out" / "s.parquet", **kw)


def test_the_summary_of_each_ending(tmp_path):
    assert cli._summary(result(tmp_path, written=3, wall=1.25)) == (
        f"gsmpc.sweep: 3 row(s) written in 1.2 s -> {tmp_path / 'out' / 's.parquet'}")
    assert cli._summary(result(tmp_path, written=3, skipped=4, wall=2.0)).startswith(
        "gsmpc.sweep: 3 row(s) written, 4 kept from before in 2.0 s -> ")
    assert cli._summary(result(tmp_path, stopped=True, wall=0.0)).endswith(" (the dataset is as it was)")
    assert cli._summary(result(tmp_path, written=1, stopped=True)).endswith(" (incomplete: --resume runs the rest)")
    assert cli._summary(result(tmp_path, skipped=2, stopped=True)).endswith(" (the dataset is as it was)")


def test_the_summary_counts_the_rows_of_each_controller(tmp_path):
    root = tmp_path / "out" / "s.parquet"
    metrics = {k: (False if t == "bool" else "none" if t == "string" else math.nan)
               for k, (t, _, _) in dataset.METRICS.items()}
    dataset.write_part(root, "gsmpc", [{**metrics, "seed": 0, "passed": True}, {**metrics, "seed": 1, "fell": True}],
                       {"seed": "int64"})
    dataset.write_part(root, "single", [{**metrics, "seed": 0, "fell": True}], {"seed": "int64"})
    dataset.write_part(root, "gsmpc", [{**metrics, "seed": 2, "passed": True}], {"seed": "int64"})
    lines = cli._summary(result(tmp_path, written=4, wall=3.0)).splitlines()
    assert lines[1:] == ["       gsmpc: 3 rows, 1 fell, 2 passed the study's criteria",
                         "      single: 1 rows, 1 fell, 0 passed the study's criteria"]


def test_building_the_points_is_said(capflush, monkeypatch):
    capflush.start()
    cli._building_points(2000, 20000)
    line = capflush.readouterr().err
    assert line.startswith("gsmpc.sweep: building the points: 2000/20000 (") and line.endswith(" s)\n")
    monkeypatch.setattr(cli, "_T_START", time.perf_counter() - 42.2)  # the command started 42 s ago
    cli._building_points(3000, 20000)
    assert capflush.readouterr().err == "gsmpc.sweep: building the points: 3000/20000 (42 s)\n"


# -- the parsers ------------------------------------------------------------------------------------

def test_the_options_and_their_defaults():
    a = build_parser().parse_args(["s.toml"])
    assert (a.spec, a.out, a.scheduler, a.workers, a.resume, a.batch, a.flush, a.quiet) == (
        "s.toml", Path("runs") / "sweeps", None, None, False, None, None, False)
    assert cli.DEFAULT_OUT == Path("runs/sweeps")
    a = build_parser().parse_args(["s.toml", "--out", "o", "--scheduler", "tcp://h:1", "--workers", "3", "--resume",
                                   "--batch", "7", "--flush", "2.5", "--quiet"])
    assert (a.out, a.scheduler, a.workers, a.resume, a.batch, a.flush, a.quiet) == (
        Path("o"), "tcp://h:1", 3, True, 7, 2.5, True)
    p = build_plot_parser().parse_args(["r.parquet"])
    assert (p.results, p.x, p.y, p.kind, p.out) == (Path("r.parquet"), None, None, "auto", None)
    p = build_plot_parser().parse_args(["r.parquet", "--x", "a", "--y", "b", "--kind", "roa", "--out", "d"])
    assert (p.x, p.y, p.kind, p.out) == ("a", "b", "roa", Path("d"))
    with pytest.raises(SystemExit) as e:
        build_plot_parser().parse_args(["r.parquet", "--kind", "pie"])
    assert e.value.code == 2


def helps(parser):
    return {a.option_strings[0] if a.option_strings else a.dest: (a.help, a.metavar)
            for a in parser._actions if a.dest != "help"}


def test_the_help_says_what_docs_robustness_says():
    p = build_parser()
    assert p.prog == "python -m gsmpc.sweep"
    assert p.description == ("Run a sweep file: every (controller, point) as one closed-loop run on Dask; the rows go "
                             "to OUT/NAME.parquet. `python -m gsmpc.sweep plot RESULTS` draws its figures.")
    assert p.epilog == f"shipped sweeps (give the name instead of a file): {', '.join(shipped_sweeps())}"
    assert helps(p) == {
        "spec": ("the sweep file (keys: docs/robustness.md), or a shipped name", "SPEC.toml"),
        "--out": ("output folder (default runs/sweeps)", None),
        "--scheduler": ("run on this existing Dask cluster (default: a LocalCluster started and stopped here)",
                        "tcp://HOST:8786"),
        "--workers": ("LocalCluster worker processes (default and at most: one per core); with --scheduler, wait for "
                      "N workers", "N"),
        "--resume": ("keep the rows already in the dataset and run the rest", None),
        "--batch": ("runs per task (default: sized to ~4 s of compute)", "N"),
        "--flush": ("write the finished rows every S seconds (default 10; 0: after every batch)", "S"),
        "--quiet": ("no progress bar", None),
    }
    q = build_plot_parser()
    assert q.prog == "python -m gsmpc.sweep plot"
    assert q.description == "Figures of a sweep's Parquet dataset (PNG, matplotlib Agg)."
    assert helps(q) == {
        "results": ("a sweep's dataset, OUT/NAME.parquet", "RESULTS"),
        "--x": ("axis on x (default: the first axis)", "KEY"),
        "--y": ("axis on y (default: the second axis)", "KEY"),
        "--kind": ("auto: roa for initial.theta x initial.theta_dot, heatmap for two axes, cdf for a seed axis, line "
                   "(metrics against the axis) for another single axis", None),
        "--out": ("folder of the PNGs (default: beside RESULTS)", "DIR"),
    }
    assert [a.choices for a in q._actions if a.dest == "kind"] == [("auto", "heatmap", "roa", "cdf", "line")]


# -- plot -----------------------------------------------------------------------------------------------

def test_plot_prints_the_figures_it_wrote(done, tmp_path, capflush):
    capflush.start()
    _, _, root, _ = done
    assert main(["plot", str(root), "--kind", "line", "--out", str(tmp_path)]) == 0
    assert capflush.readouterr().out == f"{tmp_path / 'one-line.png'}\n"
    assert (tmp_path / "one-line.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_refuses_a_bad_axis_or_dataset_with_exit_2(done, tmp_path, capflush):
    capflush.start()
    _, _, root, _ = done
    assert main(["plot", str(root), "--kind", "line", "--x", "plant.M"]) == 2
    assert errors(capflush.readouterr().err) == [
        "gsmpc.sweep: error: 'plant.M' is not an axis of one; axes: initial.theta"]
    assert main(["plot", str(tmp_path / "none.parquet")]) == 2
    assert errors(capflush.readouterr().err) == [
        f"gsmpc.sweep: error: {tmp_path / 'none.parquet'}: no such sweep dataset (a folder OUT/NAME.parquet)"]


def test_plot_passes_both_axes_on(tmp_path, capflush):
    """A dataset of two axes (written here, no cluster): --x and --y reach the figure; a --y that
    is not an axis is refused by name."""
    capflush.start()
    root = dataset.dataset_path(tmp_path / "out", "two")
    metrics = {k: (False if t == "bool" else "none" if t == "string" else 1.0)
               for k, (t, _, _) in dataset.METRICS.items()}
    axes = {"plant.M": "float64", "plant.m": "float64"}
    dataset.write_part(root, "gsmpc", [{**metrics, "plant.M": M, "plant.m": m} for M in (1.0, 2.0) for m in (0.5, 1.0)],
                       axes)
    dataset.write_meta(root, {"name": "two", "axes": axes, "controllers": ["gsmpc"]})
    assert main(["plot", str(root), "--kind", "heatmap", "--x", "plant.m", "--y", "nope"]) == 2
    assert errors(capflush.readouterr().err) == [
        f"gsmpc.sweep: error: --y 'nope' is not an axis of {root}; axes: plant.M, plant.m"]
    assert main(["plot", str(root), "--kind", "heatmap", "--x", "plant.m", "--y", "plant.M", "--out",
                 str(tmp_path)]) == 0
    assert capflush.readouterr().out == f"{tmp_path / 'two-heatmap.png'}\n"


def test_main_reads_sys_argv_by_default(tmp_path, capflush, monkeypatch):
    capflush.start()
    monkeypatch.setattr(sys, "argv", ["gsmpc.sweep", "plot", str(tmp_path / "none.parquet")])
    assert main() == 2
    assert "no such sweep dataset" in capflush.readouterr().err
    monkeypatch.setattr(sys, "argv", ["gsmpc.sweep", str(tmp_path / "nope.toml")])
    assert main() == 2
    assert "cannot read the sweep file" in capflush.readouterr().err
