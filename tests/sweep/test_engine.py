"""The sweep engine (sweep/engine.py): the batches of a sweep and their order, a run's row, the
fingerprint --resume compares, and run_sweep on a real Dask cluster: rows equal to run_case's (and
to the CLI's), flushing, --resume, stops, failures, and a dataset never lost, mixed or duplicated.

One cluster serves the file (``cluster``): a LocalCluster with one single-threaded worker in this
process, given to run_sweep by its address as ``--scheduler`` gives an existing cluster. One test
runs the command's default, a LocalCluster of worker processes that run_sweep starts and stops;
the cluster functions themselves are tests/sweep/test_cluster.py's.

- One writer at a time: run_sweep holds the dataset's lock from before its cluster starts to its
  last write (the lock itself: tests/sweep/test_dataset.py).
- A run that fails leaves the previous dataset byte for byte: a task that raises on the worker
  after the first batches were written to the staging folder (a spec whose last point's scenario
  lacks the sweep's case, so that ``run_case`` raises).
- ``resume`` goes on only in the same sweep: other points, controllers, base scenario contents,
  settings, case or plant are refused naming what differs; so are a dataset of an older version
  (no fingerprint) and one with a row twice. These refusals come before any cluster.
- A stopped fresh run is committed as a partial dataset marked incomplete, and ``resume``
  completes it with no row twice.
"""

import dataclasses
import json
import logging
import math
import os
import shutil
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
from gsmpc.model.params import PARAMS  # noqa: E402
from gsmpc.plant import make_plant  # noqa: E402
from gsmpc.plant.mujoco import MujocoPlant  # noqa: E402
from gsmpc.study.loop import CaseResult, StopToken, run_case  # noqa: E402
from gsmpc.study.runner import RunOptions, estimator_name, package_versions  # noqa: E402
from gsmpc.study.scenarios import Scenario  # noqa: E402
from gsmpc.study.workshop import WORKSHOP, Workshop  # noqa: E402
from gsmpc.sweep import dataset, engine  # noqa: E402
from gsmpc.sweep.cluster import child_pids  # noqa: E402
from gsmpc.sweep.engine import (WORKER_CACHE, Batch, batch_size, options, plan, row_of, run_batch,  # noqa: E402
                                run_one, run_sweep)
from gsmpc.sweep.spec import load_sweep, parse_sweep  # noqa: E402
from sweep_util import BASE, SMALL, SMALL_ROWS, seed_sweep  # noqa: E402

STIFF = PARAMS.replace(eta=1e12)  # eta / M = 1e12 1/s: RK4 at 1 ms diverges in its first step

TILTED = Scenario("tilted", 0.0, cases=("A",), duration=2.0, initial=(0.0, 0.0, 0.3, 0.0))

#: The dataset's wall-clock columns: they differ between two runs of the same case.
WALL_CLOCK = ("wall_time", "step_time_median")

#: A sweep on a scenario file of its own (0.5 s runs): what the dataset tests replace and resume.
SPEC = seed_sweep(6)
ROWS = 6 * 2


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def make_spec(folder: Path, text: str = SPEC, base: str = BASE) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text(base)
    return write(folder, text)


def rows_by_key(root):
    t = dataset.read_table(root).to_pylist()
    keys = [k for k in t[0] if k not in dataset.METRICS and k != dataset.PARTITION] if t else []
    return {dataset.row_key(r[dataset.PARTITION], [r[k] for k in keys]): r for r in t}


def keys_of(root: Path) -> list:
    t = dataset.read_table(root).to_pylist()
    return [dataset.row_key(r[dataset.PARTITION], [r["seed"]]) for r in t]


def same(a, b):
    return (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)) or a == b


def snapshot(out: Path) -> dict:
    """Every file under ``out`` (the dataset, the staging folders, the lock) -> its bytes; the lock
    file is named only (it holds the last writer's pid)."""
    snap = {}
    for f in sorted(out.rglob("*")):
        if f.is_file():
            rel = str(f.relative_to(out))
            snap[rel] = None if f.name.endswith(".lock") else f.read_bytes()
    return snap


def stages(out: Path) -> list:
    return sorted(p.name for p in out.iterdir() if p.name.endswith((".tmp", ".old")))


def in_process_cluster(workers: int):
    """A LocalCluster of single-threaded workers in this process (threads of it): a test's
    functions reach them as they are, patched ones too."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=False, dashboard_address=":0",
                        silence_logs=logging.ERROR)


@pytest.fixture(scope="module")
def cluster():
    """The file's Dask cluster: one worker in this process; its address, for run_sweep's
    ``scheduler``."""
    with in_process_cluster(1) as c:
        yield c.scheduler_address


@pytest.fixture(scope="module")
def small(cluster, tmp_path_factory):
    """The small sweep, run once for the module: (its result, its dataset, its spec)."""
    tmp = tmp_path_factory.mktemp("small")
    spec = load_sweep(write(tmp, SMALL))
    res = run_sweep(spec, tmp / "out", scheduler=cluster)
    return res, res.path, spec


@pytest.fixture(scope="module")
def finished(cluster, tmp_path_factory):
    """A finished dataset of SPEC (its --out folder), run once for the module."""
    tmp = tmp_path_factory.mktemp("finished")
    spec = load_sweep(make_spec(tmp))
    res = run_sweep(spec, tmp / "out", scheduler=cluster)
    assert res.written == ROWS and res.complete
    return tmp / "out"


def copy_of(finished: Path, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    return out


# -- batches -----------------------------------------------------------------------------------------

def test_the_documented_sizes():
    """docs/robustness.md: a batch is about TASK_SECONDS = 4 s of compute, at least
    BATCHES_PER_WORKER = 4 batches per worker; rows written every 10 s; 30 s of grace at a stop."""
    assert (engine.TASK_SECONDS, engine.BATCHES_PER_WORKER, engine.SECONDS_PER_SIMULATED_SECOND) == (4.0, 4, 0.017)
    assert (engine.FLUSH_SECONDS, engine.FLUSH_ROWS, engine.STOP_GRACE) == (10.0, 20_000, 30.0)
    assert engine.FINGERPRINT_VERSION == 1 and engine.WORKER_CACHE is WORKSHOP  # the CLI's own workshop


@pytest.mark.parametrize("duration, n_runs, workers, want", [
    (30.0, 10_000, 2, 8),  # 4 s / (30 s * 0.017 s/s) = 7.8: 8 runs of 0.51 s
    (10.0, 10_000, 2, 24),  # 4 / 0.17 = 23.5 -> 24
    (30.0, 10, 2, 2),  # a small sweep: at least 4 batches per worker, 10 / 8 -> 2
    (30.0, 9, 2, 2),
    (30.0, 8, 2, 1),
    (30.0, 64, 2, 8),  # both rules give 8
    (30.0, 65, 2, 8),
    (30.0, 100, 0, 8),  # no worker known: one
    (30.0, 10, 1, 3),  # 10 / 4 -> 3
    (0.0, 10_000, 1, 2500),  # a zero duration counts as 1 ms: 235 295 by time; 10 000 / 4 by share
    (1e-6, 10_000_000, 1, 235_295),
    (1000.0, 10_000, 1, 1),  # a run longer than a task: one per batch
    (30.0, 0, 1, 1),
])
def test_batch_size_is_four_seconds_of_runs_but_four_batches_per_worker(duration, n_runs, workers, want):
    assert batch_size(duration, n_runs, workers) == want


def spec_of(*axes, **sweep):
    doc = {"sweep": {"name": "p", "scenario": "pulse_xd1", "case": "B", "controllers": ["gsmpc", "single"],
                     "set": {"duration": 1.0}, "axis": list(axes), **sweep}}
    return parse_sweep(doc, "p.toml")


def test_plan_orders_the_runs_by_plant_every_controller_at_a_point():
    eta = {"key": "plant.eta", "values": [5.0, 10.0]}
    seed = {"key": "seed", "values": [0, 1]}
    spec = spec_of(seed, eta)  # points: (0, 5), (0, 10), (1, 5), (1, 10): the plants alternate
    (batch,) = plan(spec, size=100)
    assert [(r.controller, r.values) for r in batch.runs] == [
        ("gsmpc", (0, 5.0)), ("single", (0, 5.0)), ("gsmpc", (1, 5.0)), ("single", (1, 5.0)),
        ("gsmpc", (0, 10.0)), ("single", (0, 10.0)), ("gsmpc", (1, 10.0)), ("single", (1, 10.0))]
    for r in batch.runs:
        assert r.scenario == spec.scenarios[spec.points.index(r.values)]
    assert (batch.plant, batch.case, batch.stop_on_fall, batch.keys, batch.stop_event) == (
        "mujoco", "B", True, ("seed", "plant.eta"), None)


def test_plan_cuts_the_runs_into_batches_and_skips_the_rows_done():
    spec = spec_of({"key": "seed", "values": [0, 1, 2, 3, 4]}, plant="ode", stop_on_fall=False)
    batches = plan(spec, size=3, stop_event="ev")
    assert [len(b.runs) for b in batches] == [3, 3, 3, 1]
    assert [(r.controller, r.values) for b in batches for r in b.runs] == [
        (c, (s,)) for s in range(5) for c in ("gsmpc", "single")]
    assert all((b.plant, b.case, b.stop_on_fall, b.keys, b.stop_event) == ("ode", "B", False, ("seed",), "ev")
               for b in batches)
    skip = {dataset.row_key("gsmpc", (0,)), dataset.row_key("single", (3,)), dataset.row_key("lqr", (1,))}
    runs = [(r.controller, r.values) for b in plan(spec, skip, size=100) for r in b.runs]
    assert len(runs) == 8 and ("gsmpc", (0,)) not in runs and ("single", (3,)) not in runs
    assert plan(spec, {dataset.row_key(c, p) for c in spec.controllers for p in spec.points}) == []


def test_plan_sizes_its_batches_for_one_worker_by_default():
    spec = spec_of({"key": "seed", "values": [0, 1, 2, 3]})  # 8 runs of 1 s: 4 batches per worker
    assert [len(b.runs) for b in plan(spec)] == [len(b.runs) for b in plan(spec, workers=1)] == [2, 2, 2, 2]


def test_plan_sizes_its_batches_by_the_longest_run_and_the_workers():
    spec = spec_of({"key": "duration", "values": [1.0, 30.0]}, {"key": "seed", "grid": {"start": 0, "stop": 99,
                                                                                       "num": 100}},
                   set={})
    n_runs = 2 * 100 * 2
    assert len(plan(spec, workers=1)[0].runs) == batch_size(30.0, n_runs, 1) == 8
    assert len(plan(spec, workers=100)[0].runs) == batch_size(30.0, n_runs, 100) == 1
    assert len(plan(spec)[0].runs) == 8  # one worker by default
    assert sum(len(b.runs) for b in plan(spec, workers=3)) == n_runs


# -- one run and its row ---------------------------------------------------------------------------

def test_the_options_of_a_run_are_the_clis_defaults_with_no_outputs():
    batch = Batch("ode", "A", True, (), ())
    assert options("single", batch) == RunOptions(plant="ode", sinks=(), set=(("controller.kind", "single"),))


def fake_result(metrics, wall=0.25, failures=()):
    return CaseResult("s", "A", {}, dict(metrics), list(failures), wall)


def test_a_row_is_the_axis_values_then_every_metric():
    m = {"fell": True, "settle_time": 1.5, "peak_theta": 0.2, "peak_u": 3.0, "iae_x": 0.4, "final_x_err": 0.01,
         "final_theta": 0.02, "rms_x_last": 0.03, "rms_theta_last": 0.04, "duration": 2.0, "diverged": None,
         "step_time_median": 1e-4, "rms_x": 99.0, "max_x_err": 0.7}
    row = row_of(fake_result(m), ("plant.eta", "seed"), (5.0, 3), "kalman")
    assert row == {"plant.eta": 5.0, "seed": 3, "fell": True, "settle_time": 1.5, "peak_theta": 0.2, "peak_u": 3.0,
                   "iae_x": 0.4, "final_x_err": 0.01, "final_theta": 0.02, "rms_x": 0.03, "rms_theta": 0.04,
                   "wall_time": 0.25, "passed": True, "sim_time": 2.0, "diverged": row["diverged"],
                   "step_time_median": 1e-4, "estimator": "kalman", "max_x_err": 0.7}
    assert math.isnan(row["diverged"])  # None: it never diverged
    assert list(row) == ["plant.eta", "seed", *dataset.METRICS]
    assert all(type(row[k]) is float for k in ("settle_time", "peak_theta", "sim_time", "step_time_median"))


def test_a_row_without_figures_is_nan_and_a_failed_case_does_not_pass():
    row = row_of(fake_result({"peak_u": 2}, failures=["settle"]), ("seed",), (0,), "none")
    assert row["fell"] is False and row["passed"] is False and row["peak_u"] == 2.0 and type(row["peak_u"]) is float
    for k in ("settle_time", "peak_theta", "iae_x", "final_x_err", "final_theta", "rms_x", "rms_theta", "sim_time",
              "diverged", "step_time_median", "max_x_err"):
        assert math.isnan(row[k]), k
    stopped = CaseResult("s", "A", {}, {}, [], 0.1, interrupted=True)
    assert row_of(stopped, (), (), "none")["passed"] is False
    assert row_of(fake_result({"fell": 0}), (), (), "none")["fell"] is False


def test_the_row_of_a_diverged_run_never_passes():
    controller = Controller(ControllerConfig())
    res = run_case(TILTED, "A", MujocoPlant(STIFF), controller)
    row = row_of(res, ("plant.eta",), (1e12,), "none")
    assert row["passed"] is False and row["diverged"] == pytest.approx(0.02)
    assert math.isnan(row["settle_time"]) and math.isnan(row["peak_theta"])  # one row: no figures


def test_run_one_runs_the_case_on_the_workshops_plant_and_controller():
    spec = spec_of({"key": "seed", "values": [0]}, set={"duration": 0.2}, scenario="pulse_xd1_encoders")
    (batch,) = plan(spec, size=2)
    cache = Workshop()
    res, estimator = run_one(batch.runs[1], batch, cache)
    assert res.case == "B" and res.metrics["duration"] == pytest.approx(0.2, abs=1e-9)
    assert estimator == "kalman" == estimator_name(spec.scenarios[0], options("single", batch))  # encoders: its own
    assert [k for k, _ in cache.plants] == ["mujoco"] and [c.kind for c in cache.controllers] == ["single"]
    built = cache.builds
    again, _ = run_one(batch.runs[1], batch, cache)
    assert cache.builds == built and again.metrics["peak_u"] == res.metrics["peak_u"]  # reused, and reset
    run_one(batch.runs[0], dataclasses.replace(batch, plant="ode"), cache)
    assert [k for k, _ in cache.plants] == ["mujoco", "ode"]
    assert [c.kind for c in cache.controllers] == ["single", "gsmpc"]
    exact = spec_of({"key": "seed", "values": [0]}, set={"duration": 0.2}, case="A")
    (batch,) = plan(exact, size=2)
    assert run_one(batch.runs[0], batch, cache)[1] == "none"  # the exact sensor


def test_run_one_stops_a_falling_run_only_when_the_sweep_says_so():
    """stop_on_fall (the sweep's default): a run that falls ends there; without it, it runs on to
    its duration."""
    spec = spec_of({"key": "initial.theta", "values": [1.2]}, controllers=["single"], set={"duration": 2.0})
    (batch,) = plan(spec)
    assert batch.stop_on_fall is True
    cache = Workshop()
    stopped, _ = run_one(batch.runs[0], batch, cache)
    full, _ = run_one(batch.runs[0], dataclasses.replace(batch, stop_on_fall=False), cache)
    assert stopped.metrics["fell"] and full.metrics["fell"]
    assert stopped.metrics["duration"] < 1.5 and full.metrics["duration"] == pytest.approx(2.0, abs=1e-9)


def test_a_batch_builds_each_plant_and_controller_once(tmp_path):
    spec = load_sweep(write(tmp_path, SMALL.replace("duration = 2.0", "duration = 0.2")))
    (batch,) = plan(spec, size=SMALL_ROWS)
    plants = {r.scenario.plant_params for r in batch.runs}
    before = WORKER_CACHE.builds
    out = run_batch(batch)
    # at most each plant, each controller and its estimator (none: the exact sensor) once
    assert WORKER_CACHE.builds - before <= len(plants) + 2 * len(spec.controllers)
    built = WORKER_CACHE.builds
    assert run_batch(batch)["rows"].keys() == out["rows"].keys() and WORKER_CACHE.builds == built  # all reused
    assert {c: len(v) for c, v in out["rows"].items()} == {"gsmpc": 6, "single": 6}
    assert [r["initial.theta"] for r in out["rows"]["gsmpc"]] == [-0.3, 0.0, 0.3, -0.3, 0.0, 0.3]
    assert [r["plant.eta"] for r in out["rows"]["single"]] == [5.0, 5.0, 5.0, 10.0, 10.0, 10.0]
    assert 0 < out["busy"] <= out["wall"] < 60 and 0 < out["cpu"] < out["wall"] + 5 and out["pid"] == os.getpid()
    assert out["busy"] == pytest.approx(sum(r["wall_time"] for rows in out["rows"].values() for r in rows))
    assert set(out) == {"rows", "wall", "cpu", "busy", "pid"} and type(out["rows"]) is dict


def test_a_batch_ends_at_its_stop_event(cluster):
    from distributed import Client, Event

    spec = spec_of({"key": "seed", "values": [0, 1]}, set={"duration": 0.2})
    with Client(cluster):
        (batch,) = plan(spec, size=4, stop_event="gsmpc-test-stop")
        assert sum(map(len, run_batch(batch)["rows"].values())) == 4  # the event exists, not set
        Event("gsmpc-test-stop").set()
        out = run_batch(batch)
    assert out["rows"] == {} and out["busy"] == 0.0


# -- the fingerprint --resume compares --------------------------------------------------------------

def test_the_fingerprint_is_the_sweep_not_its_order():
    a = spec_of({"key": "seed", "values": [0, 1, 2]})
    fp = engine._fingerprint(a)
    assert set(fp) == {"version", "points", "n_points", "controllers", "set", "scenarios", "case", "plant",
                       "stop_on_fall"}
    assert (fp["version"], fp["n_points"], fp["controllers"], fp["case"], fp["plant"], fp["stop_on_fall"]) == (
        1, 3, ["gsmpc", "single"], "B", "mujoco", True)
    assert all(len(fp[k]) == 64 for k in ("points", "set", "scenarios"))
    assert fp["set"] == engine._digest({"duration": 1.0})
    same_sweep = spec_of({"key": "seed", "values": [2, 0, 1]}, controllers=["single", "gsmpc"])
    assert engine._fingerprint(same_sweep) == fp  # the order of the points and of the controllers changes no row
    for other, differs in [(spec_of({"key": "seed", "values": [0, 1, 3]}), {"points", "scenarios"}),
                           (spec_of({"key": "seed", "values": [0, 1]}), {"points", "n_points", "scenarios"}),
                           (spec_of({"key": "x_d", "values": [0, 1, 2]}), {"points", "scenarios"}),
                           (spec_of({"key": "seed", "values": [0, 1, 2]}, controllers=["gsmpc"]), {"controllers"}),
                           (spec_of({"key": "seed", "values": [0, 1, 2]}, set={"duration": 2.0}), {"set", "scenarios"}),
                           (spec_of({"key": "seed", "values": [0, 1, 2]}, case="C"), {"case"}),
                           (spec_of({"key": "seed", "values": [0, 1, 2]}, plant="ode"), {"plant"}),
                           (spec_of({"key": "seed", "values": [0, 1, 2]}, stop_on_fall=False), {"stop_on_fall"}),
                           (spec_of({"key": "seed", "values": [0, 1, 2]}, scenario="pulse_xd20"), {"scenarios"})]:
        got = engine._fingerprint(other)
        assert {k for k in fp if got[k] != fp[k]} == differs, differs


def test_the_fingerprint_ignores_where_a_scenario_was_read_and_its_text():
    a = spec_of({"key": "seed", "values": [0]})
    moved = dataclasses.replace(a, scenarios=tuple(dataclasses.replace(sc, source="elsewhere.toml", text="other",
                                                                       figure="f.png") for sc in a.scenarios))
    assert engine._fingerprint(moved) == engine._fingerprint(a)
    d = engine._scenario_doc(a.scenarios[0])
    assert "source" not in d and "text" not in d and "figure" not in d and d["name"] == "pulse_xd1"
    assert d["seed"] == 0 and d["duration"] == 1.0
    assert engine._digest({"b": 1, "a": [1.5]}) == engine._digest({"a": [1.5], "b": 1})  # canonical JSON
    # the canonical form datasets already written were fingerprinted with: sorted keys, no spaces
    import hashlib

    assert engine._digest({"b": 1, "a": [1.5]}) == hashlib.sha256(b'{"a":[1.5],"b":1}').hexdigest()
    assert engine._digest({"a": 1}) != engine._digest({"a": 2})


def test_the_fingerprints_points_are_compact_json():
    """A point's text in the fingerprint is compact JSON of its values, in the axes' order (what
    the datasets already written hold)."""
    spec = spec_of({"key": "seed", "values": [3]}, {"key": "x_d", "values": [1.5]})
    assert engine._fingerprint(spec)["points"] == engine._digest({"keys": ["seed", "x_d"], "points": ["[3,1.5]"]})


def test_the_keys_newer_than_the_fingerprint_are_left_out_at_their_defaults():
    """allow_fall and cart_bound came after the fingerprint: at their defaults they are not in a
    scenario's doc (a dataset fingerprinted before them still resumes); set, they are."""
    a = spec_of({"key": "seed", "values": [0]})
    plain = engine._scenario_doc(a.scenarios[0])
    assert "allow_fall" not in plain and "cart_bound" not in plain
    changed = engine._scenario_doc(dataclasses.replace(a.scenarios[0], allow_fall=True, cart_bound=2.0))
    assert changed["allow_fall"] is True and changed["cart_bound"] == 2.0
    assert {k: v for k, v in changed.items() if k not in ("allow_fall", "cart_bound")} == plain


def test_the_sweeps_meta_file():
    spec = spec_of({"key": "seed", "values": [0, 1, 2]}, {"key": "x_d", "values": [1.0, 2.0]}, description="d")
    meta = engine._meta(spec, "tcp://h:1", 3, complete=True)
    assert meta == {"name": "p", "scenario": "pulse_xd1", "case": "B", "controllers": ["gsmpc", "single"],
                    "axes": {"seed": "int64", "x_d": "float64"}, "points": 6, "rows": 12, "complete": True,
                    "fingerprint": engine._fingerprint(spec), "plant": "mujoco", "stop_on_fall": True,
                    "set": {"duration": 1.0}, "source": "p.toml", "sweep_file": spec.document, "scheduler": "tcp://h:1",
                    "workers": 3, "versions": package_versions(), "metrics": dataset.METRICS}
    local = engine._meta(spec, None, 0)
    assert local["scheduler"] == "local" and local["complete"] is False and local["workers"] == 0


# -- run_sweep on a cluster ------------------------------------------------------------------------

def test_a_sweep_writes_one_row_per_controller_and_point(small):
    res, root, spec = small
    rows = rows_by_key(root)
    assert len(rows) == SMALL_ROWS
    assert set(rows) == {dataset.row_key(c, p) for c in spec.controllers for p in spec.points}
    assert sorted(p.name for p in root.iterdir() if p.is_dir()) == ["controller=gsmpc", "controller=single"]
    assert not list(root.rglob("*.tmp")), "a temporary part file was left"
    assert (res.written, res.skipped, res.total, res.stopped, res.complete) == (SMALL_ROWS, 0, SMALL_ROWS, False, True)
    assert res.stop_reason is None and res.workers == 1 and res.path == root == dataset.dataset_path(
        root.parent, "small")
    assert res.batches == len(plan(spec, workers=1)) == 4  # at least 4 batches per worker: 3 runs each
    assert sorted(res.parts) == sorted(root.glob("controller=*/part-*.parquet")) and len(res.parts) == 2
    assert 0 < res.busy <= res.task_wall and res.task_cpu > 0 and 0 < res.run_wall <= res.wall
    assert res.dashboard.endswith("/status")  # an existing cluster's: the client's link
    meta = dataset.read_meta(root)
    assert meta == json.loads(json.dumps(engine._meta(spec, meta["scheduler"], 0, complete=True)))
    assert meta["scheduler"].startswith("inproc://") and stages(root.parent) == []


def test_rows_equal_run_case_for_the_same_settings(small):
    _, root, spec = small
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
def test_a_sweep_cell_equals_the_cli_run_of_the_same_case(cluster, tmp_path, capsys, scenario, case, controller):
    """One way to assemble and judge a case: the sweep's row and the CLI's metrics.json agree on
    every figure and on the verdict (exactly: the same code on the same numbers)."""
    from gsmpc.cli import main as sim_main

    spec = load_sweep(write(tmp_path, ONE_CELL.format(scenario=scenario, case=case, controller=controller)))
    run_sweep(spec, tmp_path / "sweeps", scheduler=cluster)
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


def test_the_callbacks_see_the_start_and_every_batch(cluster, tmp_path):
    spec = load_sweep(make_spec(tmp_path / "spec"))
    starts, seen = [], []
    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, batch=5, on_start=starts.append,
                    on_batch=lambda done, todo: seen.append((done, todo)))
    assert starts == [{"dashboard": res.dashboard, "workers": 1, "todo": ROWS, "skipped": 0, "batches": 3,
                       "scheduler": cluster}]
    assert [todo for _, todo in seen] == [ROWS] * 3 and sorted(d for d, _ in seen) == [5, 10, 12]
    assert res.batches == 3 and res.written == ROWS


def test_the_result_adds_up_its_batches_and_times_the_whole_run(cluster, tmp_path, monkeypatch):
    """busy is the sum of every batch's time in the closed loop, which the rows carry run by run
    (``wall_time``); run_wall and wall lie within the call; an existing cluster's dashboard is its
    client's link, whether or not this process could serve one."""
    monkeypatch.setattr(engine, "dashboard_available", lambda: False)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    t0 = time.perf_counter()
    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, batch=5)
    elapsed = time.perf_counter() - t0
    assert res.batches == 3 and res.written == ROWS
    walls = [r["wall_time"] for r in rows_by_key(res.path).values()]
    assert min(walls) > 0 and res.busy == pytest.approx(sum(walls), rel=1e-12)
    assert res.busy <= res.task_wall and 0 < res.run_wall <= res.wall <= elapsed
    assert res.dashboard.endswith("/status")


def test_an_existing_cluster_is_waited_for_its_workers_and_counted(finished, tmp_path):
    """With a scheduler and ``workers``, the sweep waits for that many workers; the workers it
    counts size the batches and are recorded. Two workers in one process run their cases in two
    threads at once: each on its own plant and controller, so the rows are those of one worker."""
    spec = load_sweep(make_spec(tmp_path / "spec"))
    with in_process_cluster(2) as two:
        res = run_sweep(spec, tmp_path / "out", scheduler=two.scheduler_address, workers=2)
    assert (res.workers, res.written, res.complete) == (2, ROWS, True)
    assert res.batches == len(plan(spec, workers=2)) != len(plan(spec, workers=1))
    assert dataset.read_meta(res.path)["workers"] == 2
    got, want = rows_by_key(res.path), rows_by_key(dataset.dataset_path(finished, "ds"))
    assert set(got) == set(want)
    for k, r in got.items():
        for m in dataset.METRICS:
            if m not in WALL_CLOCK:
                assert same(r[m], want[k][m]), (k, m)


def test_the_rows_are_written_every_flush_seconds_or_at_the_end(cluster, tmp_path):
    spec = load_sweep(make_spec(tmp_path / "spec"))
    every = run_sweep(spec, tmp_path / "every", scheduler=cluster, batch=4, flush_seconds=0)
    # 12 runs in batches of 4 (gsmpc and single alternate): each batch a part of each controller
    assert len(every.parts) == 6 and len(list(every.path.glob("controller=*/part-*.parquet"))) == 6
    assert sorted(pq.read_metadata(p).num_rows for p in every.parts) == [2] * 6
    end = run_sweep(spec, tmp_path / "end", scheduler=cluster, batch=4, flush_seconds=3600)
    assert len(end.parts) == 2 and sorted(pq.read_metadata(p).num_rows for p in end.parts) == [6, 6]
    assert rows_by_key(end.path).keys() == rows_by_key(every.path).keys()


def test_the_rows_are_written_when_flush_rows_wait(cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "FLUSH_ROWS", 4)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, batch=2, flush_seconds=3600)
    # batches of 2 rows: every second batch brings 4 rows waiting, written at once (two parts)
    assert sorted(pq.read_metadata(p).num_rows for p in res.parts) == [2] * 6
    monkeypatch.setattr(engine, "FLUSH_ROWS", 5)
    res = run_sweep(spec, tmp_path / "five", scheduler=cluster, batch=2, flush_seconds=3600)
    assert sorted(pq.read_metadata(p).num_rows for p in res.parts) == [3] * 4  # 6 rows waiting, twice


def test_resume_runs_nothing_twice(small, cluster, tmp_path):
    _, local_root, spec = small
    root = tmp_path / "out" / "small.parquet"
    shutil.copytree(local_root, root)
    before = rows_by_key(root)
    # Nothing missing: nothing runs, nothing is written.
    parts = sorted(root.rglob("part-*.parquet"))
    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, resume=True)
    assert (res.written, res.skipped, res.batches, res.complete) == (0, SMALL_ROWS, 0, True)
    assert sorted(root.rglob("part-*.parquet")) == parts
    # One part lost: only its rows run again, the others keep their (wall-time) values.
    lost = parts[0]
    n_lost = pq.read_metadata(lost).num_rows
    lost.unlink()
    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, resume=True)
    assert res.written == n_lost and res.skipped == SMALL_ROWS - n_lost and res.complete
    after = rows_by_key(root)
    assert set(after) == set(before) and len(dataset.read_table(root)) == SMALL_ROWS
    kept = [k for k in after if after[k]["wall_time"] == before[k]["wall_time"]]
    assert len(kept) == SMALL_ROWS - n_lost
    assert dataset.read_meta(root)["complete"] is True
    assert all(p.parent.parent == root for p in res.parts)


def test_resume_into_nothing_is_a_fresh_run(cluster, tmp_path):
    spec = load_sweep(make_spec(tmp_path / "spec"))
    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, resume=True)
    assert (res.written, res.skipped, res.complete) == (ROWS, 0, True) and stages(tmp_path / "out") == []


def test_a_stop_keeps_the_finished_rows_and_resume_completes(cluster, tmp_path):
    spec = load_sweep(write(tmp_path, SMALL))
    stop = StopToken()
    seen = []

    def on_batch(done, todo):
        seen.append(done)
        stop.set("test")

    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, stop=stop, on_batch=on_batch, batch=1)
    assert res.stopped and res.stop_reason == "test" and not res.complete
    root = res.path
    n = len(rows_by_key(root))
    assert 0 < n < SMALL_ROWS and n == res.written
    # every batch came back (those not started at once, without rows) before the sweep ended
    assert len(seen) == res.batches == SMALL_ROWS and seen[-1] == n
    res = run_sweep(spec, tmp_path / "out", scheduler=cluster, resume=True)
    assert res.skipped == n and res.written == SMALL_ROWS - n
    assert len(dataset.read_table(root)) == SMALL_ROWS == len(rows_by_key(root))


def test_a_sweep_stopped_before_it_begins_touches_nothing(tmp_path):
    spec = spec_of({"key": "seed", "values": [0]})
    stop = StopToken()
    stop.set("early")
    res = run_sweep(spec, tmp_path / "out", stop=stop)
    assert (res.stopped, res.stop_reason, res.written, res.total) == (True, "early", 0, 2)
    assert not (tmp_path / "out").exists()  # not even the lock


def test_a_stopped_fresh_run_is_committed_incomplete_and_resume_completes_it(finished, cluster, tmp_path):
    out = copy_of(finished, tmp_path)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    stop = StopToken()
    res = run_sweep(spec, out, scheduler=cluster, stop=stop, on_batch=lambda done, todo: stop.set("test"), batch=1,
                    flush_seconds=0)
    root = dataset.dataset_path(out, "ds")
    assert res.stopped and not res.complete and 0 < res.written < ROWS
    assert dataset.read_meta(root)["complete"] is False
    keys = keys_of(root)
    assert len(keys) == len(set(keys)) == res.written  # the new run's rows only: the old dataset replaced whole
    res = run_sweep(spec, out, scheduler=cluster, resume=True)
    assert res.complete and res.written == ROWS - len(keys) and res.skipped == len(keys)
    keys = keys_of(root)
    assert len(keys) == len(set(keys)) == ROWS
    assert dataset.read_meta(root)["complete"] is True
    assert stages(out) == []


def test_a_fresh_run_stopped_before_a_row_keeps_the_previous_dataset(finished, cluster, tmp_path):
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    stop = StopToken()
    res = run_sweep(spec, out, scheduler=cluster, stop=stop, on_start=lambda info: stop.set("test"))
    assert res.stopped and res.written == 0 and not res.complete
    assert snapshot(out) == before and stages(out) == []


def test_a_resume_says_incomplete_while_it_runs(finished, cluster, tmp_path):
    """Until a resume ends, its ``_sweep.json`` says the dataset lacks rows, with this run's
    scheduler and workers; a stop without a reason (a threading.Event) ends it, its reason None."""
    import threading

    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    sorted(root.glob("controller=gsmpc/part-*.parquet"))[0].unlink()
    spec = load_sweep(make_spec(tmp_path / "spec"))
    stop, seen = threading.Event(), []

    def on_start(info):
        seen.append(dataset.read_meta(root))
        stop.set()

    res = run_sweep(spec, out, scheduler=cluster, resume=True, stop=stop, on_start=on_start)
    assert seen == [json.loads(json.dumps(engine._meta(spec, cluster, 0, complete=False)))]
    assert (seen[0]["scheduler"], seen[0]["workers"], seen[0]["complete"]) == (cluster, 0, False)
    assert res.stopped and res.stop_reason is None


def test_a_stopped_resume_keeps_its_rows_and_says_incomplete(finished, cluster, tmp_path):
    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    parts = sorted(root.glob("controller=gsmpc/part-*.parquet"))
    parts[0].unlink()
    spec = load_sweep(make_spec(tmp_path / "spec"))
    stop = StopToken()
    res = run_sweep(spec, out, scheduler=cluster, resume=True, stop=stop, on_start=lambda info: stop.set("test"))
    # a batch already on a worker when the stop comes may still finish: not every missing row is run
    assert res.stopped and res.skipped == ROWS // 2 and res.skipped + res.written < ROWS
    assert dataset.read_meta(root)["complete"] is False  # in place: the dataset says it lacks rows


def test_a_stop_while_the_scheduler_is_checked_touches_nothing(tmp_path):
    import socket
    import threading

    spec = spec_of({"key": "seed", "values": [0]})
    with socket.socket() as silent:  # accepts, never answers
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        stop = StopToken()
        threading.Timer(0.3, stop.set, ("test",)).start()
        t0 = time.monotonic()
        res = run_sweep(spec, tmp_path / "out", scheduler=f"tcp://127.0.0.1:{silent.getsockname()[1]}", stop=stop)
    assert (res.stopped, res.stop_reason, res.written) == (True, "test", 0) and 0 < res.wall < 3
    assert time.monotonic() - t0 < 4  # not the 5 s of the check
    assert [p.name for p in (tmp_path / "out").iterdir()] == [".p.parquet.lock"]  # only the lock


@pytest.mark.parametrize("workers, cpus, n", [(None, 3, 3), (None, None, 1), (2, 3, 2)])
def test_a_stop_while_the_local_cluster_starts_touches_nothing(tmp_path, monkeypatch, workers, cpus, n):
    """Without a scheduler the sweep starts a LocalCluster of ``workers`` (else one per CPU, else
    one) with its stop token and the children there before it (spared by a second signal); a
    start that the stop ended returns a stopped result with the stop's reason, and only the lock
    is on disk."""
    spec = spec_of({"key": "seed", "values": [0]})
    before = frozenset({-7})
    calls = []

    def started(size, stop, spare):
        calls.append((size, stop, spare))
        stop.set("test")
        return None  # what local_cluster returns when the stop came while it started

    monkeypatch.setattr(engine, "local_cluster", started)
    monkeypatch.setattr(engine, "child_pids", lambda: before)
    monkeypatch.setattr(engine.os, "cpu_count", lambda: cpus)
    stop = StopToken()
    t0 = time.perf_counter()
    res = run_sweep(spec, tmp_path / "out", workers=workers, stop=stop)
    elapsed = time.perf_counter() - t0
    assert calls == [(n, stop, before)]
    assert (res.stopped, res.stop_reason, res.written, res.complete) == (True, "test", 0, False)
    assert 0 < res.wall <= elapsed  # the time it took, measured from its start
    assert [p.name for p in (tmp_path / "out").iterdir()] == [".p.parquet.lock"]  # only the lock


@pytest.mark.parametrize("when", ["before", "cluster", "scheduler"])
def test_a_stop_without_a_reason_stops_it_all_the_same(tmp_path, monkeypatch, when):
    """``stop`` is anything with ``is_set()``, a plain threading.Event too: its stop has no reason
    (None), whether it came before the sweep, while its LocalCluster started or while the
    scheduler was checked."""
    import threading

    spec = spec_of({"key": "seed", "values": [0]})
    stop = threading.Event()
    if when == "before":
        stop.set()

    def stopped_meanwhile(*args):
        stop.set()
        return None if when == "cluster" else False

    monkeypatch.setattr(engine, "local_cluster", stopped_meanwhile)
    monkeypatch.setattr(engine, "check_scheduler", stopped_meanwhile)
    scheduler = "tcp://127.0.0.1:1" if when == "scheduler" else None
    res = run_sweep(spec, tmp_path / "out", scheduler=scheduler, stop=stop)
    assert (res.stopped, res.stop_reason, res.written) == (True, None, 0)
    assert not (tmp_path / "out" / "p.parquet").exists()
    if when == "before":  # nothing was done: every count and time is 0
        assert (res.total, res.skipped, res.workers, res.batches, res.parts, res.dashboard, res.complete) == (
            spec.runs, 0, 0, 0, [], None, False)
        assert (res.wall, res.run_wall, res.busy, res.task_wall, res.task_cpu) == (0.0,) * 5


def test_a_stop_waits_for_a_stuck_batch_no_longer_than_the_grace(tmp_path, monkeypatch):
    """After a stop the sweep waits ``STOP_GRACE`` for the running batches, also when none of them
    ever ends (a stuck worker): it returns while the run is still held, with what it has."""
    import threading

    held, release, ended = threading.Event(), threading.Event(), threading.Event()
    original = engine.run_one

    def stuck(run, batch, *args):  # the worker runs in this process: it calls the module's run_one
        held.set()
        release.wait(60)
        ended.set()
        return original(run, batch, *args)

    monkeypatch.setattr(engine, "run_one", stuck)
    monkeypatch.setattr(engine, "STOP_GRACE", 0.2)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    stop = StopToken()

    def stop_once_held():
        if held.wait(30):  # the first run is under way, and will not end
            stop.set("test")

    threading.Thread(target=stop_once_held, daemon=True).start()
    with in_process_cluster(1) as one:
        try:
            res = run_sweep(spec, tmp_path / "out", scheduler=one.scheduler_address, stop=stop)
            returned_while_held = not ended.is_set()
        finally:
            release.set()
    assert returned_while_held
    assert (res.stopped, res.stop_reason, res.written, res.complete) == (True, "test", 0, False)
    assert not (tmp_path / "out" / "ds.parquet").exists() and stages(tmp_path / "out") == []


def interrupt_at(n, calls):
    """An on_batch that raises KeyboardInterrupt at its n-th call (a second signal while the
    sweep waits)."""
    def on_batch(done, todo):
        calls.append(done)
        if len(calls) == n:
            raise KeyboardInterrupt

    return on_batch


def test_an_interrupted_fresh_run_commits_its_rows_as_incomplete(finished, cluster, tmp_path):
    out = copy_of(finished, tmp_path)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    calls = []
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, scheduler=cluster, batch=2, flush_seconds=3600, on_batch=interrupt_at(3, calls))
    root = dataset.dataset_path(out, "ds")
    keys = keys_of(root)
    assert len(keys) == len(set(keys)) == calls[-1] == 6  # the rows of the 3 batches taken, the old ones replaced
    assert dataset.read_meta(root)["complete"] is False and stages(out) == []


def test_an_interrupted_resume_keeps_its_rows_and_one_before_a_row_keeps_the_dataset(finished, cluster, tmp_path):
    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    for p in root.glob("controller=*/part-*.parquet"):
        p.unlink()
    spec = load_sweep(make_spec(tmp_path / "spec"))
    calls = []
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, scheduler=cluster, resume=True, batch=2, flush_seconds=3600,
                  on_batch=interrupt_at(2, calls))
    assert len(keys_of(root)) == 4 and dataset.read_meta(root)["complete"] is False

    out2 = copy_of(finished, tmp_path / "two")
    before = snapshot(out2)

    def on_start(info):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out2, scheduler=cluster, on_start=on_start)
    assert snapshot(out2) == before and stages(out2) == []


def test_a_sweep_holds_the_datasets_lock_while_it_runs(cluster, tmp_path):
    spec = load_sweep(make_spec(tmp_path / "spec"))
    root = dataset.dataset_path(tmp_path / "out", "ds")
    refused = []

    def on_batch(done, todo):
        with pytest.raises(dataset.DatasetBusy) as e:
            with dataset.writer_lock(root):
                pass
        refused.append(str(e.value))

    run_sweep(spec, tmp_path / "out", scheduler=cluster, on_batch=on_batch, batch=6)
    assert len(refused) == 2 and f"(pid {os.getpid()})" in refused[0]
    with dataset.writer_lock(root):  # released at the end
        pass
    with dataset.writer_lock(root):
        with pytest.raises(dataset.DatasetBusy):
            run_sweep(spec, tmp_path / "out", scheduler=cluster)


def test_a_bad_scheduler_leaves_the_previous_dataset_byte_for_byte(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    spec = load_sweep(make_spec(tmp_path / "spec"))
    with pytest.raises(engine.SchedulerError, match="tcp://127.0.0.1:1 is not a Dask scheduler that answers"):
        run_sweep(spec, out, scheduler="tcp://127.0.0.1:1")
    assert snapshot(out) == before
    assert stages(out) == []


def failing(spec):
    """``spec`` whose last point's scenario lacks the sweep's case: run_case raises on the worker."""
    bad = dataclasses.replace(spec.scenarios[-1], cases=("B",))
    return dataclasses.replace(spec, scenarios=(*spec.scenarios[:-1], bad))


def test_a_run_that_fails_at_run_time_leaves_the_previous_dataset_byte_for_byte(finished, cluster, tmp_path):
    """A task raises on the worker after the first batches were written to the staging folder: the
    staging folder is removed and the previous dataset is untouched."""
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    spec = failing(load_sweep(make_spec(tmp_path / "spec")))
    staged = []

    def on_batch(done, todo):
        staged.append(len(list(out.glob(".ds.parquet.*.tmp/controller=*/part-*.parquet"))))

    with pytest.raises(ValueError, match="is not one of scenario"):
        run_sweep(spec, out, scheduler=cluster, batch=1, flush_seconds=0, on_batch=on_batch)
    assert staged and max(staged) > 0, "nothing was written before the failure"
    assert snapshot(out) == before
    assert stages(out) == []


def test_a_resume_that_fails_keeps_the_rows_it_finished(finished, cluster, tmp_path):
    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    for p in root.glob("controller=*/part-*.parquet"):
        p.unlink()  # every row to run again
    spec = failing(load_sweep(make_spec(tmp_path / "spec")))
    dataset.write_meta(root, engine._meta(spec, None, 1))  # a dataset of this very sweep, none of its rows yet
    with pytest.raises(ValueError, match="is not one of scenario"):
        run_sweep(spec, out, scheduler=cluster, resume=True, batch=1, flush_seconds=3600)
    keys = keys_of(root)
    assert len(keys) == ROWS - 2 == len(set(keys))  # all but the last point's two rows: this sweep's, kept
    assert dataset.read_meta(root)["complete"] is False


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow  # long: in the slow suite, which CI runs too
def test_a_dask_scheduler_and_two_dask_workers_give_the_same_rows(small, tmp_path):
    _, local_root, spec = small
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
        res = run_sweep(spec, tmp_path / "out", scheduler=addr, workers=2)
        assert res.workers == 2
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


# -- resume: only the same sweep (refused before any cluster) -------------------------------------

@pytest.mark.parametrize("change, named", [
    (("stop = 5, num = 6", "stop = 6, num = 7"), "the points (6 there, 7 here)"),
    (("stop = 5, num = 6", "stop = 15, num = 6"), "the points (6 each, but not the same values)"),
    (('controllers = ["gsmpc", "single"]', 'controllers = ["gsmpc"]'), "the controllers (gsmpc, single there, "
                                                                         "gsmpc here)"),
    (('controllers = ["gsmpc", "single"]', 'controllers = ["lqr", "gsmpc"]'), "the controllers (gsmpc, single "
                                                                                "there, gsmpc, lqr here)"),
    (("x_d = 1.0", "x_d = 3.0"), "the contents of the base scenario 'base' (its scenario file was edited, or a "
                                 "shipped scenario changed)"),
    (("duration = 0.5", "duration = 0.6"), "the settings sweep.set ({'duration': 0.5} there, {'duration': 0.6} here)"),
    (('case = "A"', 'case = "B"'), "case ('A' there, 'B' here)"),
    (('case = "A"', 'case = "A"\nplant = "ode"'), "plant ('mujoco' there, 'ode' here)"),
    (('case = "A"', 'case = "A"\nstop_on_fall = false'), "stop_on_fall (True there, False here)"),
    (('name = "base"', 'name = "other"'), "the base scenario ('base' there, 'other' here)"),
])
def test_resume_refuses_another_sweep_naming_the_difference(finished, tmp_path, change, named):
    out = copy_of(finished, tmp_path)
    before = snapshot(out)
    old, new = change
    text, base = SPEC, BASE
    if old in base:
        base = base.replace(old, new)
        if "name" in old:
            text = text.replace('scenario = "base"', 'scenario = "other"')
    else:
        assert old in text
        text = text.replace(old, new)
    spec = load_sweep(make_spec(tmp_path / "spec", text, base))
    root = dataset.dataset_path(out, "ds")
    t0 = time.monotonic()
    with pytest.raises(dataset.DatasetMismatch) as e:
        run_sweep(spec, out, resume=True)
    assert time.monotonic() - t0 < 5
    assert str(e.value) == (f"{root} holds a different sweep: {named} differ; --resume needs the same sweep, or run "
                            "without --resume to replace it")
    assert snapshot(out) == before, "_sweep.json or a part was rewritten"


def test_resume_names_every_difference_at_once(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    text = SPEC.replace('case = "A"', 'case = "B"\nplant = "ode"').replace('["gsmpc", "single"]', '["gsmpc"]')
    with pytest.raises(dataset.DatasetMismatch) as e:
        run_sweep(load_sweep(make_spec(tmp_path / "spec", text)), out, resume=True)
    assert ("holds a different sweep: the controllers (gsmpc, single there, gsmpc here); case ('A' there, 'B' here); "
            "plant ('mujoco' there, 'ode' here) differ;") in str(e.value)


def test_resume_refuses_other_axis_types_or_columns(finished, tmp_path):
    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    spec = load_sweep(make_spec(tmp_path / "spec"))
    meta = dataset.read_meta(root)
    dataset.write_meta(root, {**meta, "axes": {"seed": "float64"}})
    with pytest.raises(dataset.DatasetMismatch) as e:
        engine._check_resumable(root, spec)
    assert "holds a different sweep: the axes' types ({'seed': 'float64'} there, {'seed': 'int64'} here) differ" in str(
        e.value)
    dataset.write_meta(root, {**meta, "metrics": {"fell": 1, "settle_time": 2}})
    with pytest.raises(dataset.DatasetMismatch) as e:
        engine._check_resumable(root, spec)
    assert f"the columns (fell, settle_time there, {', '.join(dataset.METRICS)} here) differ" in str(e.value)
    dataset.write_meta(root, {k: v for k, v in meta.items() if k != "metrics"})  # no columns at all
    with pytest.raises(dataset.DatasetMismatch) as e:
        engine._check_resumable(root, spec)
    assert f"holds a different sweep: the columns ( there, {', '.join(dataset.METRICS)} here) differ;" in str(e.value)
    dataset.write_meta(root, meta)
    assert engine._check_resumable(root, spec) is True
    assert engine._check_resumable(tmp_path / "none.parquet", spec) is False


def test_resume_refuses_a_dataset_it_cannot_check(finished, tmp_path):
    spec = load_sweep(make_spec(tmp_path / "spec"))
    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    again = "--resume needs the same sweep, or run without --resume to replace it"
    meta = json.loads((root / dataset.META_FILE).read_text())
    for fingerprint in (None, {"version": 0}, "x"):
        doc = dict(meta)
        if fingerprint is None:
            del doc["fingerprint"]  # as an older version wrote it
        else:
            doc["fingerprint"] = fingerprint
        (root / dataset.META_FILE).write_text(json.dumps(doc))
        with pytest.raises(dataset.DatasetMismatch) as e:
            run_sweep(spec, out, resume=True)
        assert str(e.value) == (f"{root} was written by an older gsmpc, without the sweep's fingerprint in _sweep.json: "
                                "--resume cannot check that it is the same sweep; run without --resume to replace it")
    (root / dataset.META_FILE).write_text("{")
    with pytest.raises(dataset.DatasetMismatch) as e:
        run_sweep(spec, out, resume=True)
    assert str(e.value).startswith(f"{root}: its _sweep.json cannot be read (") and str(e.value).endswith(f"); {again}")
    (root / dataset.META_FILE).unlink()
    with pytest.raises(dataset.DatasetMismatch) as e:
        run_sweep(spec, out, resume=True)
    assert str(e.value) == (f"{root} has no _sweep.json: it is not a sweep's dataset that --resume can check; {again}")


def test_resume_refuses_a_dataset_with_a_row_twice(finished, tmp_path):
    spec = load_sweep(make_spec(tmp_path / "spec"))
    out = copy_of(finished, tmp_path)
    root = dataset.dataset_path(out, "ds")
    part = sorted(root.glob("controller=gsmpc/part-*.parquet"))[0]
    shutil.copy(part, part.with_name("part-copy.parquet"))  # as two writers without the lock left it
    with pytest.raises(dataset.DatasetMismatch) as e:
        run_sweep(spec, out, resume=True)
    assert str(e.value) == (f"{root} holds 6 row(s) twice (written by an older gsmpc without the writer's lock); run "
                            "without --resume to replace it")


# -- the command's default: a LocalCluster of its own ---------------------------------------------

@pytest.mark.parametrize("dashboard", [None, False])  # None: as this machine has it
def test_a_local_cluster_is_started_and_stopped_with_the_sweep(tmp_path, monkeypatch, dashboard):
    if dashboard is not None:  # a LocalCluster that cannot serve its dashboard has no link
        monkeypatch.setattr(engine, "dashboard_available", lambda: dashboard)
    spec = load_sweep(make_spec(tmp_path / "spec", SPEC.replace("num = 6", "num = 2")))
    before = child_pids()
    starts = []
    res = run_sweep(spec, tmp_path / "out", workers=1, on_start=starts.append)
    assert (res.written, res.workers, res.complete) == (4, 1, True)
    assert dataset.read_meta(res.path)["scheduler"] == "local" and dataset.read_meta(res.path)["workers"] == 1
    assert starts[0]["scheduler"].startswith("tcp://127.0.0.1:") and starts[0]["workers"] == 1
    assert (res.dashboard is not None) == engine.dashboard_available()
    assert child_pids() == before, "a worker process outlived the sweep"
