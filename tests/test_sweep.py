"""Sweeps on the real engine: a LocalCluster of 2 workers, a `dask scheduler` with two `dask worker`
processes, rows equal to run_case's, --resume, stops, and bad sweep files (exit 2, the key named)."""

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="the sweep extra is not installed: pip install '.[sweep]'")
pytest.importorskip("pyarrow", reason="the sweep extra is not installed: pip install '.[sweep]'")

import pyarrow.parquet as pq  # noqa: E402

from gsmpc.control.base import Controller, ControllerConfig  # noqa: E402
from gsmpc.plant import make_plant  # noqa: E402
from gsmpc.study.loop import StopToken, run_case  # noqa: E402
from gsmpc.sweep import dataset  # noqa: E402
from gsmpc.sweep.cli import main  # noqa: E402
from gsmpc.sweep.engine import WORKER_CACHE, plan, row_of, run_batch, run_sweep  # noqa: E402
from gsmpc.sweep.spec import SweepFileError, load_sweep, shipped_sweeps  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# 2 s runs: short, but long enough for a tilted start to either settle or fall.
SMALL = """
[sweep]
name = "small"
scenario = "pulse_xd1"
case = "A"
controllers = ["gsmpc", "single"]
set = { duration = 2.0 }

[[sweep.axis]]
key = "plant.eta"
values = [5.0, 10.0]

[[sweep.axis]]
key = "initial.theta"
grid = { start = -0.3, stop = 0.3, num = 3 }
"""
SMALL_ROWS = 2 * 2 * 3
#: The dataset's wall-clock columns: they differ between two runs of the same case.
WALL_CLOCK = ("wall_time", "step_time_median")


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def rows_by_key(root):
    t = dataset.read_table(root).to_pylist()
    keys = [k for k in t[0] if k not in dataset.METRICS and k != dataset.PARTITION] if t else []
    return {dataset.row_key(r[dataset.PARTITION], [r[k] for k in keys]): r for r in t}


def same(a, b):
    return (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)) or a == b


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The small sweep on a LocalCluster of 2 worker processes (run once for the module)."""
    tmp = tmp_path_factory.mktemp("local")
    spec = write(tmp, SMALL)
    out = tmp / "out"
    code = main([str(spec), "--out", str(out), "--workers", "2", "--quiet"])
    return code, dataset.dataset_path(out, "small"), load_sweep(spec)


def test_local_cluster_writes_one_row_per_controller_and_point(local_run):
    code, root, spec = local_run
    assert code == 0
    rows = rows_by_key(root)
    assert len(rows) == SMALL_ROWS
    assert set(rows) == {dataset.row_key(c, p) for c in spec.controllers for p in spec.points}
    assert sorted(p.name for p in root.iterdir() if p.is_dir()) == ["controller=gsmpc", "controller=single"]
    assert not list(root.rglob("*.tmp")), "a temporary part file was left"


def test_pandas_reads_the_dataset_directly(local_run):
    pd = pytest.importorskip("pandas")
    _, root, _ = local_run
    df = pd.read_parquet(root)
    assert len(df) == SMALL_ROWS
    for col in ["controller", "plant.eta", "initial.theta", *list(dataset.METRICS)[:10]]:
        assert col in df.columns
    assert set(df["controller"].astype(str)) == {"gsmpc", "single"}
    assert df["fell"].dtype == bool


def test_rows_equal_run_case_for_the_same_settings(local_run):
    _, root, spec = local_run
    rows = rows_by_key(root)
    for ctrl in spec.controllers:
        controller = Controller(ControllerConfig(kind=ctrl))
        for p, sc in zip(spec.points, spec.scenarios):
            plant = make_plant("mujoco", sc.plant_params)  # a fresh plant: the workers' reuse must not matter
            res = run_case(sc, spec.case, plant, controller, stop_on_fall=True)
            want = row_of(res, spec.keys, p, "none")  # the exact sensor: no estimator, as in the CLI
            got = rows[dataset.row_key(ctrl, p)]
            for k in dataset.METRICS:
                if k not in WALL_CLOCK:
                    assert same(got[k], want[k]), (ctrl, p, k, got[k], want[k])
            assert got["wall_time"] > 0


ONE_CELL = """
[sweep]
name = "one"
scenario = "{scenario}"
case = "{case}"
controllers = ["{controller}"]

[[sweep.axis]]
key = "seed"
values = [0]
"""


@pytest.mark.parametrize("scenario, case, controller", [
    ("pulse_xd20", "A", "gsmpc"),  # the paper's case: the exact state, no estimator
    ("pulse_xd1_encoders", "B", "gsmpc"),  # encoders: the controller's own filter, in both
    ("push_xd1", "D", "gsmpc"),  # a push with the exact sensor: the filter the scenario names
    ("push_xd1", "C", "lqr"),  # the LQR is not offset-free: both say it fails
])
def test_a_sweep_cell_equals_the_cli_run_of_the_same_case(tmp_path, capsys, scenario, case, controller):
    """One way to assemble and judge a case: the sweep's row and the CLI's metrics.json agree on
    every figure and on the verdict (exactly: the same code on the same numbers)."""
    import json

    from gsmpc.cli import main as sim_main

    spec = write(tmp_path, ONE_CELL.format(scenario=scenario, case=case, controller=controller))
    assert main([str(spec), "--out", str(tmp_path / "sweeps"), "--workers", "1", "--quiet"]) == 0
    (row,) = dataset.read_table(dataset.dataset_path(tmp_path / "sweeps", "one")).to_pylist()
    assert sim_main(["--scenario", scenario, "--case", case, "--controller", controller, "--out",
                     str(tmp_path / "runs"), "--quiet", "--no-mcap", "--no-rerun", "--no-figure"]) == 0
    doc = json.loads((tmp_path / "runs" / scenario / "metrics.json").read_text())
    cli = doc["cases"][case]
    assert row["estimator"] == doc["estimator"]
    assert row["passed"] == cli["passed"] == (controller != "lqr")
    for col, key in [("settle_time", "settle_time"), ("peak_theta", "peak_theta"), ("peak_u", "peak_u"),
                     ("iae_x", "iae_x"), ("final_x_err", "final_x_err"), ("final_theta", "final_theta"),
                     ("rms_x", "rms_x_last"), ("rms_theta", "rms_theta_last"), ("sim_time", "duration")]:
        want = math.nan if cli[key] is None else cli[key]  # metrics.json writes NaN as null
        assert same(row[col], want), (col, row[col], want)
    printed = capsys.readouterr().out  # the CLI's table: the same digits as the row
    assert f"{row['settle_time']:.2f}" in printed and f"{math.degrees(row['peak_theta']):.1f}" in printed


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # long: in the slow suite, which CI runs too
def test_a_dask_scheduler_and_two_dask_workers_give_the_same_rows(local_run, tmp_path):
    _, local_root, _ = local_run
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nthreads", "1", "--nworkers", "1",
                 "--host", "127.0.0.1", "--no-dashboard"],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        spec = write(tmp_path, SMALL)
        code = main([str(spec), "--out", str(tmp_path / "out"), "--scheduler", addr, "--workers", "2", "--quiet"])
        assert code == 0
        root = dataset.dataset_path(tmp_path / "out", "small")
        assert dataset.read_meta(root)["scheduler"] == addr
        got, want = rows_by_key(root), rows_by_key(local_root)
        assert set(got) == set(want)
        for k, r in got.items():
            for m in dataset.METRICS:
                if m not in WALL_CLOCK:
                    assert same(r[m], want[k][m]), (k, m)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_resume_runs_nothing_twice(local_run, tmp_path):
    import shutil

    _, local_root, spec = local_run
    root = tmp_path / "out" / "small.parquet"
    shutil.copytree(local_root, root)
    before = rows_by_key(root)
    # Nothing missing: nothing runs, nothing is written.
    parts = sorted(root.rglob("part-*.parquet"))
    res = run_sweep(spec, tmp_path / "out", workers=1, resume=True)
    assert (res.written, res.skipped) == (0, SMALL_ROWS)
    assert sorted(root.rglob("part-*.parquet")) == parts
    # One part lost: only its rows run again, the others keep their (wall-time) values.
    lost = parts[0]
    n_lost = pq.read_metadata(lost).num_rows
    lost.unlink()
    res = run_sweep(spec, tmp_path / "out", workers=2, resume=True)
    assert res.written == n_lost and res.skipped == SMALL_ROWS - n_lost
    after = rows_by_key(root)
    assert set(after) == set(before) and len(dataset.read_table(root)) == SMALL_ROWS
    kept = [k for k in after if after[k]["wall_time"] == before[k]["wall_time"]]
    assert len(kept) == SMALL_ROWS - n_lost


def test_a_stop_keeps_the_finished_rows_and_resume_completes(tmp_path):
    spec = load_sweep(write(tmp_path, SMALL))
    stop = StopToken()
    seen = []

    def on_batch(done, todo):
        seen.append(done)
        stop.set("test")

    res = run_sweep(spec, tmp_path / "out", workers=2, stop=stop, on_batch=on_batch, batch=1)
    assert res.stopped and res.stop_reason == "test"
    root = res.path
    n = len(rows_by_key(root))
    assert 0 < n < SMALL_ROWS and n == res.written
    res = run_sweep(spec, tmp_path / "out", workers=2, resume=True)
    assert res.skipped == n and res.written == SMALL_ROWS - n
    assert len(dataset.read_table(root)) == SMALL_ROWS == len(rows_by_key(root))


def test_sigterm_exits_128_plus_15_and_keeps_the_rows(tmp_path):
    # Many 1 s runs, one per task, so that SIGTERM lands in the middle of the sweep.
    text = SMALL.replace("values = [5.0, 10.0]", "grid = { start = 5.0, stop = 15.0, num = 40 }") \
        .replace("duration = 2.0", "duration = 1.0")
    spec = write(tmp_path, text)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "gsmpc.sweep", str(spec), "--out", str(out), "--workers", "2",
                             "--batch", "1", "--flush", "0", "--quiet"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    root = dataset.dataset_path(out, "small")
    try:
        t0 = time.monotonic()
        # a fresh run writes into its staging folder beside the dataset until it commits
        while not list(out.glob(".small.parquet.*.tmp/controller=*/part-*.parquet")) and time.monotonic() - t0 < 120:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err, err
    n = len(rows_by_key(root))
    assert 0 < n < 2 * 40 * 3, err
    assert not list(root.rglob("*.tmp"))


# -- bad sweep files: exit 2, the key named ---------------------------------------------------------

@pytest.mark.parametrize("change, named", [
    (("plant.eta", "plant.etaa"), "plant.etaa"),
    (("values = [5.0, 10.0]", "values = [5.0, -1.0]"), "plant.eta"),
    (("initial.theta\"\ngrid = { start = -0.3, stop = 0.3", "initial.theta\"\ngrid = { start = -0.3, stop = 2e4"),
     "initial.theta"),
    (('controllers = ["gsmpc", "single"]', 'controllers = ["gsmpc", "nope"]'), "sweep.controllers"),
    (('case = "A"', 'case = "E"'), "sweep.case"),
    (('scenario = "pulse_xd1"', 'scenario = "pulse_xd2"'), "sweep.scenario"),
    (('num = 3 }', 'num = 3, stepp = 1 }'), "stepp"),
    (('set = { duration = 2.0 }', 'set = { duration = -2.0 }'), "duration"),
    (('name = "small"', 'name = "small"\ncolour = 1'), "sweep.colour"),
    (("values = [5.0, 10.0]", 'random = { distribution = "gamma", n = 3, seed = 1 }'), "distribution"),
])
def test_a_bad_sweep_file_exits_2_naming_the_key(tmp_path, capsys, change, named):
    old, new = change
    assert old in SMALL
    spec = write(tmp_path, SMALL.replace(old, new))
    assert main([str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists(), "nothing may be written for a bad file"


def test_malformed_and_missing_files_exit_2(tmp_path, capsys):
    assert main([str(write(tmp_path, "[sweep\n"))]) == 2
    assert "malformed TOML" in capsys.readouterr().err
    assert main([str(tmp_path / "nope.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_axes_grids_random_zip_and_set(tmp_path):
    text = """
[sweep]
name = "mc"
scenario = "gauss_xd20"
case = "D"
controllers = ["gsmpc"]
combine = "zip"
set = { duration = 2.0, plant = { M = 1.5 } }

[[sweep.axis]]
key = "seed"
grid = { start = 0, stop = 9, num = 10 }

[[sweep.axis]]
key = "plant.eta"
random = { distribution = "uniform", low = 5.0, high = 20.0, n = 10, seed = 3 }
"""
    spec = load_sweep(write(tmp_path, text))
    assert len(spec.points) == 10 and [p[0] for p in spec.points] == list(range(10))
    assert all(isinstance(p[0], int) for p in spec.points)
    assert all(5.0 <= p[1] <= 20.0 for p in spec.points)
    assert spec.points == load_sweep(write(tmp_path, text, "again.toml")).points  # seeded: repeatable
    sc = spec.scenarios[4]
    assert sc.seed == 4 and sc.duration == 2.0 and sc.plant_params.M == 1.5
    assert sc.plant_params.eta == spec.points[4][1]
    with pytest.raises(SweepFileError, match="one length"):
        load_sweep(write(tmp_path, text.replace("n = 10", "n = 9")))


def test_a_batch_builds_each_plant_and_controller_once(tmp_path):
    spec = load_sweep(write(tmp_path, SMALL.replace("duration = 2.0", "duration = 0.2")))
    (batch,) = plan(spec, size=SMALL_ROWS)
    plants = {r.scenario.plant_params for r in batch.runs}
    # runs on one plant follow each other
    firsts = [r.scenario.plant_params for r in batch.runs]
    assert [p for i, p in enumerate(firsts) if i == 0 or firsts[i - 1] != p] == list(dict.fromkeys(firsts))
    before = WORKER_CACHE.builds
    fresh = {k for k in WORKER_CACHE.plants}
    out = run_batch(batch)
    new_plants = len([p for p in plants if ("mujoco", p) not in fresh])
    assert WORKER_CACHE.builds - before <= new_plants + len(spec.controllers)
    assert sum(len(v) for v in out["rows"].values()) == SMALL_ROWS
    assert 0 < out["busy"] <= out["wall"]


def test_shipped_sweeps_parse():
    for name in shipped_sweeps():
        spec = load_sweep(name)
        assert spec.runs > 0 and ("gsmpc" in spec.controllers or name == "roa_circle_lqr")  # that one: the catcher
        assert name in ("horizon", "roa_circle_lqr") or "single" in spec.controllers  # the maps compare the paper's baseline


def test_plot_draws_every_kind_and_refuses_a_bad_axis(local_run, tmp_path, capsys):
    _, root, _ = local_run
    for kind in ("heatmap", "roa", "cdf", "line"):
        assert main(["plot", str(root), "--kind", kind, "--x", "plant.eta", "--y", "initial.theta",
                     "--out", str(tmp_path)]) == 0
        png = tmp_path / f"small-{kind}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(root), "--x", "plant.M"]) == 2
    assert "plant.M" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "none.parquet")]) == 2
