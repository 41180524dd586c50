"""McapRecorder: read the files back (mcap reader + protobuf decoder) and check them field by field."""

from __future__ import annotations

import gc
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from gsmpc.logs.mcap_sink import SCENE_RATE, TOPIC_VIDEO, McapRecorder, scene_period_ns, state_json_schema
from gsmpc.logs.scene import FORCE_SCALE
from fakes import EVENTS, FIELDS, TS, fake_info, fake_rows, feed

#: A wall-clock start of the run [ns since the Unix epoch] (2025-06-15T14:46:40.123456789Z).
START_NS = 1_750_000_000_123_456_789

PROTO_TOPICS = {"/tf": "foxglove.FrameTransforms", "/scene": "foxglove.SceneUpdate",
                "/log": "foxglove.Log"}


def write_case(out: Path, case: str = "A", rows: list[dict] | None = None,
               metrics: dict | None = None) -> list[dict]:
    rows = fake_rows() if rows is None else rows
    rec = McapRecorder(out)
    rec.begin_case(fake_info(case, start_time_ns=START_NS))
    feed(rec, rows, EVENTS)
    rec.end_case(metrics if metrics is not None else {"rmse_x": 0.25, "settled": True})
    rec.close()
    return rows


def read_all(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        raw = [(schema, channel, message) for schema, channel, message in reader.iter_messages()]
        f.seek(0)
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages(topics=list(PROTO_TOPICS)))
        f.seek(0)
        metadata = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    return summary, raw, decoded, metadata


def ns(t: float) -> int:
    """log_time of sim time t [s]: the run's start plus t."""
    return START_NS + int(round(t * 1e9))


def scene_rows(rows: list[dict]) -> list[dict]:
    """The rows at which a /scene is due: the first, then one per scene period."""
    period = scene_period_ns(SCENE_RATE, TS)
    due, out = 0, []
    for r in rows:
        t = int(round(r["t"] * 1e9))
        if t >= due:
            out.append(r)
            due = t + period
    return out


def stamp_ns(stamp) -> int:
    return stamp.seconds * 1_000_000_000 + stamp.nanos


def rotate(q, v):
    """Rotate v by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    qv = np.array([x, y, z])
    v = np.asarray(v, dtype=float)
    return v + 2.0 * np.cross(qv, np.cross(qv, v) + w * v)


@pytest.fixture
def case_a(tmp_path):
    rows = write_case(tmp_path)
    return tmp_path / "A.mcap", rows


def test_file_is_final_and_has_summary(case_a, tmp_path):
    path, _ = case_a
    assert path.is_file()
    assert not list(tmp_path.glob("*.part"))
    summary, *_ = read_all(path)
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 2 * 200 + len(scene_rows(fake_rows())) + len(EVENTS)
    assert summary.statistics.message_start_time == START_NS


def test_channels_and_schemas(case_a):
    summary, *_ = read_all(case_a[0])
    by_topic = {ch.topic: ch for ch in summary.channels.values()}
    assert set(by_topic) == {"/tf", "/scene", "/log", "/state"}
    for topic, name in PROTO_TOPICS.items():
        ch = by_topic[topic]
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "protobuf"
        assert (schema.name, schema.encoding) == (name, "protobuf")
    st = by_topic["/state"]
    schema = summary.schemas[st.schema_id]
    assert st.message_encoding == "json"
    assert schema.encoding == "jsonschema"
    assert json.loads(schema.data) == state_json_schema(FIELDS)


def test_state_schema_is_built_from_fields():
    schema = state_json_schema(FIELDS)
    jsonschema.validators.validator_for(schema).check_schema(schema)
    assert list(schema["properties"]) == [f.name for f in FIELDS]
    assert schema["required"] == [f.name for f in FIELDS]
    for f in FIELDS:
        prop = schema["properties"][f.name]
        # a single type string: Foxglove's JSON Schema reader rejects type lists
        assert prop["type"] == f.kind
        assert prop["unit"] == f.unit
        assert prop["description"].startswith(f.description)
        if f.unit:
            assert prop["description"].endswith(f"[{f.unit}]")


def test_state_messages_validate_and_equal_the_rows(case_a):
    path, rows = case_a
    summary, raw, _, _ = read_all(path)
    schema = json.loads(next(s for s in summary.schemas.values() if s.name == "gsmpc.State").data)
    validator = jsonschema.validators.validator_for(schema)(schema)
    states = [(m, json.loads(m.data)) for _, ch, m in raw if ch.topic == "/state"]
    assert len(states) == len(rows)
    for (msg, state), row in zip(states, rows):
        validator.validate(state)
        assert state == row  # every field, exactly (floats round-trip through JSON)
        assert msg.log_time == msg.publish_time == ns(row["t"])


def test_log_times_are_the_start_plus_sim_time(case_a):
    path, rows = case_a
    _, raw, _, meta = read_all(path)
    times: dict[str, list[int]] = {}
    for _, ch, m in raw:
        assert m.publish_time == m.log_time
        times.setdefault(ch.topic, []).append(m.log_time)
    expected = [ns(r["t"]) for r in rows]
    assert expected[0] == START_NS == int(meta["case"]["start_time_ns"])
    for topic in ("/tf", "/state"):
        assert times[topic] == expected
    assert times["/scene"] == [ns(r["t"]) for r in scene_rows(rows)]
    assert len(times["/scene"]) == pytest.approx(rows[-1]["t"] * SCENE_RATE, abs=1.5)
    assert times["/log"] == [ns(t) for t, _, _ in EVENTS]
    for seq in times.values():
        assert all(a <= b for a, b in zip(seq, seq[1:]))


def test_tf_comes_before_what_uses_its_frames(case_a):
    path, _ = case_a
    with open(path, "rb") as f:
        order = [(m.log_time, ch.topic) for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]
    first_tf = min(k for k, (_, topic) in enumerate(order) if topic == "/tf")
    assert all(topic not in ("/scene", "/state") for _, topic in order[:first_tf])
    seen_tf = set()
    for t, topic in order:  # within one time step too: /tf, then /scene and /state
        if topic == "/tf":
            seen_tf.add(t)
        elif topic in ("/scene", "/state"):
            assert t in seen_tf, (t, topic)


def test_frame_transforms_animate_cart_and_pole(case_a):
    path, rows = case_a
    _, _, decoded, _ = read_all(path)
    tfs = [d for d in decoded if d.channel.topic == "/tf"]
    assert len(tfs) == len(rows)
    for d, row in zip(tfs, rows):
        cart, pivot, pole = d.decoded_message.transforms
        assert (cart.parent_frame_id, cart.child_frame_id) == ("world", "cart")
        assert (pivot.parent_frame_id, pivot.child_frame_id) == ("cart", "pole_pivot")
        assert (pole.parent_frame_id, pole.child_frame_id) == ("pole_pivot", "pole")
        assert stamp_ns(cart.timestamp) == stamp_ns(pivot.timestamp) == stamp_ns(pole.timestamp) \
            == d.message.log_time == ns(row["t"])
        assert (cart.translation.x, cart.translation.y, cart.translation.z) == (row["x"], 0, 0)
        # the pole frame: at the centre of mass, l = 0.5 m up the pole from the pivot
        assert (pole.translation.x, pole.translation.y, pole.translation.z) == (0, 0, 0.5)
        assert (pole.rotation.x, pole.rotation.y, pole.rotation.z, pole.rotation.w) == (0, 0, 0, 1)
        r = pivot.rotation
        q = (r.x, r.y, r.z, r.w)
        assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
        # the pole's axis: theta > 0 leans toward -x
        th = row["theta"]
        np.testing.assert_allclose(rotate(q, [0, 0, 1]), [-math.sin(th), 0, math.cos(th)],
                                   atol=1e-12)
        # and the hinge convention: rotation about (0, -1, 0) by theta
        np.testing.assert_allclose(rotate(q, [1, 0, 0]), [math.cos(th), 0, math.sin(th)],
                                   atol=1e-12)


def test_scene_has_every_entity_in_every_message(case_a):
    path, rows = case_a
    _, _, decoded, _ = read_all(path)
    scenes = [d for d in decoded if d.channel.topic == "/scene"]
    rows = scene_rows(rows)
    assert len(scenes) == len(rows)
    frames = {"rail": "world", "target": "world", "cart": "cart", "pole": "pole",
              "force": "cart"}
    for d, row in zip(scenes, rows):
        ents = {e.id: e for e in d.decoded_message.entities}
        assert set(ents) == set(frames)
        for eid, e in ents.items():
            assert e.frame_id == frames[eid]
            assert stamp_ns(e.timestamp) == d.message.log_time == ns(row["t"])
            assert e.frame_locked
            assert (e.lifetime.seconds, e.lifetime.nanos) == (0, 0)
        assert ents["rail"].cubes[0].size.x == pytest.approx(120.0)
        assert ents["cart"].cubes[0].size.x == pytest.approx(0.4)
        assert ents["pole"].cylinders[0].size.z == pytest.approx(1.0)
        # in the pole frame (at the centre of mass): the pole spans -l .. l, the point mass at 0
        assert ents["pole"].cylinders[0].pose.position.z == 0.0
        assert ents["pole"].spheres[0].pose.position.z == 0.0
        assert ents["target"].cylinders[0].pose.position.x == 40.0
        arrows = ents["force"].arrows
        if abs(row["u"]) * FORCE_SCALE < 1e-6:
            assert len(arrows) == 0
            continue
        (a,) = arrows
        assert a.shaft_length + a.head_length == pytest.approx(abs(row["u"]) * FORCE_SCALE)
        o = a.pose.orientation
        direction = rotate((o.x, o.y, o.z, o.w), [1, 0, 0])
        np.testing.assert_allclose(direction, [math.copysign(1.0, row["u"]), 0, 0], atol=1e-12)


def test_log_lines_at_the_events(case_a):
    path, _ = case_a
    _, _, decoded, _ = read_all(path)
    logs = [d for d in decoded if d.channel.topic == "/log"]
    levels = {"info": 2, "warning": 3, "error": 4}  # foxglove.Log.Level
    assert [(d.decoded_message.message, d.decoded_message.level) for d in logs] == [
        (text, levels[level]) for _, text, level in EVENTS]
    for d, (t, _, _) in zip(logs, EVENTS):
        assert stamp_ns(d.decoded_message.timestamp) == d.message.log_time == ns(t)


def test_metadata_records(case_a):
    path, _ = case_a
    _, _, _, meta = read_all(path)
    assert {"case", "settings", "versions", "result"} <= set(meta)
    case = meta["case"]
    assert case["scenario"] == "fake_xd40" and case["case"] == "A"
    assert case["plant"] == "mujoco" and case["controller"] == "gsmpc"
    assert int(case["seed"]) == 7
    assert float(case["x_d"]) == 40.0 and float(case["duration"]) == 4.0
    assert float(case["Ts"]) == TS
    assert json.loads(case["operating_angles"]) == [0.0, 0.1, 0.2]
    assert meta["settings"]["N"] == "20" and float(meta["settings"]["rho"]) == 0.5
    assert meta["versions"] == {"mujoco": "3.2.0", "osqp": "1.0.0"}
    result = meta["result"]
    assert result["interrupted"] == "false"
    assert float(result["rmse_x"]) == 0.25 and result["settled"] == "true"
    assert result["rows"] == "200"


def _rerun_exe() -> str | None:
    exe = shutil.which("rerun")
    if exe:
        return exe
    cand = Path(sys.executable).with_name("rerun")
    return str(cand) if cand.exists() else None


def test_rerun_mcap_check_accepts_the_file(case_a):
    exe = _rerun_exe()
    if exe is None:
        pytest.skip("the rerun CLI (from rerun-sdk) is not installed")
    probe = subprocess.run([exe, "mcap", "--help"], capture_output=True, text=True, timeout=30)
    if "check" not in probe.stdout:
        pytest.skip("this rerun CLI has no `rerun mcap check`")
    res = subprocess.run([exe, "mcap", "check", str(case_a[0])], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    status = {}
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 4 and parts[3].startswith("/"):
            status[parts[3]] = parts[0]
    assert status == {"/tf": "ok", "/scene": "ok", "/log": "ok", "/state": "ok"}, res.stdout


def test_four_cases_four_files(tmp_path):
    rec = McapRecorder(tmp_path / "scen")
    rows = fake_rows(30)
    for case in "ABCD":
        rec.begin_case(fake_info(case))
        for row in rows:
            rec.record(row)
        rec.end_case({"case_metric": case})
    rec.close()
    rec.close()  # idempotent
    assert sorted(p.name for p in (tmp_path / "scen").iterdir()) == [
        "A.mcap", "B.mcap", "C.mcap", "D.mcap"]
    assert rec.paths == [tmp_path / "scen" / f"{c}.mcap" for c in "ABCD"]
    for case in "ABCD":
        _, raw, _, meta = read_all(tmp_path / "scen" / f"{case}.mcap")
        assert meta["case"]["case"] == case
        assert meta["result"]["case_metric"] == case
        assert sum(1 for _, ch, _ in raw if ch.topic == "/state") == 30


def test_interrupted_case_is_finished_and_marked(tmp_path):
    rec = McapRecorder(tmp_path)
    rec.begin_case(fake_info("A"))
    for row in fake_rows(50):
        rec.record(row)
    rec.end_case({"rmse_x": 1.5}, interrupted=True)
    rec.close()
    assert not list(tmp_path.glob("*.part"))
    summary, raw, _, meta = read_all(tmp_path / "A.mcap")
    assert summary is not None
    assert meta["result"]["interrupted"] == "true"
    assert meta["result"]["rows"] == "50"
    assert sum(1 for _, ch, _ in raw if ch.topic == "/state") == 50


def test_close_without_end_case_finishes_the_open_case(tmp_path):
    rec = McapRecorder(tmp_path)
    rec.begin_case(fake_info("B"))
    for row in fake_rows(20):
        rec.record(row)
    try:
        raise KeyboardInterrupt  # what a Ctrl-C in the sim loop looks like to a `finally`
    except KeyboardInterrupt:
        pass
    finally:
        rec.close()
    rec.close()
    assert not list(tmp_path.glob("*.part"))
    summary, _, _, meta = read_all(tmp_path / "B.mcap")
    assert summary is not None
    assert summary.statistics.message_count == 40 + len(scene_rows(fake_rows(20)))
    assert meta["result"]["interrupted"] == "true"


def test_unfinished_case_exists_only_as_part(tmp_path):
    rec = McapRecorder(tmp_path)
    rec.begin_case(fake_info("C"))
    for row in fake_rows(20):
        rec.record(row)
    assert [p.name.split(".")[0] for p in tmp_path.glob("C.*.mcap.part")] == ["C"]
    assert not (tmp_path / "C.mcap").exists()
    del rec  # abandoned, as by a process killed hard: nothing may appear under the final name
    gc.collect()
    assert not (tmp_path / "C.mcap").exists()
    assert len(list(tmp_path.glob("C.*.mcap.part"))) == 1


def test_numpy_values_and_non_finite_numbers(tmp_path):
    rows = fake_rows(5)
    np_rows = []
    for row in rows:
        r = dict(row)
        r["x"] = np.float64(row["x"])
        r["controller"] = np.int64(row["controller"])
        r["qp_iter"] = np.int32(row["qp_iter"])
        r["fallback"] = np.bool_(row["fallback"])
        np_rows.append(r)
    np_rows[3]["solve_time"] = float("nan")
    write_case(tmp_path, rows=np_rows)
    _, raw, _, _ = read_all(tmp_path / "A.mcap")
    states = [json.loads(m.data) for _, ch, m in raw if ch.topic == "/state"]
    for i, (state, row) in enumerate(zip(states, rows)):
        if i == 3:
            assert state["solve_time"] is None  # JSON has no NaN
            state["solve_time"] = row["solve_time"]
        assert state == row
        assert type(state["controller"]) is int and type(state["fallback"]) is bool


def test_missing_field_is_an_error(tmp_path):
    rec = McapRecorder(tmp_path)
    rec.begin_case(fake_info())
    row = fake_rows(1)[0]
    del row["u"]
    with pytest.raises(KeyError, match="'u'"):
        rec.record(row)
    rec.close()


def test_foxglove_layout_matches_the_channels():
    layout_path = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"
    layout = json.loads(layout_path.read_text())
    panels = layout["configById"]

    def leaves(node):
        if isinstance(node, str):
            return [node]
        assert node["direction"] in ("row", "column")
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    field_names = {f.name for f in FIELDS}
    plotted = set()
    for pid, cfg in panels.items():
        kind = pid.split("!")[0]
        if kind == "Plot":
            for p in cfg["paths"]:
                topic, field = p["value"].split(".", 1)
                assert topic == "/state" and field in field_names, p["value"]
                plotted.add(field)
            # the legend sits beside or above the plot, not over it, and shows no values
            assert cfg["legendDisplay"] in ("top", "left"), pid
            assert not cfg["showPlotValuesInLegend"], pid
        elif kind == "3D":
            assert {"/tf", "/scene"} <= set(cfg["topics"])
            assert cfg["followTf"] in ("world", "cart")
            assert {k.removeprefix("frame:") for k in cfg["transforms"]} == {"world", "cart", "pole_pivot", "pole"}
        elif kind == "RosOut":  # Foxglove's Log panel
            assert cfg["topicToRender"] == "/log"
        elif kind == "Image":  # the rendered plant of --video
            assert cfg["imageMode"]["imageTopic"] == TOPIC_VIDEO
        else:
            pytest.fail(f"unexpected panel {pid}")
    assert {"x", "theta", "u", "controller"} <= plotted
    assert {pid.split("!")[0] for pid in panels} == {"3D", "Plot", "RosOut", "Image"}


def test_foxglove_layout_titles_legends_and_frames():
    """Titles for Foxglove and Lichtblick alike; legends above the plots in a narrow sidebar; the
    3D panel preloads /tf, so the followed frame `cart` exists from the first frame on."""
    layout = json.loads((Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json").read_text())
    for pid, cfg in layout["configById"].items():
        assert cfg["foxglovePanelTitle"] and cfg["lichtblickPanelTitle"] == cfg["foxglovePanelTitle"], pid
        if pid.startswith("Plot!"):
            assert cfg["legendDisplay"] == "top" and cfg["sidebarDimension"] <= 120, pid
    three = layout["configById"]["3D!gsmpc"]
    assert three["followTf"] == "cart" and three["followMode"] == "follow-position"
    assert three["scene"]["transforms"]["enablePreloading"] is True
