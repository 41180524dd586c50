"""MCAP log writer for Foxglove: one file per case, ``<out_dir>/<case>.mcap``.

Channels. ``log_time`` = ``publish_time`` = the run's wall-clock start (``CaseInfo.start_time_ns``,
also in the ``case`` metadata) + the simulation time t, in ns since the Unix epoch, so that a
viewer's clock shows when the run was made; the timestamps inside the protobuf messages carry the
same instant, and the simulation time itself is the ``t`` of every /state row. In one time step
the messages come in the order /tf, /scene, /state, so that the frames exist before the scene
uses them.

=========  ==========================  =========================================================
topic      schema                      content
=========  ==========================  =========================================================
/tf        foxglove.FrameTransforms    world -> cart (translation (x, 0, 0)), cart -> pole_pivot
                                       (rotation about the hinge axis (0, -1, 0) by theta) and
                                       pole_pivot -> pole (translation (0, 0, l): the pole frame
                                       sits at the pole's centre of mass); every control step
/scene     foxglove.SceneUpdate        rail and x_d marker (frame world), cart (frame cart),
                                       pole and bob (frame pole), force arrow for u (frame cart,
                                       1 m per 100 N); every entity in every message, at
                                       SCENE_RATE (10 Hz), frame-locked
/log       foxglove.Log                one line per event() (controller switch, disturbance ...)
/state     JSON (jsonschema)           every logged field of the run's row, one per step
/video     foxglove.CompressedVideo    with --video only: the rendered plant (gsmpc.logs.video),
                                       H.264 Annex B, one frame per message at its sim time
=========  ==========================  =========================================================

The /scene messages repeat all entities at SCENE_RATE: Foxglove restores only the latest message
of a topic when it seeks, so an entity sent once at t = 0 would vanish after a seek. Between two
scenes the frame-locked entities follow /tf, which comes at every step.

Metadata records: ``case`` (scenario, case, plant, controller, seed, x_d, duration, Ts, operating
angles, l), ``settings`` (the controller settings), ``versions`` (package versions), and at
end_case ``result`` (the metrics, plus ``interrupted`` = ``true``/``false`` and ``rows``).
All values are strings, as MCAP requires.

A case is written to ``<case>.mcap.part`` and renamed to ``<case>.mcap`` only after the summary
and index are written (end_case, or close() for a case still open). A process killed hard leaves
only the ``.part`` file.

The file format is gsmpc.logs.mcap_file and the Foxglove encoding gsmpc.logs.foxglove; this
module writes a case with them and re-exports the names it always had (state_json_schema,
verify_mcap, the FRAME_* names).
"""

from __future__ import annotations

import json
import math
import operator
import os
import sys
from pathlib import Path
from typing import IO, Any

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType

from .. import __version__ as gsmpc_version
from ..files import WriteError, commit, discard, temp_path
from .foxglove import (FRAME_CART, FRAME_PIVOT, FRAME_POLE, FRAME_WORLD, LEVELS, TF_LAYOUT,  # noqa: F401
                       json_texts, set_stamp, stringify, to_ns, register_schema, state_json_schema)
from .mcap_file import McapFileWriter, verify_mcap  # noqa: F401
from .records import CaseInfo, RecorderSink
from .scene import ARROW_OFFSET, COLORS, FORCE_SCALE, GEOMETRY

__all__ = ["McapRecorder", "McapSink", "state_json_schema", "verify_mcap", "TOPIC_TF", "TOPIC_SCENE",
           "TOPIC_LOG", "TOPIC_STATE", "TOPIC_VIDEO",
           "SCENE_RATE", "scene_period_ns", "FRAME_WORLD", "FRAME_CART", "FRAME_PIVOT", "FRAME_POLE"]

TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene"
TOPIC_LOG = "/log"
TOPIC_STATE = "/state"
TOPIC_VIDEO = "/video"
#: frame_id of the /video frames: the MJCF camera they are drawn from.
FRAME_VIDEO = "camera_track"

#: Rate of the /scene messages [Hz]. The scene's entities are frame-locked to the frames that
#: /tf moves at every control step, so the cart and pole move at the control rate whatever this
#: rate is; only the force arrow's length follows u at this rate. 10 Hz keeps the arrow smooth
#: to the eye and a seek in Foxglove finds a scene at most 0.1 s back, at a fifth of the cost of
#: a scene per 50 Hz step.
SCENE_RATE = 10.0


def scene_period_ns(rate: float, Ts: float) -> int:
    """The interval between two /scene messages [ns]: 1/rate, but never below one control step."""
    return max(int(round(1e9 / float(rate))), int(round(float(Ts) * 1e9)))


class _CaseFile:
    """The MCAP file of one case, open for writing under its ``.part`` name. The rows and events
    are kept as they come (one tuple per row) and written at finish, in one pass."""

    def __init__(self, out_dir: Path, info: CaseInfo, compression: CompressionType,
                 chunk_size: int) -> None:
        self.info = info
        self.final_path = out_dir / f"{info.case}.mcap"
        self.part_path = temp_path(self.final_path)
        self._start_ns = int(info.start_time_ns)
        if self._start_ns < 0:
            raise ValueError(f"start_time_ns must be >= 0, got {self._start_ns}")
        self._scene_period_ns = scene_period_ns(SCENE_RATE, info.Ts)
        self._fields = info.logged_fields
        self._names = tuple(f.name for f in self._fields)
        self._get = operator.itemgetter(*self._names)
        self._rows: list[tuple] = []
        self._events: list[tuple[int, int, str, int]] = []
        self._video: list[tuple[int, bytes]] = []  # (sim time [ns], H.264 access unit)
        self._file: IO[bytes] = open(self.part_path, "wb")
        try:
            self._writer = McapFileWriter(self._file, compression=compression, chunk_size=chunk_size,
                                          library=f"gsmpc {gsmpc_version} (mcap-python)")
            self._open_channels()
            self._write_case_metadata()
            self._build_messages()
        except BaseException:
            self._file.close()
            raise

    @property
    def rows(self) -> int:
        return len(self._rows)

    # -- setup ---------------------------------------------------------------------------------

    def _open_channels(self) -> None:
        w = self._writer

        def proto_channel(topic: str, cls: Any) -> int:
            schema_id = register_schema(w, cls)
            return w.register_channel(topic=topic, message_encoding=MessageEncoding.Protobuf,
                                      schema_id=schema_id)

        self._ch_tf = proto_channel(TOPIC_TF, FrameTransforms)
        self._ch_scene = proto_channel(TOPIC_SCENE, SceneUpdate)
        self._ch_log = proto_channel(TOPIC_LOG, Log)
        state_schema = w.register_schema(
            name="gsmpc.State", encoding=SchemaEncoding.JSONSchema,
            data=json.dumps(state_json_schema(self._fields), indent=None).encode(),
        )
        self._ch_state = w.register_channel(topic=TOPIC_STATE,
                                            message_encoding=MessageEncoding.JSON,
                                            schema_id=state_schema)

    def _write_case_metadata(self) -> None:
        i = self.info
        self._writer.add_metadata("case", {
            "scenario": i.scenario,
            "case": i.case,
            "plant": i.plant,
            "controller": i.controller,
            "seed": str(i.seed),
            "x_d": repr(float(i.x_d)),
            "duration": repr(float(i.duration)),
            "Ts": repr(float(i.Ts)),
            **{str(k): json.dumps(v) if not isinstance(v, str) else v for k, v in i.controller_info.items()},
            "pole_half_length": repr(float(i.pole_half_length)),
            "start_time_ns": str(int(i.start_time_ns)),
            "units": "x_d, l: m; duration, Ts: s; angles: rad; start_time_ns: ns since the Unix epoch",
        })
        self._writer.add_metadata("settings", {str(k): stringify(v)
                                               for k, v in i.settings.items()})
        self._writer.add_metadata("versions", {str(k): stringify(v)
                                               for k, v in i.versions.items()})

    def _build_messages(self) -> None:
        l = float(self.info.pole_half_length)
        x_d = float(self.info.x_d)

        scene = SceneUpdate()

        def entity(eid: str, frame: str) -> Any:
            e = scene.entities.add(id=eid, frame_id=frame, frame_locked=True)
            e.lifetime.seconds = 0  # 0 = until replaced
            e.lifetime.nanos = 0
            return e

        def color(msg: Any, r: float, g: float, b: float, a: float = 1.0) -> None:
            msg.color.r, msg.color.g, msg.color.b, msg.color.a = r, g, b, a

        rail = entity("rail", "world")
        c = rail.cubes.add()
        c.pose.position.x, c.pose.position.y, c.pose.position.z = GEOMETRY.rail_center
        c.pose.orientation.w = 1.0
        c.size.x, c.size.y, c.size.z = (2 * h for h in GEOMETRY.rail_half_size)
        color(c, *COLORS["rail"])

        target = entity("target", "world")
        cyl = target.cylinders.add()
        cyl.pose.position.x, cyl.pose.position.y, cyl.pose.position.z = x_d, 0.0, l + 0.1
        cyl.pose.orientation.w = 1.0
        cyl.size.x, cyl.size.y, cyl.size.z = 0.03, 0.03, 2 * l + 0.4
        cyl.bottom_scale = cyl.top_scale = 1.0
        color(cyl, *COLORS["target"], 0.6)
        txt = target.texts.add(billboard=True, font_size=14.0, scale_invariant=True,
                               text=f"x_d = {x_d:g} m")
        txt.pose.position.x, txt.pose.position.z = x_d, 2 * l + 0.45
        txt.pose.orientation.w = 1.0
        color(txt, *COLORS["target"])

        cart = entity("cart", "cart")
        c = cart.cubes.add()
        c.pose.orientation.w = 1.0
        c.size.x, c.size.y, c.size.z = (2 * h for h in GEOMETRY.cart_half_size)
        color(c, *COLORS["cart"])
        txt = cart.texts.add(billboard=True, font_size=14.0, scale_invariant=True,
                             text=f"case {self.info.case}")
        txt.pose.position.z = -0.25
        txt.pose.orientation.w = 1.0
        color(txt, 1.0, 1.0, 1.0)

        pole = entity("pole", "pole")
        cyl = pole.cylinders.add()
        # the pole frame is at the centre of mass: the pole runs from (0, 0, -l) (the pivot) to (0, 0, l)
        cyl.pose.orientation.w = 1.0
        cyl.size.x = cyl.size.y = 2 * GEOMETRY.pole_radius
        cyl.size.z = 2 * l
        cyl.bottom_scale = cyl.top_scale = 1.0
        color(cyl, *COLORS["pole"])
        sph = pole.spheres.add()
        # the point mass, at the frame's origin
        sph.pose.orientation.w = 1.0
        sph.size.x = sph.size.y = sph.size.z = 2 * GEOMETRY.bob_radius
        color(sph, *COLORS["bob"])

        self._force = entity("force", "cart")
        self._arrow_proto = {
            "shaft_diameter": 0.02,
            "head_diameter": 0.05,
        }
        self._scene = scene

        self._log = Log(name=f"gsmpc/{self.info.scenario}/{self.info.case}")

    # -- writing -------------------------------------------------------------------------------

    def _set_force(self, u: float) -> None:
        arrows = self._force.arrows
        length = abs(u) * FORCE_SCALE if math.isfinite(u) else 0.0
        if length < 1e-6:
            del arrows[:]
            return
        if not arrows:
            a = arrows.add(**self._arrow_proto)
            a.pose.position.x, a.pose.position.y, a.pose.position.z = ARROW_OFFSET
            a.color.r, a.color.g, a.color.b, a.color.a = *COLORS["force"], 1.0
        a = arrows[0]
        head = min(0.08, 0.4 * length)
        a.head_length = head
        a.shaft_length = length - head
        # The arrow points along +x of its pose: turn it half a turn about z for u < 0.
        if u >= 0:
            a.pose.orientation.z, a.pose.orientation.w = 0.0, 1.0
        else:
            a.pose.orientation.z, a.pose.orientation.w = 1.0, 0.0

    def record(self, row: dict[str, Any]) -> None:
        try:
            self._rows.append(self._get(row))
        except KeyError as exc:
            missing = [name for name in self._names if name not in row]
            raise KeyError(f"record(): row lacks the field(s) {missing}") from exc

    def event(self, t: float, text: str, level: str) -> None:
        # kept with the number of rows before it: written in the order the calls came
        self._events.append((len(self._rows), self._start_ns + to_ns(max(0.0, float(t))),
                             str(text), LEVELS.get(str(level).lower(), Log.INFO)))

    def add_video(self, path: Path) -> None:
        """The frames of a case's MP4 (gsmpc.logs.video) as /video messages at their sim times."""
        from .video import annexb_frames

        self._video = [(int(round(t * 1e9)), data) for t, data, _ in annexb_frames(path)]

    def _video_messages(self):
        """(sim time [ns], channel, data) of the /video messages, in time order."""
        if not self._video:
            return []
        from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo

        schema_id = register_schema(self._writer, CompressedVideo)
        ch = self._writer.register_channel(topic=TOPIC_VIDEO, message_encoding=MessageEncoding.Protobuf,
                                           schema_id=schema_id)
        msg = CompressedVideo(frame_id=FRAME_VIDEO, format="h264")
        out = []
        for t_ns, data in self._video:
            set_stamp(msg.timestamp, self._start_ns + t_ns)
            msg.data = data
            out.append((t_ns, ch, msg.SerializeToString()))
        return out

    def _state_texts(self, columns: dict[str, Any]) -> list[bytes]:
        """The /state messages: every row as JSON, formatted a column at a time."""
        template = "{" + ",".join(json.dumps(f.name).replace("%", "%%") + ":%s" for f in self._fields) + "}"
        texts = [json_texts(f.kind, columns[f.name]) for f in self._fields]
        return [(template % row).encode() for row in zip(*texts)]

    def _messages(self, columns: dict[str, Any], n: int, video: list):
        """(channel, log_time, data) of the whole case in time order; in one time step: the
        events logged before the row, /tf, /scene (when due), /state."""
        t_ns = np.rint(np.asarray(columns["t"], dtype=np.float64) * 1e9)
        if n and t_ns.min() < 0:
            raise ValueError(f"MCAP times are unsigned: sim time t = {t_ns.min() * 1e-9!r} s < 0")
        t_ns = t_ns.astype(np.int64)
        log_ns = (t_ns + self._start_ns).tolist()
        states = self._state_texts(columns)
        # /tf: world -> cart, cart -> pole_pivot (rotation about (0, -1, 0) by theta = rotation
        # about +y by -theta: q = (0, -sin(theta/2), 0, cos(theta/2))), pole_pivot -> pole
        # (constant, (0, 0, l)): the pole frame sits at the pole's centre of mass, so the frame
        # labels of cart and pole stand apart in a viewer.
        half = 0.5 * np.asarray(columns["theta"], dtype=np.float64)
        l = float(self.info.pole_half_length)
        tfs = TF_LAYOUT.encode(t_ns + self._start_ns, [
            {"tx": np.asarray(columns["x"], dtype=np.float64), "ty": 0.0, "tz": 0.0,
             "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0},
            {"tx": 0.0, "ty": 0.0, "tz": 0.0, "qx": 0.0, "qy": -np.sin(half), "qz": 0.0, "qw": np.cos(half)},
            {"tx": 0.0, "ty": 0.0, "tz": l, "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0},
        ])
        us = np.asarray(columns["u"], dtype=np.float64).tolist()
        events = self._events
        e = 0
        v = 0
        ch_tf, ch_scene, ch_state, ch_log = self._ch_tf, self._ch_scene, self._ch_state, self._ch_log
        scene = self._scene
        t_ns = t_ns.tolist()
        period, due = self._scene_period_ns, 0
        for k in range(n):
            while e < len(events) and events[e][0] <= k:
                yield ch_log, events[e][1], self._log_bytes(events[e])
                e += 1
            ns = log_ns[k]
            yield ch_tf, ns, tfs[k]
            if t_ns[k] >= due:
                sec, nanos = divmod(ns, 1_000_000_000)
                due = t_ns[k] + period
                self._set_force(us[k])
                for ent in scene.entities:
                    ent.timestamp.seconds = sec
                    ent.timestamp.nanos = nanos
                yield ch_scene, ns, scene.SerializeToString()
            yield ch_state, ns, states[k]
            while v < len(video) and video[v][0] <= t_ns[k]:
                yield video[v][1], self._start_ns + video[v][0], video[v][2]
                v += 1
        for ev in events[e:]:
            yield ch_log, ev[1], self._log_bytes(ev)
        for t, ch, data in video[v:]:
            yield ch, self._start_ns + t, data

    def _log_bytes(self, ev: tuple[int, int, str, int]) -> bytes:
        msg = self._log
        set_stamp(msg.timestamp, ev[1])
        msg.level = ev[3]
        msg.message = ev[2]
        return msg.SerializeToString()

    def finish(self, metrics: dict[str, Any], interrupted: bool) -> Path:
        """Write the result metadata, the summary and index; rename to the final name."""
        try:
            n = len(self._rows)
            columns = dict(zip(self._names, zip(*self._rows))) if n else {name: () for name in self._names}
            video = self._video_messages()  # registers /video before the chunks
            self._writer.add_messages(self._messages(columns, n, video))
            result = {str(k): stringify(v) for k, v in metrics.items()}
            result["interrupted"] = "true" if interrupted else "false"
            result["rows"] = str(n)
            self._writer.add_metadata("result", result)
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        except BaseException as e:
            self.abandon()
            if isinstance(e, (KeyboardInterrupt, SystemExit)):
                raise
            raise WriteError(f"could not write {self.final_path}: {getattr(e, 'strerror', None) or e}") from e
        return commit(self.part_path, self.final_path, verify_mcap)

    def abandon(self) -> None:
        """Close the file without finishing it, and remove it."""
        try:
            self._file.close()
        except OSError:
            pass
        discard(self.part_path)


class McapSink(RecorderSink):
    """The MCAP log as a per-case sink: ``<out_dir>/<case>.mcap`` (see the module docstring)."""

    @classmethod
    def for_run(cls, ctx) -> "McapSink":
        return cls(ctx.out_dir)

    def __init__(self, out_dir: Path, **kw) -> None:
        super().__init__(McapRecorder(out_dir, **kw))
        self.target = f"{Path(out_dir) / 'CASE.mcap'}"

    def begin(self, info: CaseInfo) -> None:
        self.target = str(self.recorder.out_dir / f"{info.case}.mcap")
        super().begin(info)
        self.record = self.recorder.current_record()  # one call per row, straight to the case file

    def finish(self, result: Any) -> list[Path]:
        self.__dict__.pop("record", None)  # the bound record() of begin() ends with the case
        for path in getattr(result, "files", ()):
            if Path(path).suffix == ".mp4":  # the case's video (gsmpc.logs.video), finished before
                self.recorder.add_video(Path(path))
        return super().finish(result)

    def abort(self) -> None:
        self.__dict__.pop("record", None)
        super().abort()


class McapRecorder:
    """Writes one MCAP file per case at ``out_dir/<case>.mcap`` (see the module docstring).

    Implements the recorder interface (begin_case, record, event, end_case, close). ``close()`` is idempotent; a case still open at close()
    is finished as interrupted. ``paths`` lists the files completed so far.
    """

    def __init__(self, out_dir: Path, *, compression: str = "zstd",
                 chunk_size: int = 1024 * 1024) -> None:
        self.out_dir = Path(out_dir)
        try:
            self._compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                                 "none": CompressionType.NONE}[compression]
        except KeyError:
            raise ValueError(f"compression must be 'zstd', 'lz4' or 'none', got {compression!r}")
        self._chunk_size = int(chunk_size)
        self._case: _CaseFile | None = None
        self._closed = False
        self.paths: list[Path] = []

    def begin_case(self, info: CaseInfo) -> None:
        if self._closed:
            raise RuntimeError("McapRecorder is closed")
        if self._case is not None:
            # The previous case was never ended: keep what it has, marked as interrupted.
            self.end_case({}, interrupted=True)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._case = _CaseFile(self.out_dir, info, self._compression, self._chunk_size)

    def _current(self) -> _CaseFile:
        if self._case is None:
            raise RuntimeError("McapRecorder: no case in progress (call begin_case first)")
        return self._case

    def record(self, row: dict[str, Any]) -> None:
        self._current().record(row)

    def current_record(self):
        """The record() of the case in progress, bound (valid until its end_case)."""
        return self._current().record

    def event(self, t: float, text: str, level: str = "info") -> None:
        self._current().event(t, text, level)

    def add_video(self, path: Path) -> None:
        """Put the frames of the case's MP4 into its /video channel (written at end_case)."""
        self._current().add_video(path)

    def end_case(self, metrics: dict[str, Any], interrupted: bool = False) -> None:
        case = self._case
        if case is None:
            return
        self._case = None
        self.paths.append(case.finish(dict(metrics or {}), bool(interrupted)))

    def abandon(self) -> None:
        """Drop the case in progress (its temporary file is removed) and close."""
        case, self._case = self._case, None
        if case is not None:
            case.abandon()
        self._closed = True

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        case = self._case
        if case is not None:
            try:
                self.end_case({}, interrupted=True)
            except Exception as exc:  # never mask the exception that led to close()
                case.abandon()
                print(f"gsmpc: warning: could not finish {case.part_path}: {exc}",
                      file=sys.stderr)

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close()
