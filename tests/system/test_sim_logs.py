"""The study's logs end to end through the CLI: MCAP equals CSV, switches, live streaming."""

import csv
import json
import subprocess
import sys
import time

import numpy as np
from mcap.reader import make_reader

from rerun_util import free_port, read_rrd, rerun_server, scalars, verify


def sim(tmp_path, *args, timeout=120):
    cmd = [sys.executable, "-m", "gsmpc.sim", "--out", str(tmp_path), "--quiet", "--no-figure", *args]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return r, time.perf_counter() - t0


def test_mcap_state_equals_csv_and_switches_turn_logs_off(tmp_path):
    before = time.time_ns()
    r, _ = sim(tmp_path / "on", "--scenario", "pulse_xd1", "--case", "B", "--duration", "10")
    assert r.returncode == 0, r.stderr
    d = tmp_path / "on" / "pulse_xd1"
    with open(d / "B.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(d / "B.mcap", "rb") as fh:
        msgs = [json.loads(m.data) for _, ch, m in make_reader(fh).iter_messages(topics=["/state"])]
    assert len(msgs) == len(rows)
    for k in ("t", "x", "theta", "u", "f_m", "x_ref"):
        np.testing.assert_array_equal([m[k] for m in msgs], [float(row[k]) for row in rows])
    assert [m["controller"] for m in msgs] == [int(row["controller"]) for row in rows]
    with open(d / "B.mcap", "rb") as fh:  # log_time: the run's wall-clock start + sim time
        reader = make_reader(fh)
        start = int({m.name: m.metadata for m in reader.iter_metadata()}["case"]["start_time_ns"])
        fh.seek(0)
        times = [m.log_time for _, _, m in make_reader(fh).iter_messages(topics=["/state"])]
    assert before <= start <= time.time_ns()
    assert times == [start + round(float(row["t"]) * 1e9) for row in rows]
    with open(d / "B.mcap", "rb") as fh:  # the pulse's start and end are in the log channel
        logs = [m for _, ch, m in make_reader(fh).iter_messages(topics=["/log"])]
    assert len(logs) >= 2
    verify(d / "pulse_xd1.rrd")

    r, _ = sim(tmp_path / "off", "--scenario", "pulse_xd1", "--case", "A", "--duration", "2",
               "--no-mcap", "--no-rerun")
    assert r.returncode == 0, r.stderr
    d = tmp_path / "off" / "pulse_xd1"
    assert (d / "A.csv").is_file() and not list(d.glob("*.mcap")) and not list(d.glob("*.rrd"))


def test_no_viewer_listening_warns_once_and_finishes(tmp_path):
    port = free_port()  # nothing listens here
    r, elapsed = sim(tmp_path, "--scenario", "gauss_xd1", "--duration", "2", "--jobs", "2",
                     "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy", timeout=60)
    assert r.returncode == 0, r.stderr
    warnings = [ln for ln in r.stderr.splitlines() if "warning" in ln.lower()]
    assert len(warnings) == 1 and "not streaming" in warnings[0], r.stderr
    assert elapsed < 30.0
    verify(tmp_path / "gauss_xd1" / "gauss_xd1.rrd")


def test_stream_a_run_live_to_a_headless_viewer(tmp_path):
    saved = tmp_path / "received.rrd"
    with rerun_server(save=saved) as (port, _):
        r, elapsed = sim(tmp_path / "runs", "--scenario", "gauss_xd1", "--duration", "2", "--jobs", "2",
                         "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy", timeout=60)
        assert r.returncode == 0, r.stderr
        assert "warning" not in r.stderr.lower(), r.stderr
        d = tmp_path / "runs" / "gauss_xd1"
        verify(d / "gauss_xd1.rrd")
        with open(d / "C.csv", newline="") as fh:
            x_c = [float(row["x"]) for row in csv.DictReader(fh)]
        deadline = time.monotonic() + 10.0
        while True:  # the worker processes streamed every case as it ran
            try:
                series, _ = read_rrd(saved)
                got = {c: scalars(series, f"cases/{c}/x")[1] for c in "ABCD"}
            except (KeyError, ValueError, OSError):
                got = {}
            if len(got) == 4 and all(len(v) == len(x_c) for v in got.values()):
                break
            assert time.monotonic() < deadline, {c: len(v) for c, v in got.items()}
            time.sleep(0.1)
        np.testing.assert_allclose(got["C"], x_c, rtol=0, atol=0)


def test_rerun_connect_and_no_rerun_conflict(tmp_path):
    r, _ = sim(tmp_path, "--scenario", "gauss_xd1", "--no-rerun", "--rerun-connect", "9876")
    assert r.returncode == 2 and "--no-rerun" in r.stderr
