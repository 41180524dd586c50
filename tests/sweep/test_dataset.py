"""A sweep's dataset (sweep/dataset.py): its columns and schema, part files written atomically and
read back, the row keys --resume skips, _sweep.json, and one writer at a time.

- The part files, the table pandas and pyarrow read, the row keys and counts: on parts written
  here, no cluster (the engine's runs that write them: tests/sweep/test_engine.py).
- One writer at a time: the lock refuses a second holder at once naming the pid, and dies with
  its process; two real `python -m gsmpc.sweep` at once into one --out never duplicate a row (slow).
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")

import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from gsmpc.logs.files import WriteError  # noqa: E402
from gsmpc.sweep import dataset  # noqa: E402
from gsmpc.sweep.engine import run_sweep  # noqa: E402
from gsmpc.sweep.spec import load_sweep  # noqa: E402
from sweep_util import BASE, seed_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

AXES = {"plant.eta": "float64", "seed": "int64"}


def row(eta=5.0, seed=0, **over):
    """A dataset row: the axis values, every metric."""
    r = {"plant.eta": eta, "seed": seed, "fell": False, "settle_time": 1.0, "peak_theta": 0.1, "peak_u": 2.0,
         "iae_x": 0.3, "final_x_err": 0.01, "final_theta": 0.02, "rms_x": 0.03, "rms_theta": 0.04, "wall_time": 0.5,
         "passed": True, "sim_time": 2.0, "diverged": math.nan, "step_time_median": 1e-4, "estimator": "none",
         "max_x_err": 0.05}
    r.update(over)
    return r


# -- columns, schema, keys ------------------------------------------------------------------------

def test_the_metric_columns_are_a_contract():
    assert list(dataset.METRICS)[:10] == ["fell", "settle_time", "peak_theta", "peak_u", "iae_x", "final_x_err",
                                          "final_theta", "rms_x", "rms_theta", "wall_time"]
    assert list(dataset.METRICS)[10:] == ["passed", "sim_time", "diverged", "step_time_median", "estimator", "max_x_err"]
    types = {k: t for k, (t, _, _) in dataset.METRICS.items()}
    assert types["fell"] == types["passed"] == "bool" and types["estimator"] == "string"
    assert {t for k, t in types.items() if k not in ("fell", "passed", "estimator")} == {"float64"}
    units = {k: u for k, (_, u, _) in dataset.METRICS.items()}
    assert (units["settle_time"], units["peak_theta"], units["peak_u"], units["iae_x"]) == ("s", "rad", "N", "m s")
    assert (dataset.PARTITION, dataset.META_FILE) == ("controller", "_sweep.json")


def test_the_paths_of_a_dataset_and_its_lock(tmp_path):
    assert dataset.dataset_path(tmp_path, "eta_M") == tmp_path / "eta_M.parquet"
    assert dataset.dataset_path(str(tmp_path), "x") == tmp_path / "x.parquet"
    assert dataset.lock_path(tmp_path / "eta_M.parquet") == tmp_path / ".eta_M.parquet.lock"
    assert dataset.lock_path(str(tmp_path / "a.parquet")) == tmp_path / ".a.parquet.lock"


@pytest.mark.parametrize("values, want", [
    ((0, 1, 2), "int64"), ((0.0, 1.0), "float64"), ((0, 1.5), "float64"), ((True, False), "float64"),
    ((1, True), "float64"), (("a", "b"), "string"), (("a", 1), "float64"), ((), "string"),
])
def test_an_axis_column_type(values, want):
    assert dataset.axis_type(values) == want


def test_the_schema_is_the_axes_then_the_metrics():
    sch = dataset.schema(AXES)
    assert sch.names == ["plant.eta", "seed", *dataset.METRICS]
    assert sch.field("plant.eta").type == pa.float64() and sch.field("seed").type == pa.int64()
    assert sch.field("fell").type == pa.bool_() and sch.field("passed").type == pa.bool_()
    assert sch.field("estimator").type == pa.string() and sch.field("wall_time").type == pa.float64()
    assert dataset.schema({"kind": "string"}).field("kind").type == pa.string()


def test_a_row_key_is_the_controller_and_the_values():
    assert dataset.row_key("gsmpc", (5.0, 3)) == ("gsmpc", 5.0, 3)
    assert dataset.row_key("gsmpc", [5, "a"]) == ("gsmpc", 5, "a")
    import numpy as np

    key = dataset.row_key("single", (np.float64(0.1), 2))
    assert key == ("single", 0.1, 2) and type(key[1]) is float and type(key[2]) is int
    assert dataset.row_key("c", ()) == ("c",)


# -- part files -------------------------------------------------------------------------------------

def test_a_part_is_written_atomically_under_its_controller(tmp_path):
    root = tmp_path / "s.parquet"
    rows = [row(5.0, 0), row(10.0, 1, fell=True, settle_time=math.nan, extra="ignored")]
    part = dataset.write_part(root, "gsmpc", rows, AXES)
    assert part.parent == root / "controller=gsmpc"
    assert part.name.startswith(f"part-{os.getpid()}-") and part.name.endswith(".parquet")
    assert len(part.name) == len(f"part-{os.getpid()}-") + 12 + len(".parquet")  # 6 random bytes in hex
    assert sorted(p.name for p in part.parent.iterdir()) == [part.name]  # no temporary file left
    t = pq.read_table(part)
    assert t.schema == dataset.schema(AXES) and t.num_rows == 2
    got = t.to_pylist()
    assert got[0] == row(5.0, 0) | {"diverged": got[0]["diverged"]} and math.isnan(got[0]["diverged"])
    assert got[1]["fell"] is True and math.isnan(got[1]["settle_time"]) and "extra" not in got[1]
    other = dataset.write_part(root, "gsmpc", rows[:1], AXES)
    assert other != part and other.parent == part.parent  # each batch a part of its own


def test_a_part_has_the_datasets_types_whatever_the_rows_python_types(tmp_path):
    """An integral value on a float axis or metric is stored as a float, and a metric with no
    value as its column's type: every part of a dataset has one schema."""
    root = tmp_path / "s.parquet"
    part = dataset.write_part(root, "gsmpc", [row(eta=5, peak_u=2, estimator=None, settle_time=None)], AXES)
    t = pq.read_table(part)
    assert t.schema == dataset.schema(AXES)
    (got,) = t.to_pylist()
    assert type(got["plant.eta"]) is float and got["plant.eta"] == 5.0 and type(got["peak_u"]) is float
    assert got["estimator"] is None and got["settle_time"] is None


def test_a_part_that_cannot_be_written_leaves_nothing(tmp_path, monkeypatch):
    root = tmp_path / "s.parquet"
    monkeypatch.setattr(dataset.secrets, "token_hex", lambda n: "abc")
    tmp = root / "controller=gsmpc" / f".part-{os.getpid()}-abc.parquet.tmp"
    tmp.mkdir(parents=True)  # the temporary name taken (by a folder): the write fails
    with pytest.raises(WriteError) as e:
        dataset.write_part(root, "gsmpc", [row()], AXES)
    assert str(e.value).startswith(f"could not write {root / 'controller=gsmpc' / f'part-{os.getpid()}-abc.parquet'}: ")
    assert not (root / "controller=gsmpc" / f"part-{os.getpid()}-abc.parquet").exists()
    tmp.rmdir()

    def interrupted(*a, **k):
        Path(a[1]).write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(pq, "write_table", interrupted)
    with pytest.raises(KeyboardInterrupt):
        dataset.write_part(root, "gsmpc", [row()], AXES)
    assert list((root / "controller=gsmpc").iterdir()) == []  # the half-written file removed


def test_a_part_is_read_back_before_it_takes_its_name(tmp_path, monkeypatch):
    root = tmp_path / "s.parquet"
    real = pq.read_metadata

    class Short:
        def __init__(self, p):
            self.num_rows = real(p).num_rows - 1

    monkeypatch.setattr(pq, "read_metadata", Short)
    with pytest.raises(WriteError) as e:
        dataset.write_part(root, "single", [row(), row(10.0)], AXES)
    assert str(e.value).endswith("wrote 2 rows, read back a different count")
    assert list((root / "controller=single").iterdir()) == []


def parts(root, by_controller):
    for c, rows in by_controller.items():
        dataset.write_part(root, c, rows, AXES)


def test_the_dataset_is_one_table_with_the_controller_a_string_column(tmp_path):
    root = tmp_path / "s.parquet"
    parts(root, {"gsmpc": [row(5.0, 0), row(10.0, 1)], "single": [row(5.0, 0, fell=True)]})
    dataset.write_meta(root, {"name": "s"})  # readers skip names that start with _
    t = dataset.read_table(root)
    assert t.num_rows == 3 and t.schema.field("controller").type == pa.string()
    assert sorted(t.column("controller").to_pylist()) == ["gsmpc", "gsmpc", "single"]
    assert set(t.column_names) == {"controller", "plant.eta", "seed", *dataset.METRICS}
    sel = dataset.read_table(root, ["controller", "fell"])
    assert sel.column_names == ["controller", "fell"] and sel.schema.field("controller").type == pa.string()
    assert dataset.read_table(root, ["seed"]).column_names == ["seed"]
    assert dataset.count_rows(root) == 3
    assert dataset.done_keys(root, ("plant.eta", "seed")) == {("gsmpc", 5.0, 0), ("gsmpc", 10.0, 1),
                                                             ("single", 5.0, 0)}
    assert dataset.done_keys(root, ("seed",)) == {("gsmpc", 0), ("gsmpc", 1), ("single", 0)}


def test_pandas_reads_the_dataset_directly(tmp_path):
    pd = pytest.importorskip("pandas")
    root = tmp_path / "s.parquet"
    parts(root, {"gsmpc": [row(5.0, 0), row(10.0, 1)], "single": [row(5.0, 0)]})
    df = pd.read_parquet(root)
    assert len(df) == 3
    for col in ["controller", "plant.eta", "seed", *dataset.METRICS]:
        assert col in df.columns
    assert set(df["controller"].astype(str)) == {"gsmpc", "single"}
    assert df["fell"].dtype == bool and df["seed"].dtype == "int64"


def test_no_dataset_has_no_rows_and_no_keys(tmp_path):
    root = tmp_path / "s.parquet"
    assert dataset.done_keys(root, ("seed",)) == set() and dataset.count_rows(root) == 0
    (root / "controller=gsmpc").mkdir(parents=True)
    (root / "controller=gsmpc" / ".part-1-x.parquet.tmp").write_bytes(b"half")  # an unfinished part
    (root / "notes.txt").write_text("not a part")
    assert dataset.done_keys(root, ("seed",)) == set() and dataset.count_rows(root) == 0
    file = tmp_path / "f.parquet"
    file.write_text("a file")
    assert dataset.done_keys(file, ("seed",)) == set() and dataset.count_rows(file) == 0


def test_the_meta_file_round_trips_and_clear_removes_a_dataset(tmp_path):
    root = tmp_path / "deep" / "s.parquet"
    assert dataset.read_meta(root) == {}
    p = dataset.write_meta(root, {"name": "s", "axes": {"seed": "int64"}, "x": math.nan})
    assert p == root / "_sweep.json" and root.is_dir()
    assert dataset.read_meta(root) == {"name": "s", "axes": {"seed": "int64"}, "x": None}
    assert json.loads(p.read_text(encoding="utf-8"))["name"] == "s"
    parts(root, {"gsmpc": [row()]})
    dataset.clear(root)
    assert not root.exists() and root.parent.is_dir()
    dataset.clear(root)  # nothing to clear: nothing happens
    assert not root.exists()


# -- one writer at a time -------------------------------------------------------------------------

def test_a_held_lock_refuses_a_second_holder_at_once_naming_the_pid(tmp_path):
    root = tmp_path / "out" / "ds.parquet"
    with dataset.writer_lock(root) as lock:
        assert lock == tmp_path / "out" / ".ds.parquet.lock" and lock.read_text() == f"{os.getpid()}\n"
        t0 = time.monotonic()
        with pytest.raises(dataset.DatasetBusy) as e:
            with dataset.writer_lock(root):
                pass
        assert time.monotonic() - t0 < 1
        assert str(e.value) == (f"{root} is being written by another sweep (pid {os.getpid()}); one sweep at a time "
                                "per dataset: wait for it to end, or give another --out")
    with dataset.writer_lock(root):  # released at the end of the block
        pass
    assert dataset.lock_path(root).is_file()  # never removed


def test_a_lock_without_a_pid_names_another_process(tmp_path):
    root = tmp_path / "ds.parquet"
    lock = dataset.lock_path(root)
    with dataset.writer_lock(root):
        lock.write_text("")  # as a writer that died before it wrote its pid left it
        with pytest.raises(dataset.DatasetBusy, match=r"ds.parquet is being written by another sweep \(another "
                                                      r"process\); one sweep"):
            with dataset.writer_lock(root):
                pass
    with dataset.writer_lock(root):
        lock.write_bytes(b"\xff\xfe12")  # not a pid
        with pytest.raises(dataset.DatasetBusy, match=r"\(another process\)"):
            with dataset.writer_lock(root):
                pass
    lock.write_text("12345 old\n")
    with dataset.writer_lock(root):
        assert lock.read_text() == f"{os.getpid()}\n"  # the old text replaced
    assert lock.stat().st_mode & 0o777 == 0o644 & ~current_umask()


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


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


CONCURRENT = seed_sweep(40)


def keys_of(root: Path) -> list:
    t = dataset.read_table(root).to_pylist()
    return [dataset.row_key(r[dataset.PARTITION], [r["seed"]]) for r in t]


@pytest.mark.slow  # long: in the slow suite, which CI runs too
def test_two_concurrent_sweeps_into_one_out_never_duplicate_a_row(tmp_path):
    """The red team's case: the same spec started twice at once into one --out (real
    LocalClusters, through the command line). The second (and a third with --resume) is refused
    at once; after both, and after a --resume, every row key is there exactly once."""
    (tmp_path / "spec").mkdir()
    (tmp_path / "spec" / "base.toml").write_text(BASE)
    spec_path = tmp_path / "spec" / "s.toml"
    spec_path.write_text(CONCURRENT)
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
    assert sorted(p.name for p in out.iterdir() if p.name.endswith((".tmp", ".old"))) == []
