"""A sweep's dataset is never lost, mixed or duplicated.

- One writer at a time: a second sweep into the same dataset is refused at once (exit 1, the pid
  named), also two real `python -m gsmpc.sweep` at once; each row key is then there exactly once.
- A run that fails leaves the previous dataset byte for byte: a bad `--scheduler` (before any
  work) and a run-time failure (a task that raises: ``run_sweep`` in-process on a LocalCluster,
  with a spec whose last point's scenario lacks the sweep's case, so that ``run_case`` raises on
  the worker after the first batches were written to the staging folder).
- `--resume` goes on only in the same sweep: other points, controllers, base scenario contents,
  settings, case or plant are refused (exit 2) naming what differs; so are a dataset of an older
  version (no fingerprint) and one with a row twice.
- A stopped fresh run is committed as a partial dataset marked incomplete, and `--resume`
  completes it with no row twice.

Every sweep here is tiny (0.5 s runs); the refusals are checked before any cluster starts.
"""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")

from gsmpc.study.loop import StopToken  # noqa: E402
from gsmpc.sweep import dataset  # noqa: E402
from gsmpc.sweep.cli import main  # noqa: E402
from gsmpc.sweep.engine import run_sweep  # noqa: E402
from gsmpc.sweep.spec import load_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

BASE = """
[[scenario]]
name = "base"
x_d = 1.0
"""

SPEC = """
[sweep]
name = "ds"
scenario = "base"
scenario_file = "base.toml"
case = "A"
controllers = ["gsmpc", "single"]
set = { duration = 0.5 }

[[sweep.axis]]
key = "seed"
grid = { start = 0, stop = 5, num = 6 }
"""
ROWS = 6 * 2


def make_spec(folder: Path, text: str = SPEC, base: str = BASE) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text(base)
    p = folder / "s.toml"
    p.write_text(text)
    return p


def snapshot(out: Path) -> dict:
    """Every file under ``out`` (the dataset, the staging folders, the lock) -> its bytes; the lock
    file is named only (it holds the last writer's pid)."""
    snap = {}
    for f in sorted(out.rglob("*")):
        if f.is_file():
            rel = str(f.relative_to(out))
            snap[rel] = None if f.name.endswith(".lock") else f.read_bytes()
    return snap


def keys_of(root: Path) -> list:
    t = dataset.read_table(root).to_pylist()
    return [dataset.row_key(r[dataset.PARTITION], [r["seed"]]) for r in t]


def stages(out: Path) -> list:
    return sorted(p.name for p in out.iterdir() if p.name.endswith((".tmp", ".old")))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished dataset of SPEC (one LocalCluster run for the module)."""
    tmp = tmp_path_factory.mktemp("finished")
    spec = load_sweep(make_spec(tmp))
    res = run_sweep(spec, tmp / "out", workers=1)
    assert res.written == ROWS and res.complete
    return tmp / "out"


def copy_of(finished: Path, tmp_path: Path) -> Path:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(finished, out)
    return out


# -- one writer at a time -------------------------------------------------------------------------

def test_a_held_lock_refuses_a_second_run_at_once_naming_the_pid(finished, tmp_path, capsys):
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    spec = make_spec(tmp_path / "spec")
    for extra in ([], ["--resume"]):
        with dataset.writer_lock(dataset.dataset_path(out, "ds")):
            t0 = time.monotonic()
            code = main([str(spec), "--out", str(out), "--workers", "1", "--quiet", *extra])
            took = time.monotonic() - t0
        err = capsys.readouterr().err
        errors = [ln for ln in err.splitlines() if "error" in ln]
        assert code == 1 and took < 5, (code, took, err)
        assert len(errors) == 1 and f"(pid {os.getpid()})" in errors[0] and "ds.parquet" in errors[0], err
        assert "Traceback" not in err
    assert snapshot(out) == before


def test_the_lock_dies_with_its_process(tmp_path):
    root = tmp_path / "out" / "ds.parquet"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code = ("import sys, time; from gsmpc.sweep import dataset\n"
            "with dataset.writer_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(root)], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(dataset.DatasetBusy, match=f"pid {proc.pid}"):
            with dataset.writer_lock(root):
                pass
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    with dataset.writer_lock(root):  # released by the kernel
        pass


CONCURRENT = SPEC.replace("grid = { start = 0, stop = 5, num = 6 }", "grid = { start = 0, stop = 39, num = 40 }")


@pytest.mark.slow  # long: in the slow suite, which CI runs too
def test_two_concurrent_sweeps_into_one_out_never_duplicate_a_row(tmp_path):
    """The red team's case: the same spec started twice at once into one --out (real
    LocalClusters, through the command line). The second (and a third with --resume) is refused
    at once; after both, and after a --resume, every row key is there exactly once."""
    spec_path = make_spec(tmp_path / "spec", CONCURRENT)
    spec = load_sweep(spec_path)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))

    def start(*extra):
        return subprocess.Popen([sys.executable, "-m", "gsmpc.sweep", str(spec_path), "--out", str(out),
                                 "--workers", "1", "--quiet", *extra], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)

    lock = dataset.lock_path(dataset.dataset_path(out, "ds"))
    first, others = start(), []
    try:
        t0 = time.monotonic()
        while not (lock.is_file() and lock.read_text().strip() == str(first.pid)):
            assert first.poll() is None and time.monotonic() - t0 < 60, first.communicate()
            time.sleep(0.05)
        others = [start(), start("--resume")]
        results = [p.communicate(timeout=60) for p in others]
        still_running = first.poll() is None
        _, err1 = first.communicate(timeout=120)
    finally:
        for p in [first, *others]:
            if p.poll() is None:
                p.kill()
    assert still_running, "the first sweep ended before the others were refused: make it longer"
    assert first.returncode == 0, err1
    for p, (_, err) in zip(others, results):
        assert p.returncode == 1, err
        assert f"is being written by another sweep (pid {first.pid})" in err and "Traceback" not in err, err
    root = dataset.dataset_path(out, "ds")
    keys = keys_of(root)
    assert len(keys) == len(set(keys)) == spec.runs
    assert set(keys) == {dataset.row_key(c, p) for c in spec.controllers for p in spec.points}
    res = run_sweep(spec, out, workers=1, resume=True)
    assert (res.written, res.skipped) == (0, spec.runs) and res.complete
    keys = keys_of(root)
    assert len(keys) == len(set(keys)) == spec.runs
    assert stages(out) == []


# -- a failed run keeps the previous dataset --------------------------------------------------------

def test_a_bad_scheduler_leaves_the_previous_dataset_byte_for_byte(finished, tmp_path, capsys):
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    spec = make_spec(tmp_path / "spec")
    code = main([str(spec), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "--scheduler" in err and "Traceback" not in err, err
    assert snapshot(out) == before
    assert stages(out) == []


def test_a_run_that_fails_at_run_time_leaves_the_previous_dataset_byte_for_byte(finished, tmp_path):
    """A task raises on the worker after the first batches were written to the staging folder: the
    staging folder is removed and the previous dataset is untouched."""
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    bad = dataclasses.replace(spec.scenarios[-1], cases=("B",))  # the last point lacks case A: run_case raises
    spec = dataclasses.replace(spec, scenarios=(*spec.scenarios[:-1], bad))
    staged = []

    def on_batch(done, todo):
        staged.append(len(list(out.glob(".ds.parquet.*.tmp/controller=*/part-*.parquet"))))

    with pytest.raises(ValueError, match="is not one of scenario"):
        run_sweep(spec, out, workers=1, batch=1, flush_seconds=0, on_batch=on_batch)
    assert staged and max(staged) > 0, "nothing was written before the failure"
    assert snapshot(out) == before
    assert stages(out) == []


# -- --resume: only the same sweep -------------------------------------------------------------------

@pytest.mark.parametrize("change, named", [
    (("stop = 5, num = 6", "stop = 6, num = 7"), "the points (6 there, 7 here)"),
    (("stop = 5, num = 6", "stop = 15, num = 6"), "the points (6 each, but not the same values)"),
    (('controllers = ["gsmpc", "single"]', 'controllers = ["gsmpc"]'), "the controllers (gsmpc, single there, "
                                                                         "gsmpc here)"),
    (("x_d = 1.0", "x_d = 3.0"), "the contents of the base scenario 'base'"),
    (("duration = 0.5", "duration = 0.6"), "the settings sweep.set"),
    (('case = "A"', 'case = "B"'), "case ('A' there, 'B' here)"),
    (('case = "A"', 'case = "A"\nplant = "ode"'), "plant ('mujoco' there, 'ode' here)"),
    (('case = "A"', 'case = "A"\nstop_on_fall = false'), "stop_on_fall (True there, False here)"),
])
def test_resume_refuses_another_sweep_naming_the_difference(finished, tmp_path, capsys, change, named):
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    old, new = change
    text, base = SPEC, BASE
    if old in base:
        base = base.replace(old, new)
    else:
        assert old in text
        text = text.replace(old, new)
    spec = make_spec(tmp_path / "spec", text, base)
    t0 = time.monotonic()
    code = main([str(spec), "--out", str(out), "--workers", "1", "--quiet", "--resume"])
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if "error" in ln]
    assert code == 2 and time.monotonic() - t0 < 10, err
    assert len(errors) == 1 and "holds a different sweep" in errors[0] and named in errors[0], err
    assert snapshot(out) == before, "_sweep.json or a part was rewritten"


def test_resume_refuses_a_dataset_without_a_fingerprint_or_with_a_row_twice(finished, tmp_path, capsys):
    import shutil

    spec = make_spec(tmp_path / "spec")
    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    meta = json.loads((root / dataset.META_FILE).read_text())
    del meta["fingerprint"]  # as an older version wrote it
    (root / dataset.META_FILE).write_text(json.dumps(meta))
    before = snapshot(out)
    assert main([str(spec), "--out", str(out), "--quiet", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "written by an older gsmpc" in err and "run without --resume" in err, err
    assert snapshot(out) == before

    out2 = copy_of(finished, tmp_path / "dup")
    root2 = dataset.dataset_path(out2, "ds")
    part = sorted(root2.glob("controller=gsmpc/part-*.parquet"))[0]
    shutil.copy(part, part.with_name("part-copy.parquet"))  # as two writers without the lock left it
    assert main([str(spec), "--out", str(out2), "--quiet", "--resume"]) == 2
    assert "row(s) twice" in capsys.readouterr().err


# -- a stop: a partial dataset, marked incomplete, that --resume completes ---------------------------

def test_a_stopped_fresh_run_is_committed_incomplete_and_resume_completes_it(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    stop = StopToken()
    res = run_sweep(spec, out, workers=1, stop=stop, on_batch=lambda done, todo: stop.set("test"), batch=1,
                    flush_seconds=0)
    root = dataset.dataset_path(out, "ds")
    assert res.stopped and not res.complete and 0 < res.written < ROWS
    assert dataset.read_meta(root)["complete"] is False
    keys = keys_of(root)
    assert len(keys) == len(set(keys)) == res.written  # the new run's rows only: the old dataset replaced whole
    res = run_sweep(spec, out, workers=1, resume=True)
    assert res.complete and res.written == ROWS - len(keys) and res.skipped == len(keys)
    keys = keys_of(root)
    assert len(keys) == len(set(keys)) == ROWS
    assert dataset.read_meta(root)["complete"] is True
    assert stages(out) == []
