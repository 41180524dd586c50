"""The MCAP file format, as the logs write it: a minimal writer for files written in one go
(McapFileWriter: schemas, channels, metadata, zstd/lz4 chunks with their message indexes, the
summary and footer) and the check that a file is complete (verify_mcap). It knows nothing of
Foxglove or of a run's rows: gsmpc.logs.foxglove encodes the messages, gsmpc.logs.mcap_sink
writes a case."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC, CompressionType

from ..files import WriteError

__all__ = ["McapFileWriter", "verify_mcap", "ZSTD_LEVEL", "CompressionType"]


class McapFileWriter:
    """A minimal MCAP writer for files written in one go: schemas, channels and metadata go
    straight into the data section; messages are added in batches (``add_messages``) and packed
    into zstd/lz4 chunks with their message indexes; ``finish`` writes the summary (schemas,
    channels, statistics, chunk and metadata indexes, summary offsets) and the footer.

    The mcap package's Writer builds a record object per message (about 7 us per message here);
    this one packs a message's record header with one ``struct.pack``. The records follow the
    MCAP specification, and the mcap package's reader and the official TypeScript reader read
    the files (tests/logs/test_mcap_sink.py, tests/system/test_viewers.py). ``register_schema`` and
    ``register_channel`` have the signatures of mcap's Writer, so ``mcap_protobuf``'s
    ``register_schema(writer, cls)`` works with it.
    """

    def __init__(self, stream: IO[bytes], *, compression: CompressionType, chunk_size: int,
                 library: str) -> None:
        self._stream = stream
        self._compression = compression
        self._chunk_size = int(chunk_size)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._n = 0
        self._t_min: int | None = None
        self._t_max = 0
        stream.write(MCAP0_MAGIC)
        self._write_record(Header(profile="", library=library))

    def _write_record(self, record: Any) -> tuple[int, int]:
        b = RecordBuilder()
        record.write(b)
        data = b.end()
        start = self._stream.tell()
        self._stream.write(data)
        return start, len(data)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._write_record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          metadata=dict(metadata or {}), schema_id=schema_id)
        self._channels.append(channel)
        self._counts[channel.id] = 0
        self._write_record(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset, length = self._write_record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_messages(self, messages) -> None:
        """Write ``messages``, an iterable of (channel id, log time [ns], data), in that order;
        publish_time = log_time and the sequence numbers count per channel."""
        pack = _MESSAGE_HEADER.pack
        opcode = Opcode.MESSAGE
        counts = self._counts
        parts: list[bytes] = []
        index: dict[int, list[int]] = {}
        size = 0
        t_lo, t_hi = None, 0
        for ch, ns, data in messages:
            seq = counts[ch]
            counts[ch] = seq + 1
            entry = index.get(ch)
            if entry is None:
                entry = index[ch] = []
            entry += (ns, size)
            head = pack(opcode, 22 + len(data), ch, seq, ns, ns)
            parts.append(head)
            parts.append(data)
            size += 31 + len(data)
            if t_lo is None or ns < t_lo:
                t_lo = ns
            if ns > t_hi:
                t_hi = ns
            if size >= self._chunk_size:
                self._write_chunk(parts, index, size, t_lo, t_hi)
                parts, index, size, t_lo, t_hi = [], {}, 0, None, 0
        if parts:
            self._write_chunk(parts, index, size, t_lo, t_hi)

    def _write_chunk(self, parts: list[bytes], index: dict[int, list[int]], size: int,
                     t_lo: int, t_hi: int) -> None:
        raw = b"".join(parts)
        kind, data = _compress(self._compression, raw)
        start, length = self._write_record(Chunk(
            compression=kind, data=data, message_start_time=t_lo, message_end_time=t_hi,
            uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw)))
        offsets: dict[int, int] = {}
        index_start = self._stream.tell()
        for ch in sorted(index):
            entries = index[ch]
            offsets[ch] = self._stream.tell()
            self._stream.write(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + 8 * len(entries), ch,
                                           8 * len(entries)))
            self._stream.write(np.asarray(entries, dtype="<u8").tobytes())
            n = len(entries) // 2
            self._n += n
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t_lo, message_end_time=t_hi, chunk_start_offset=start,
            chunk_length=length, message_index_offsets=offsets,
            message_index_length=self._stream.tell() - index_start, compression=kind,
            compressed_size=len(data), uncompressed_size=len(raw)))
        self._t_min = t_lo if self._t_min is None else min(self._t_min, t_lo)
        self._t_max = max(self._t_max, t_hi)

    @property
    def message_count(self) -> int:
        return self._n

    def finish(self) -> None:
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._stream.tell()
        b = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records) -> None:
            start = b.count
            for r in records:
                r.write(b)
            if b.count > start:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=b.count - start))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts={ch: n for ch, n in self._counts.items() if n},
            chunk_count=len(self._chunk_indexes), message_count=self._n,
            message_end_time=self._t_max, message_start_time=self._t_min or 0,
            metadata_count=len(self._metadata_indexes), schema_count=len(self._schemas))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start),
                         zlib.crc32(summary))
        self._stream.write(summary)
        self._write_record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                  summary_crc=crc))
        self._stream.write(MCAP0_MAGIC)


#: zstd level of the chunks: 1, the fastest; the logs' numbers compress about as well as at the
#: library's default 3 (the files grow by a few per cent) for half the time.
ZSTD_LEVEL = 1
_ZSTD = zstandard.ZstdCompressor(level=ZSTD_LEVEL)


def _compress(compression: CompressionType, raw: bytes) -> tuple[str, bytes]:
    """(the chunk's compression name, the compressed bytes)."""
    if compression == CompressionType.ZSTD:
        return "zstd", _ZSTD.compress(raw)
    if compression == CompressionType.LZ4:
        import lz4.frame

        return "lz4", lz4.frame.compress(raw)
    return "", raw


def _decompress(kind: str, data: bytes, size: int) -> bytes:
    if kind == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    return data


#: A Message record's header: opcode, record length, channel id, sequence, log_time, publish_time.
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")


def verify_mcap(path: Path) -> None:
    """Raise unless ``path`` is a complete MCAP file: it ends with its footer and summary, every
    chunk the summary indexes is where the index says and decompresses to its recorded size and
    CRC, and the chunks' message indexes count the summary's messages."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
            if summary is None or summary.statistics is None:
                raise WriteError(f"{path}: no MCAP summary (the file was cut short)")
            indexed = 0
            for k, ci in enumerate(summary.chunk_indexes):
                fh.seek(ci.chunk_start_offset)
                record = fh.read(ci.chunk_length)
                opcode, _, _, _, size, crc, name_len = _CHUNK_HEAD.unpack_from(record)
                name = record[_CHUNK_HEAD.size:_CHUNK_HEAD.size + name_len].decode()
                (data_len,) = struct.unpack_from("<Q", record, _CHUNK_HEAD.size + name_len)
                data = record[_CHUNK_HEAD.size + name_len + 8:]
                if opcode != Opcode.CHUNK or len(data) != data_len or name != ci.compression:
                    raise WriteError(f"{path}: chunk {k} is not where the summary says")
                raw = _decompress(name, data, size)
                if len(raw) != size or zlib.crc32(raw) != crc:
                    raise WriteError(f"{path}: chunk {k} does not match its CRC")
                # each channel's index: a 9-byte record header, 6 bytes, 16 bytes per message
                indexed += (ci.message_index_length - 15 * len(ci.message_index_offsets)) // 16
    except (McapError, struct.error, ValueError) as exc:
        raise WriteError(f"{path}: not a complete MCAP file ({exc})") from exc
    if indexed != summary.statistics.message_count:
        raise WriteError(f"{path}: the chunks index {indexed} messages, the summary counts "
                         f"{summary.statistics.message_count}")


#: A Chunk record's head: opcode, record length, start and end times, uncompressed size and
#: CRC, and the length of the compression's name.
_CHUNK_HEAD = struct.Struct("<BQQQQII")
