"""The Foxglove side of the MCAP log: the protobuf schemas registered with a writer
(register_schema), the frames of /tf and their hand-rolled, fixed-layout FrameTransforms encoding
(FrameTransformsLayout), the JSON mapping of a run's rows for /state (state_json_schema and the
column-at-a-time JSON texts), event levels, timestamps and metadata strings."""

from __future__ import annotations

import functools
import json
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.well_known import SchemaEncoding
from mcap_protobuf.schema import build_file_descriptor_set

__all__ = ["LEVELS", "TF_LAYOUT", "json_texts", "set_stamp", "stringify", "to_ns", "state_json_schema", "register_schema", "FrameTransformsLayout", "FRAME_WORLD", "FRAME_CART",
           "FRAME_PIVOT", "FRAME_POLE"]

FRAME_WORLD, FRAME_CART, FRAME_PIVOT, FRAME_POLE = "world", "cart", "pole_pivot", "pole"


LEVELS = {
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


def to_ns(t: float) -> int:
    ns = int(round(float(t) * 1e9))
    if ns < 0:
        raise ValueError(f"MCAP times are unsigned: sim time t = {t!r} s < 0")
    return ns


def set_stamp(stamp: Any, ns: int) -> None:
    stamp.seconds, stamp.nanos = divmod(ns, 1_000_000_000)


def stringify(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return json.dumps([v if isinstance(v, (int, float, str, bool)) or v is None else str(v)
                           for v in value])
    return str(value)


@functools.lru_cache(maxsize=None)
def _descriptor_set(cls: Any) -> bytes:
    """The serialized FileDescriptorSet of a protobuf message class (built once per process)."""
    return build_file_descriptor_set(message_class=cls).SerializeToString()


def register_schema(writer: Any, cls: Any) -> int:
    """Register a protobuf message class's schema with an MCAP writer; returns its id."""
    return writer.register_schema(name=cls.DESCRIPTOR.full_name, encoding=SchemaEncoding.Protobuf,
                                  data=_descriptor_set(cls))


class FrameTransformsLayout:
    """A foxglove.FrameTransforms of fixed transforms (parent, child) encoded for many rows at once.

    Every field is written, zeros included, and the Timestamp's seconds and nanos as 5-byte
    varints (padded with continuation bits, which every protobuf parser reads as the same value),
    so each message has the same length and the variable bytes the same offsets: the messages of
    a whole case are a numpy array filled a column at a time. ``encode`` gives what protobuf's
    own SerializeToString gives after parsing (tests/logs/test_mcap_sink.py decodes them with it, and
    tests/system/test_viewers.py with protobufjs).
    """

    def __init__(self, frames: tuple[tuple[str, str], ...]) -> None:
        self.frames = frames
        buf = bytearray()
        self.offsets: list[dict[str, int]] = []
        for parent, child in frames:
            body = bytearray()
            at: dict[str, int] = {}
            body += b"\x0a\x0c\x08"  # timestamp (12 bytes): seconds
            at["seconds"] = len(body)
            body += b"\x80\x80\x80\x80\x00\x10"  # 5-byte varint, then nanos
            at["nanos"] = len(body)
            body += b"\x80\x80\x80\x80\x00"
            for tag, text in ((0x12, parent), (0x1A, child)):
                raw = text.encode()
                body += bytes((tag, len(raw))) + raw
            body += b"\x22\x1b"  # translation: x, y, z doubles
            for name, tag in (("tx", 0x09), ("ty", 0x11), ("tz", 0x19)):
                body += bytes((tag,))
                at[name] = len(body)
                body += b"\x00" * 8
            body += b"\x2a\x24"  # rotation: x, y, z, w doubles
            for name, tag in (("qx", 0x09), ("qy", 0x11), ("qz", 0x19), ("qw", 0x21)):
                body += bytes((tag,))
                at[name] = len(body)
                body += b"\x00" * 8
            if len(body) > 127:
                raise ValueError("frame names too long for the fixed layout")
            buf += bytes((0x0A, len(body)))
            self.offsets.append({k: v + len(buf) for k, v in at.items()})
            buf += body
        self.template = bytes(buf)

    @staticmethod
    def _varint5(values: np.ndarray) -> np.ndarray:
        """(n, 5) uint8: each value < 2**35 as a 5-byte varint."""
        v = values.astype(np.uint64)
        out = np.empty((v.size, 5), dtype=np.uint8)
        for k in range(5):
            out[:, k] = ((v >> np.uint64(7 * k)) & np.uint64(0x7F)).astype(np.uint8)
        out[:, :4] |= 0x80
        return out

    def encode(self, stamp_ns: np.ndarray, values: list[dict[str, np.ndarray]]) -> list[bytes]:
        """One message per row: ``stamp_ns`` [ns since the epoch] for every transform, and per
        transform the arrays (or scalars) of tx, ty, tz, qx, qy, qz, qw."""
        n = len(stamp_ns)
        size = len(self.template)
        arr = np.tile(np.frombuffer(self.template, dtype=np.uint8), (n, 1))
        ns = np.asarray(stamp_ns, dtype=np.int64)
        sec, nanos = self._varint5(ns // 1_000_000_000), self._varint5(ns % 1_000_000_000)
        if n and int(ns.max()) // 1_000_000_000 >= 2**35:
            raise ValueError("timestamps beyond the year 3058 do not fit the fixed layout")
        for at, vals in zip(self.offsets, values):
            arr[:, at["seconds"]:at["seconds"] + 5] = sec
            arr[:, at["nanos"]:at["nanos"] + 5] = nanos
            for name, v in vals.items():
                col = np.broadcast_to(np.asarray(v, dtype="<f8"), (n,))
                arr[:, at[name]:at[name] + 8] = np.ascontiguousarray(col).view(np.uint8).reshape(n, 8)
        blob = arr.tobytes()
        return [blob[k:k + size] for k in range(0, n * size, size)]


TF_LAYOUT = FrameTransformsLayout(((FRAME_WORLD, FRAME_CART), (FRAME_CART, FRAME_PIVOT),
                                    (FRAME_PIVOT, FRAME_POLE)))

def json_texts(kind: str, values: Any) -> list[str]:
    """One column of /state rows as JSON texts (NaN and infinities as null)."""
    if kind == "number":
        a = np.asarray(values, dtype=np.float64)
        out = list(map(float.__repr__, a.tolist()))
        if not np.isfinite(a).all():
            for k in np.flatnonzero(~np.isfinite(a)).tolist():
                out[k] = "null"
        return out
    if kind == "integer":
        return list(map(str, np.asarray(values).astype(np.int64).tolist()))
    if kind == "boolean":
        return ["true" if v else "false" for v in np.asarray(values).astype(bool).tolist()]
    cache: dict[Any, str] = {}
    return [cache[v] if v in cache else cache.setdefault(v, json.dumps(str(v))) for v in values]
