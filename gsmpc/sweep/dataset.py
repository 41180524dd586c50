"""The results of a sweep: one Parquet dataset, partitioned by controller, written part by part.

``OUT/NAME.parquet/`` is a folder (a Hive-partitioned Parquet dataset) that pandas, pyarrow and
DuckDB read as one table::

    OUT/NAME.parquet/_sweep.json                      the sweep file and versions (ignored by readers)
    OUT/NAME.parquet/controller=gsmpc/part-<id>.parquet   the rows of one finished batch
    OUT/NAME.parquet/controller=single/part-<id>.parquet

Each batch is written under a hidden temporary name (``.part-<id>.parquet.tmp``, which readers
skip), read back, and renamed: a part file under its final name is always complete, and a run that
is stopped keeps every batch it finished.

One writer at a time: a sweep holds ``OUT/.NAME.parquet.lock`` (``writer_lock``, an exclusive
``flock`` that the kernel releases when the process ends, however it ends) for its whole run, and
a second sweep into the same dataset is refused at once (``DatasetBusy``, naming the pid). A run
without ``--resume`` writes into a hidden staging folder beside the dataset
(``OUT/.NAME.parquet.<pid>-<token>.tmp``) that replaces the dataset as a whole when it commits
(``gsmpc.logs.files.stage_dir``/``swap_in``).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from ..logs.files import WriteError, commit, discard, write_json

__all__ = ["METRICS", "PARTITION", "META_FILE", "dataset_path", "schema", "write_part", "read_table",
           "done_keys", "write_meta", "read_meta", "clear", "row_key", "lock_path", "writer_lock", "DatasetBusy",
           "DatasetMismatch", "count_rows"]

#: Metric columns -> (Arrow type, unit, meaning). ``fell`` .. ``wall_time`` are a contract: readers of a dataset rely on these names.
METRICS: dict[str, tuple[str, str, str]] = {
    "fell": ("bool", "", "|theta| reached the fall angle (90 deg) during the run"),
    "settle_time": ("float64", "s", "first time from which the state stays in the band until the next pulse "
                    "(NaN: never)"),
    "peak_theta": ("float64", "rad", "max |theta|"),
    "peak_u": ("float64", "N", "max |u|"),
    "iae_x": ("float64", "m s", "integral of |x - x_d| over the run"),
    "final_x_err": ("float64", "m", "|x - x_d| at the end (at the fall, when the run stopped there)"),
    "final_theta": ("float64", "rad", "|theta - theta_rest| at the end (theta_rest: the angle a constant pole "
                    "push leaves the pole resting at, else 0)"),
    "rms_x": ("float64", "m", "RMS of x - x_d over the last rms_window (10 s) of the run, the study's noise criterion"),
    "rms_theta": ("float64", "rad", "RMS of theta - theta_rest over the last rms_window (10 s) of the run"),
    "wall_time": ("float64", "s", "wall time of the closed loop (run_case), on its worker"),
    "passed": ("bool", "", "the case met the study's criteria (check_case), its minimum duration being the "
               "run's own length"),
    "sim_time": ("float64", "s", "simulated time actually run (shorter when the run stopped at a fall)"),
    "diverged": ("float64", "s", "when the simulated state left physics (not finite, or beyond 1e10: the plant is too "
                 "stiff for the 1 ms step); NaN: it never did. A diverged run never passes"),
    "step_time_median": ("float64", "s", "the controller step's wall time, median over the run (a wall-clock figure: "
                         "it depends on the machine and its load)"),
    "estimator": ("string", "", "the estimator between the sensor and the controller, as the CLI picks it "
                  "(none for the exact sensor unless the scenario names one; gsmpc.study.runner.estimator_name)"),
    "max_x_err": ("float64", "m", "max |x - x_d| over the run: how far the cart went from the target (a swing-up "
                  "that lets the pole spin and catches it far away is no recovery)"),
}

#: The partition column: one folder per controller.
PARTITION = "controller"
META_FILE = "_sweep.json"


def dataset_path(out: Path, name: str) -> Path:
    return Path(out) / f"{name}.parquet"


def _pa():
    import pyarrow as pa
    import pyarrow.parquet as pq
    return pa, pq


def axis_type(values: Sequence[Any]) -> str:
    """int64 for an all-integer axis (seeds), string for an all-text one (a policy's path, a model
    kind), else float64."""
    if all(isinstance(v, str) for v in values):
        return "string"
    return "int64" if all(isinstance(v, int) and not isinstance(v, bool) for v in values) else "float64"


def schema(axes: Mapping[str, str]):
    """The schema of a part file: the axes (key -> Arrow type), then METRICS."""
    pa, _ = _pa()
    cols = [(k, t) for k, t in axes.items()] + [(k, t) for k, (t, _, _) in METRICS.items()]
    return pa.schema([pa.field(k, getattr(pa, "bool_" if t == "bool" else t)()) for k, t in cols])


def row_key(controller: str, values: Iterable[Any]) -> tuple:
    """The identity of a row: its controller and axis values (floats as floats)."""
    return (controller, *(float(v) if isinstance(v, float) else v for v in values))


def write_part(root: Path, controller: str, rows: Sequence[Mapping[str, Any]], axes: Mapping[str, str]) -> Path:
    """One batch's rows as ``controller=NAME/part-<id>.parquet``, atomically."""
    pa, pq = _pa()
    folder = Path(root) / f"{PARTITION}={controller}"
    folder.mkdir(parents=True, exist_ok=True)
    sch = schema(axes)
    table = pa.Table.from_pylist([{k: r[k] for k in sch.names} for r in rows], schema=sch)
    ident = f"{os.getpid()}-{secrets.token_hex(6)}"
    final = folder / f"part-{ident}.parquet"
    tmp = folder / f".part-{ident}.parquet.tmp"
    try:
        pq.write_table(table, tmp)
    except BaseException as e:
        discard(tmp)
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        raise WriteError(f"could not write {final}: {e}") from e

    def verify(p: Path) -> None:
        if pq.read_metadata(p).num_rows != len(rows):
            raise WriteError(f"{p}: wrote {len(rows)} rows, read back a different count")

    return commit(tmp, final, verify)


def read_table(root: Path, columns: Sequence[str] | None = None):
    """The whole dataset as one pyarrow Table (``controller`` a string column)."""
    import pyarrow.dataset as ds

    pa, _ = _pa()
    d = ds.dataset(str(root), format="parquet", partitioning="hive")
    t = d.to_table(columns=list(columns) if columns is not None else None)
    if PARTITION in t.column_names:  # the partition comes back dictionary-encoded
        i = t.column_names.index(PARTITION)
        t = t.set_column(i, PARTITION, t.column(PARTITION).cast(pa.string()))
    return t


def done_keys(root: Path, keys: Sequence[str]) -> set[tuple]:
    """The row keys (controller + axis values) already in the dataset at ``root``."""
    if not Path(root).is_dir() or not any(Path(root).glob(f"{PARTITION}=*/part-*.parquet")):
        return set()
    t = read_table(root, [PARTITION, *keys])
    cols = [t.column(k).to_pylist() for k in (PARTITION, *keys)]
    return {row_key(r[0], r[1:]) for r in zip(*cols)}


def count_rows(root: Path) -> int:
    """The number of rows in the dataset at ``root`` (0 when there is none)."""
    if not Path(root).is_dir() or not any(Path(root).glob(f"{PARTITION}=*/part-*.parquet")):
        return 0
    import pyarrow.dataset as ds

    return ds.dataset(str(root), format="parquet", partitioning="hive").count_rows()


def write_meta(root: Path, doc: Mapping[str, Any]) -> Path:
    Path(root).mkdir(parents=True, exist_ok=True)
    return write_json(Path(root) / META_FILE, doc)


def read_meta(root: Path) -> dict:
    import json

    p = Path(root) / META_FILE
    if not p.is_file():
        return {}
    return json.loads(p.read_text(encoding="utf-8"))


def clear(root: Path) -> None:
    """Remove a previous dataset (a new run without --resume starts afresh)."""
    if Path(root).is_dir():
        shutil.rmtree(root)


# -- one writer at a time ----------------------------------------------------------------------------

class DatasetBusy(RuntimeError):
    """Another sweep is writing this dataset (it holds its lock)."""


class DatasetMismatch(ValueError):
    """``--resume`` into a dataset of another sweep, or one that cannot be checked; the message
    names what differs."""


def lock_path(root: Path) -> Path:
    """The lock file of the dataset at ``root``: hidden, beside it (``OUT/.NAME.parquet.lock``), so
    that it outlives the swap of the dataset folder. It is never removed (removing a lock file
    while another process waits on it would let two writers in); it holds the last writer's pid."""
    root = Path(root)
    return root.parent / f".{root.name}.lock"


@contextlib.contextmanager
def writer_lock(root: Path):
    """Hold the dataset's lock for the block, or raise DatasetBusy at once when another process
    holds it. An ``flock`` on the lock file: released by the kernel when the process ends, also by
    SIGKILL, so a dead run never blocks the next. The file gets this process's pid, for the
    message of the run that is refused."""
    import fcntl

    path = lock_path(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            except OSError:
                holder = ""
            who = f"pid {holder}" if holder.isdigit() else "another process"
            raise DatasetBusy(f"{root} is being written by another sweep ({who}); one sweep at a time per "
                              "dataset: wait for it to end, or give another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock
