"""The recorder's MCAP file writer: mcap's own records (`mcap.records`), laid out as
`mcap.writer.Writer` lays them out with its defaults (chunked, every index, statistics,
summary offsets, CRCs), through public APIs only, and fast where the recorder needs it.

A message is appended to the open chunk in one struct pack and one index append (about
0.6 us; `Writer.add_message` about 4 us); the chunk's times and the file's statistics are
folded in once per chunk, when it is finished; zstd runs at the chosen level through one
reused compressor; `add_messages` writes a batch in one loop and `add_chunk` a chunk copied
as it is from another log. tests/groundstation/logs/test_recorder.py checks that the file
is byte for byte the one `mcap.writer.Writer` writes of the same calls.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence
from typing import IO, Any

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

__all__ = ["COMPRESSIONS", "McapWriter"]

#: The recorder's compression names and the MCAP Chunk record's.
COMPRESSIONS = {"none": "", "lz4": "lz4", "zstd": "zstd"}

# the MCAP records the writer packs itself (the spec's layout): Message (opcode, length,
# channel id, sequence, log time, publish time) and the head of a Message Index
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_OP = int(Opcode.MESSAGE)
_INDEX_HEAD = struct.Struct("<BQHI")
_INDEX_OP = int(Opcode.MESSAGE_INDEX)
_FOOTER_HEAD = struct.Struct("<BQQQ")  # what the footer's CRC covers besides the summary


class McapWriter:
    """An MCAP file on `stream` (binary, seekable position): chunks of `chunk_size` bytes of
    records, compressed by `compression` ("zstd" at `zstd_level`, "lz4" or "none").

    The calls are `mcap.writer.Writer`'s: `start`, `register_schema`, `register_channel`,
    `add_message`, `flush`, `finish`; and `add_messages`, `add_chunk`.
    """

    def __init__(
        self,
        stream: IO[bytes],
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        zstd_level: int = 3,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}")
        self._stream = stream
        self._limit = chunk_size
        self._compression = COMPRESSIONS[compression]
        self._zstd = zstandard.ZstdCompressor(level=zstd_level)
        self._records = RecordBuilder()  # records outside chunks, written out at `_out`
        self._chunk = io.BytesIO()  # the open chunk's records
        self._index: dict[int, list[int]] = {}  # its messages: channel -> [log time, offset...]
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: dict[int, int] = {}  # messages per channel, in order of first message
        self._messages = self._chunks = 0
        self._start_time = self._end_time = 0

    @property
    def compression(self) -> str:
        """The chunks' compression as the MCAP Chunk record names it ("" for none)."""
        return self._compression

    @property
    def schemas(self) -> Mapping[int, Schema]:
        return self._schemas

    @property
    def channels(self) -> Mapping[int, Channel]:
        return self._channels

    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MCAP0_MAGIC)
        Header(profile, library).write(self._records)
        self._out()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        schema = self._schemas[sid] = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._into_chunk(schema)
        return sid

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        cid = len(self._channels) + 1
        channel = Channel(
            id=cid,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels[cid] = channel
        self._into_chunk(channel)
        return cid

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        buf = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index += (log_time, buf.tell())
        buf.write(_MESSAGE.pack(_MESSAGE_OP, 22 + len(data), channel_id, sequence, log_time,
                                publish_time))  # fmt: skip
        buf.write(data)
        if buf.tell() > self._limit:
            self._finish_chunk()

    def add_messages(self, messages: Sequence[tuple[int, int, int, bytes, int]]) -> None:
        """`add_message` of each (channel id, log time, publish time, data, sequence), in
        order, in one loop."""
        indexes, head, limit = self._index, _MESSAGE.pack, self._limit
        pos = self._chunk.tell()  # where the next message starts in the chunk
        parts: list[bytes] = []
        for cid, log_time, publish_time, data, seq in messages:
            index = indexes.get(cid)
            if index is None:
                index = indexes[cid] = []
            index += (log_time, pos)
            size = len(data)
            parts += (head(_MESSAGE_OP, 22 + size, cid, seq, log_time, publish_time), data)
            pos += _MESSAGE.size + size
            if pos > limit:
                self._chunk.write(b"".join(parts))
                parts = []
                self._finish_chunk()
                indexes = self._index
                pos = 0
        self._chunk.write(b"".join(parts))

    def add_chunk(self, record: bytes, indexes: Sequence[bytes]) -> None:
        """A Chunk record and its Message Index records (another log's, with this file's
        channel ids and compression) written as they are, with the chunk index and the
        statistics the chunk's own finish would add. The open chunk stays open (MCAP chunks
        may overlap in time; indexed readers order by log time)."""
        chunk = _ChunkHead.of(record)
        self._out()
        start = self._stream.tell()
        self._stream.write(record)
        at = index_start = start + len(record)
        offsets: dict[int, int] = {}
        for rec in indexes:
            self._stream.write(rec)
            _, _, cid, size = _INDEX_HEAD.unpack_from(rec)
            offsets[cid] = at
            self._count(cid, size // 16, chunk.start, chunk.end)
            at += len(rec)
        self._chunks += 1
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.start,
                message_end_time=chunk.end,
                chunk_start_offset=start,
                chunk_length=len(record),
                message_index_offsets=offsets,
                message_index_length=at - index_start,
                compression=chunk.compression,
                compressed_size=chunk.compressed_size,
                uncompressed_size=chunk.uncompressed_size,
            )
        )

    def flush(self) -> None:
        """Finish the open chunk (if it holds a message), write everything out and flush the
        stream (no fsync)."""
        self._finish_chunk()
        self._out()
        self._stream.flush()

    def finish(self) -> None:
        """The last chunk, the data end, the summary (schemas, channels, statistics, chunk
        indexes, the empty attachment and metadata groups), its offsets, the footer and the
        closing magic. The stream stays open."""
        self._finish_chunk()
        DataEnd(0).write(self._records)
        self._out()
        start = self._stream.tell()
        summary = RecordBuilder()
        offsets = [
            self._group(summary, start, Opcode.SCHEMA, self._schemas.values()),
            self._group(summary, start, Opcode.CHANNEL, self._channels.values()),
            self._group(summary, start, Opcode.STATISTICS, [self._statistics()]),
            self._group(summary, start, Opcode.CHUNK_INDEX, self._chunk_indexes),
            self._group(summary, start, Opcode.ATTACHMENT_INDEX, []),
            self._group(summary, start, Opcode.METADATA_INDEX, []),
        ]
        offset_start = start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        head = _FOOTER_HEAD.pack(Opcode.FOOTER, 20, start if data else 0, offset_start)
        self._stream.write(data)
        Footer(
            summary_start=start if data else 0,
            summary_offset_start=offset_start,
            summary_crc=zlib.crc32(head, zlib.crc32(data)),
        ).write(self._records)
        self._out()
        self._stream.write(MCAP0_MAGIC)

    # --- inside ------------------------------------------------------------------------------

    def _out(self) -> None:
        """Write the records built outside chunks to the stream."""
        self._stream.write(self._records.end())

    def _into_chunk(self, record: Schema | Channel) -> None:
        """A Schema or Channel record into the open chunk (as the library's writer does)."""
        builder = RecordBuilder()
        record.write(builder)
        self._chunk.write(builder.end())
        if self._chunk.tell() > self._limit:
            self._finish_chunk()

    def _count(self, cid: int, n: int, first: int, last: int) -> None:
        """Fold n messages of channel `cid` logged between `first` and `last` (ns) into the
        statistics."""
        self._counts[cid] = self._counts.get(cid, 0) + n
        if n:
            none = self._messages == 0
            self._start_time = first if none else min(first, self._start_time)
            self._end_time = max(last, self._end_time)
            self._messages += n

    def _finish_chunk(self) -> None:
        """The open chunk, if it holds a message: its record, its message indexes and its
        chunk index; then a new chunk."""
        if not self._index:
            return
        lo, hi = self._fold_chunk()
        data = self._chunk.getvalue()
        chunk = Chunk(
            compression=self._compression,
            data=self._compressed(data),
            message_start_time=lo,
            message_end_time=max(hi, 0),
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        )
        self._chunks += 1
        self._out()
        start = self._stream.tell()
        chunk.write(self._records)
        length = self._records.count
        self._out()
        offsets, size = self._write_indexes(self._stream.tell())
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time,
                chunk_start_offset=start,
                chunk_length=length,
                message_index_offsets=offsets,
                message_index_length=size,
                compression=chunk.compression,
                compressed_size=len(chunk.data),
                uncompressed_size=chunk.uncompressed_size,
            )
        )
        self._chunk = io.BytesIO()
        self._index = {}

    def _fold_chunk(self) -> tuple[int, int]:
        """Fold the open chunk's messages into the statistics; its first and last log time."""
        lo = hi = None
        for cid, index in self._index.items():
            times = index[0::2]
            first, last = min(times), max(times)
            self._count(cid, len(times), first, last)
            lo = first if lo is None or first < lo else lo
            hi = last if hi is None or last > hi else hi
        assert lo is not None and hi is not None
        return lo, hi

    def _write_indexes(self, start: int) -> tuple[dict[int, int], int]:
        """The open chunk's Message Index records, one per channel, written at `start`:
        their offsets by channel and their total length."""
        offsets: dict[int, int] = {}
        parts: list[bytes] = []
        at = 0
        for cid, index in self._index.items():
            offsets[cid] = start + at
            size = 8 * len(index)
            parts += (_INDEX_HEAD.pack(_INDEX_OP, 6 + size, cid, size),
                      struct.pack(f"<{len(index)}Q", *index))  # fmt: skip
            at += _INDEX_HEAD.size + size
        self._stream.write(b"".join(parts))
        return offsets, at

    def _compressed(self, data: bytes) -> bytes:
        if self._compression == "zstd":
            return self._zstd.compress(data)
        if self._compression == "lz4":
            return bytes(lz4.frame.compress(data))
        return data

    def _statistics(self) -> Statistics:
        return Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts=self._counts,
            chunk_count=self._chunks,
            message_count=self._messages,
            metadata_count=0,
            message_start_time=self._start_time,
            message_end_time=self._end_time,
            schema_count=len(self._schemas),
        )

    @staticmethod
    def _group(
        summary: RecordBuilder, start: int, opcode: Opcode, records: Iterable[Any]
    ) -> SummaryOffset:
        """Write a group of summary records; its offset record (start: the summary's)."""
        at = summary.count
        for record in records:
            record.write(summary)
        return SummaryOffset(group_opcode=opcode, group_start=start + at,
                             group_length=summary.count - at)  # fmt: skip


class _ChunkHead:
    """The fields of a Chunk record (its bytes, opcode and length first) a chunk index
    needs."""

    _FIXED = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length

    def __init__(self, start: int, end: int, usize: int, compression: str, csize: int) -> None:
        self.start, self.end = start, end
        self.uncompressed_size, self.compression, self.compressed_size = usize, compression, csize

    @classmethod
    def of(cls, record: bytes) -> _ChunkHead:
        start, end, usize, _, clen = cls._FIXED.unpack_from(record, 9)
        at = 9 + cls._FIXED.size
        compression = record[at : at + clen].decode()
        (csize,) = struct.unpack_from("<Q", record, at + clen)
        return cls(start, end, usize, compression, csize)
