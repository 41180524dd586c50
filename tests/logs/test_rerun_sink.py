"""RerunRecorder: verify the .rrd with the rerun CLI, read it back, stream to a headless server."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rerun.chunk as rrc

from gsmpc.logs.rerun_sink import PLOTTED_FIELDS, RerunRecorder, series_path
from gsmpc.logs.scene import FORCE_SCALE
from fakes import fake_info, fake_rows, feed
from rerun_util import free_port, port_open, read_rrd, rerun_server, scalars, silent_server, stop_server, verify

EVENTS = [(1.0, "switch to MPC 1", "info"), (2.0, "disturbance starts", "warning")]


def run_cases(rec: RerunRecorder, cases: str = "ABCD", n: int = 200) -> dict[str, list[dict]]:
    data = {}
    for i, case in enumerate(cases):
        rows = fake_rows(n, phase=float(i))
        rec.begin_case(fake_info(case))
        feed(rec, rows, EVENTS)
        rec.end_case({"rmse_x": 0.1 * (i + 1)})
        data[case] = rows
    return data












def test_rrd_is_valid_and_holds_the_series(tmp_path):
    path = tmp_path / "fake_xd40" / "fake_xd40.rrd"
    rec = RerunRecorder(path, "fake_xd40")
    data = run_cases(rec)
    assert not path.exists()  # still the .part until close()
    rec.close()
    rec.close()  # idempotent
    assert path.is_file() and not list(path.parent.glob("*.part"))
    verify(path)

    reader = rrc.RrdReader(path)
    (recording,) = reader.recordings()
    assert recording.application_id == "gsmpc"
    assert recording.recording_id == rec.recording_id
    assert len(reader.blueprints()) == 1

    series, statics = read_rrd(path)
    for case, rows in data.items():
        t_rows = np.array([int(round(r["t"] * 1e9)) for r in rows])
        for field in ("x", "theta", "u", "controller", "x_dot", "f_M", "fallback"):
            t, v = scalars(series, series_path(case, field))
            np.testing.assert_array_equal(t, t_rows)
            np.testing.assert_array_equal(v, [float(r[field]) for r in rows])

        # 3D: the cart moves with x, the pole turns by theta about (0, -1, 0), the arrow is u
        t, comps = series[f"/world/{case}/cart"]
        np.testing.assert_array_equal(t, t_rows)
        tr = np.array(comps["Transform3D:translation"], dtype=float).reshape(-1, 3)
        np.testing.assert_allclose(tr, [[r["x"], 0, 0] for r in rows], rtol=0, atol=1e-5)
        _, comps = series[f"/world/{case}/cart/pole"]
        q = np.array(comps["Transform3D:quaternion"], dtype=float).reshape(-1, 4)
        th = np.array([r["theta"] for r in rows])
        np.testing.assert_allclose(q, np.column_stack(
            [0 * th, -np.sin(th / 2), 0 * th, np.cos(th / 2)]), atol=1e-6)
        _, comps = series[f"/world/{case}/cart/force"]
        vec = np.array(comps["Arrows3D:vectors"], dtype=float).reshape(-1, 3)
        np.testing.assert_allclose(vec[:, 0], [r["u"] * FORCE_SCALE for r in rows], atol=1e-5)

        # the events, then the end-of-case line
        t, comps = series[f"/cases/{case}/events"]
        texts = [v[0] for v in comps["TextLog:text"]]
        assert texts[:2] == [f"[{case}] {text}" for _, text, _ in EVENTS]
        assert [v[0] for v in comps["TextLog:level"]][:2] == ["INFO", "WARN"]
        assert list(t[:2]) == [int(round(e[0] * 1e9)) for e in EVENTS]
        assert texts[2].startswith(f"[{case}] finished")

    # static styling and scene: one SeriesLines per series, named after the case
    static_paths = {ch.entity_path for ch in statics}
    for case in data:
        for field, _ in PLOTTED_FIELDS:
            assert "/" + series_path(case, field) in static_paths
        for part in ("rail", "target", "cart", "cart/pole"):
            assert f"/world/{case}/{part}" in static_paths
    names = {}
    for ch in statics:
        if ch.entity_path.startswith("/cases/") and ch.entity_path.endswith("/x"):
            names[ch.entity_path] = ch.to_record_batch().column("SeriesLines:names").to_pylist()
    assert names == {f"/cases/{c}/x": [[c]] for c in data}


def test_cases_side_by_side_in_y(tmp_path):
    path = tmp_path / "s.rrd"
    rec = RerunRecorder(path, "s")
    run_cases(rec, n=10)
    rec.close()
    _, statics = read_rrd(path)
    offsets = {}
    for ch in statics:
        if ch.entity_path.count("/") == 2 and ch.entity_path.startswith("/world/"):
            tr = ch.to_record_batch().column("Transform3D:translation").to_pylist()[0]
            offsets[ch.entity_path] = tuple(np.ravel(tr))
    assert offsets == {f"/world/{c}": (0.0, float(i), 0.0) for i, c in enumerate("ABCD")}


def test_interrupted_run_keeps_the_buffered_rows(tmp_path):
    path = tmp_path / "int.rrd"
    rec = RerunRecorder(path, "int")
    run_cases(rec, cases="A", n=40)
    rec.begin_case(fake_info("B"))
    rows_b = fake_rows(25)
    for row in rows_b:
        rec.record(row)
    assert not path.exists()
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    finally:
        rec.close()  # without end_case
    verify(path)
    series, _ = read_rrd(path)
    assert len(scalars(series, "cases/A/x")[1]) == 40
    _, x_b = scalars(series, "cases/B/x")
    np.testing.assert_array_equal(x_b, [r["x"] for r in rows_b])
    _, comps = series["/cases/B/events"]
    assert "interrupted after 25 steps" in comps["TextLog:text"][-1][0]


def test_no_viewer_listening_warns_once_and_finishes(tmp_path, capfd):
    port = free_port()  # closed again: nothing listens there
    path = tmp_path / "nv.rrd"
    t0 = time.perf_counter()
    rec = RerunRecorder(path, "nv", connect_url=f"rerun+http://127.0.0.1:{port}/proxy")
    assert not rec.live
    run_cases(rec, cases="AB", n=100)
    rec.close()
    elapsed = time.perf_counter() - t0
    assert elapsed < 10.0, f"took {elapsed:.1f} s"
    err = capfd.readouterr().err
    warnings_ = [line for line in err.splitlines() if "warning" in line.lower()]
    assert len(warnings_) == 1, err
    assert str(port) in warnings_[0]
    verify(path)
    series, _ = read_rrd(path)
    assert len(scalars(series, "cases/B/u")[1]) == 100


def test_stream_to_a_headless_server(tmp_path, capfd):
    saved = tmp_path / "received.rrd"
    with rerun_server(save=saved) as (port, server):
        path = tmp_path / "live.rrd"
        t0 = time.perf_counter()
        rec = RerunRecorder(path, "live", connect_url=f"rerun+http://127.0.0.1:{port}/proxy",
                            live_every=20)
        assert rec.live
        data = run_cases(rec, cases="AB", n=120)
        rec.close()
        assert time.perf_counter() - t0 < 10.0
        assert not rec.live
        assert "warning" not in capfd.readouterr().err.lower()
        verify(path)  # the file is complete regardless of the stream

        # What the server received (and saved): the same series, sent in batches of 20 rows.
        deadline = time.monotonic() + 10.0
        while True:
            got = None
            if saved.exists():
                try:
                    series, _ = read_rrd(saved)
                    got = scalars(series, "cases/B/x")[1]
                except (KeyError, ValueError, OSError):
                    got = None
            if got is not None and len(got) == len(data["B"]):
                break
            if time.monotonic() > deadline:
                pytest.fail(f"the server received {0 if got is None else len(got)} of "
                            f"{len(data['B'])} rows of cases/B/x")
            time.sleep(0.1)
        np.testing.assert_array_equal(got, [r["x"] for r in data["B"]])
        _, x_a = scalars(series, "cases/A/x")
        np.testing.assert_array_equal(x_a, [r["x"] for r in data["A"]])
        assert server.poll() is None  # still serving
    assert not port_open(port), "the rerun server is still running"


def gsmpc_warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("gsmpc: warning")]


def test_viewer_that_goes_away_mid_run(tmp_path, capfd):
    with rerun_server() as (port, server):
        path = tmp_path / "gone.rrd"
        t0 = time.perf_counter()
        rec = RerunRecorder(path, "gone", connect_url=f"rerun+http://127.0.0.1:{port}/proxy",
                            close_timeout=2.0)
        assert rec.live
        run_cases(rec, cases="A", n=100)
        stop_server(server)
        run_cases(rec, cases="B", n=100)
        rec.close()
        elapsed = time.perf_counter() - t0
    assert elapsed < 10.0, f"took {elapsed:.1f} s"
    assert len(gsmpc_warnings(capfd.readouterr().err)) <= 1
    verify(path)
    series, _ = read_rrd(path)
    assert len(scalars(series, "cases/B/x")[1]) == 100


def test_peer_that_does_not_speak_grpc(tmp_path, capfd):
    """Something accepts the TCP connection but never answers: the run must not wait for it."""
    with silent_server() as port:
        path = tmp_path / "mute.rrd"
        t0 = time.perf_counter()
        rec = RerunRecorder(path, "mute", connect_url=f"rerun+http://127.0.0.1:{port}/proxy",
                            close_timeout=1.0)
        run_cases(rec, cases="AB", n=50)
        rec.close()
        elapsed = time.perf_counter() - t0
    assert elapsed < 10.0, f"took {elapsed:.1f} s"
    assert len(gsmpc_warnings(capfd.readouterr().err)) == 1
    verify(path)
    series, _ = read_rrd(path)
    assert len(scalars(series, "cases/B/u")[1]) == 50
