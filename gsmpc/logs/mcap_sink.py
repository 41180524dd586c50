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
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import IO, Any

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from .. import __version__ as gsmpc_version
from .files import WriteError, commit, discard, temp_path
from .records import CaseInfo
from .scene import ARROW_OFFSET, COLORS, FORCE_SCALE, GEOMETRY

__all__ = ["McapRecorder", "McapSink", "state_json_schema", "verify_mcap", "TOPIC_TF", "TOPIC_SCENE",
           "TOPIC_LOG", "TOPIC_STATE",
           "SCENE_RATE", "scene_period_ns", "FRAME_WORLD", "FRAME_CART", "FRAME_PIVOT", "FRAME_POLE"]

TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene"
TOPIC_LOG = "/log"
TOPIC_STATE = "/state"

FRAME_WORLD, FRAME_CART, FRAME_PIVOT, FRAME_POLE = "world", "cart", "pole_pivot", "pole"

#: Rate of the /scene messages [Hz]. The scene's entities are frame-locked to the frames that
#: /tf moves at every control step, so the cart and pole move at the control rate whatever this
#: rate is; only the force arrow's length follows u at this rate. 10 Hz keeps the arrow smooth
#: to the eye and a seek in Foxglove finds a scene at most 0.1 s back, at a fifth of the cost of
#: a scene per 50 Hz step.
SCENE_RATE = 10.0


def scene_period_ns(rate: float, Ts: float) -> int:
    """The interval between two /scene messages [ns]: 1/rate, but never below one control step."""
    return max(int(round(1e9 / float(rate))), int(round(float(Ts) * 1e9)))

_LEVELS = {
    "debug": Log.DEBUG,
    "info": Log.INFO,
    "warn": Log.WARNING,
    "warning": Log.WARNING,
    "error": Log.ERROR,
    "fatal": Log.FATAL,
    "critical": Log.FATAL,
}

_JSON_TYPES = {"number", "integer", "string", "boolean"}


def state_json_schema(fields) -> dict[str, Any]:
    """JSON Schema of a /state message, built from a run's record ``fields``.

    Each property has a single ``type`` (Foxglove's JSON-Schema reader accepts no type lists), a
    ``description`` ending in the unit, and the unit again in a ``unit`` keyword ("" when the field
    has none). NaN and infinities, which JSON cannot represent, are written as ``null``.
    """
    properties: dict[str, Any] = {}
    for f in fields:
        if f.kind not in _JSON_TYPES:
            raise ValueError(f"field {f.name!r}: unsupported kind {f.kind!r}")
        description = f"{f.description} [{f.unit}]" if f.unit else f.description
        properties[f.name] = {"type": f.kind, "description": description, "unit": f.unit}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "gsmpc.State",
        "title": "gsmpc.State",
        "description": "State, input and controller status of the cart-inverted pendulum at one "
        "control step (gsmpc.logs.records)",
        "type": "object",
        "properties": properties,
        "required": [f.name for f in fields],
        "additionalProperties": False,
    }


def _to_ns(t: float) -> int:
    ns = int(round(float(t) * 1e9))
    if ns < 0:
        raise ValueError(f"MCAP times are unsigned: sim time t = {t!r} s < 0")
    return ns


def _set_stamp(stamp: Any, ns: int) -> None:
    stamp.seconds, stamp.nanos = divmod(ns, 1_000_000_000)


def _json_number(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _json_integer(v: Any) -> int:
    return int(v)


def _json_boolean(v: Any) -> bool:
    return bool(v)


def _json_string(v: Any) -> str:
    return str(v)


_COERCE = {"number": _json_number, "integer": _json_integer, "boolean": _json_boolean,
           "string": _json_string}


def _stringify(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return json.dumps([v if isinstance(v, (int, float, str, bool)) or v is None else str(v)
                           for v in value])
    return str(value)


class _CaseFile:
    """The MCAP file of one case, open for writing under its ``.part`` name."""

    def __init__(self, out_dir: Path, info: CaseInfo, compression: CompressionType,
                 chunk_size: int) -> None:
        self.info = info
        self.final_path = out_dir / f"{info.case}.mcap"
        self.part_path = temp_path(self.final_path)
        self.rows = 0
        self._start_ns = int(info.start_time_ns)
        if self._start_ns < 0:
            raise ValueError(f"start_time_ns must be >= 0, got {self._start_ns}")
        self._scene_period_ns = scene_period_ns(SCENE_RATE, info.Ts)
        self._next_scene_ns = 0
        self._fields = info.logged_fields
        self._coerce = [(f.name, _COERCE[f.kind]) for f in self._fields]
        self._file: IO[bytes] = open(self.part_path, "wb")
        try:
            self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression)
            self._writer.start(profile="", library=f"gsmpc {gsmpc_version} (mcap-python)")
            self._open_channels()
            self._write_case_metadata()
            self._build_messages()
        except BaseException:
            self._file.close()
            raise

    # -- setup ---------------------------------------------------------------------------------

    def _open_channels(self) -> None:
        w = self._writer
        self._seq: dict[int, int] = {}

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
        for ch in (self._ch_tf, self._ch_scene, self._ch_log, self._ch_state):
            self._seq[ch] = 0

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
        self._writer.add_metadata("settings", {str(k): _stringify(v)
                                               for k, v in i.settings.items()})
        self._writer.add_metadata("versions", {str(k): _stringify(v)
                                               for k, v in i.versions.items()})

    def _build_messages(self) -> None:
        l = float(self.info.pole_half_length)
        x_d = float(self.info.x_d)

        tf = FrameTransforms()
        self._tf_cart = tf.transforms.add(parent_frame_id=FRAME_WORLD, child_frame_id=FRAME_CART)
        self._tf_cart.rotation.w = 1.0
        self._tf_pivot = tf.transforms.add(parent_frame_id=FRAME_CART, child_frame_id=FRAME_PIVOT)
        self._tf_pivot.rotation.w = 1.0
        # The pole frame sits at the pole's centre of mass, l up the pole from the pivot: the
        # frame labels of cart and pole then stand apart in a viewer.
        self._tf_pole = tf.transforms.add(parent_frame_id=FRAME_PIVOT, child_frame_id=FRAME_POLE)
        self._tf_pole.rotation.w = 1.0
        self._tf_pole.translation.z = l
        self._tf = tf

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
        self._u_last: float | None = None

        self._log = Log(name=f"gsmpc/{self.info.scenario}/{self.info.case}")

    # -- writing -------------------------------------------------------------------------------

    def _add(self, channel: int, ns: int, data: bytes) -> None:
        seq = self._seq[channel]
        self._seq[channel] = seq + 1
        self._writer.add_message(channel_id=channel, log_time=ns, data=data, publish_time=ns,
                                 sequence=seq)

    def _set_force(self, u: float) -> None:
        if u == self._u_last:
            return
        self._u_last = u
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
            state = {name: conv(row[name]) for name, conv in self._coerce}
        except KeyError as exc:
            missing = [f.name for f in self._fields if f.name not in row]
            raise KeyError(f"record(): row lacks the field(s) {missing}") from exc
        t_ns = _to_ns(row["t"])
        ns = self._start_ns + t_ns
        x = float(row["x"])
        theta = float(row["theta"])

        # /tf first, so that every frame exists before a message uses it. world -> cart,
        # cart -> pole_pivot (rotation about (0, -1, 0) by theta = rotation about +y by -theta:
        # q = (0, -sin(theta/2), 0, cos(theta/2))), pole_pivot -> pole (constant, (0, 0, l)).
        tc, tv, tp = self._tf_cart, self._tf_pivot, self._tf_pole
        _set_stamp(tc.timestamp, ns)
        _set_stamp(tv.timestamp, ns)
        _set_stamp(tp.timestamp, ns)
        tc.translation.x = x
        half = 0.5 * theta
        tv.rotation.y = -math.sin(half)
        tv.rotation.w = math.cos(half)
        self._add(self._ch_tf, ns, self._tf.SerializeToString())

        # /scene at SCENE_RATE: the entities are frame-locked, so /tf moves them in between.
        if t_ns >= self._next_scene_ns:
            self._next_scene_ns = t_ns + self._scene_period_ns
            self._set_force(float(row["u"]))
            for e in self._scene.entities:
                _set_stamp(e.timestamp, ns)
            self._add(self._ch_scene, ns, self._scene.SerializeToString())

        self._add(self._ch_state, ns,
                  json.dumps(state, separators=(",", ":"), allow_nan=False).encode())
        self.rows += 1

    def event(self, t: float, text: str, level: str) -> None:
        ns = self._start_ns + _to_ns(max(0.0, float(t)))
        msg = self._log
        _set_stamp(msg.timestamp, ns)
        msg.level = _LEVELS.get(str(level).lower(), Log.INFO)
        msg.message = str(text)
        self._add(self._ch_log, ns, msg.SerializeToString())

    def finish(self, metrics: dict[str, Any], interrupted: bool) -> Path:
        """Write the result metadata, the summary and index; rename to the final name."""
        try:
            result = {str(k): _stringify(v) for k, v in metrics.items()}
            result["interrupted"] = "true" if interrupted else "false"
            result["rows"] = str(self.rows)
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


def verify_mcap(path: Path) -> None:
    """Raise unless ``path`` is a complete MCAP file: it has its summary, and every message in it
    can be read back."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise WriteError(f"{path}: no MCAP summary (the file was cut short)")
        n = sum(1 for _ in reader.iter_messages())
    if n != summary.statistics.message_count:
        raise WriteError(f"{path}: {n} messages readable, the summary counts {summary.statistics.message_count}")


class McapSink:
    """The MCAP log as a per-case sink: ``<out_dir>/<case>.mcap`` (see the module docstring)."""

    @classmethod
    def for_run(cls, ctx) -> "McapSink":
        return cls(ctx.out_dir)

    def __init__(self, out_dir: Path, **kw) -> None:
        self._rec = McapRecorder(out_dir, **kw)

    def begin(self, info: CaseInfo) -> None:
        self._rec.begin_case(info)

    def record(self, row: dict[str, Any]) -> None:
        self._rec.record(row)

    def event(self, t: float, text: str, level: str = "info") -> None:
        self._rec.event(t, text, level)

    def finish(self, result: Any) -> list[Path]:
        n = len(self._rec.paths)
        self._rec.end_case(result.metrics, interrupted=result.interrupted)
        self._rec.close()
        return self._rec.paths[n:]

    def abort(self) -> None:
        self._rec.abandon()


class McapRecorder:
    """Writes one MCAP file per case at ``out_dir/<case>.mcap`` (see the module docstring).

    Implements ``gsmpc.records.Recorder``. ``close()`` is idempotent; a case still open at close()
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

    def event(self, t: float, text: str, level: str = "info") -> None:
        self._current().event(t, text, level)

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
