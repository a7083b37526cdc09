"""Copying another log's messages into a log being written (a replay's new log holds every
message of the original, docs/replay.md).

When the whole log is copied into a `McapWriter` whose channel and schema ids match the
original's (a log written by this recorder: the same channels registered in the same
order), each chunk compressed as the new log's is copied as it is: its compressed bytes and
its message indexes (`McapWriter.add_chunk`). Otherwise (some topics, an older log with
other ids, a live tee, a chunk compressed otherwise) every message is copied one by one in
log-time order, as `add_message`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Schema
from mcap.stream_reader import StreamReader

from groundstation.logs.mcap_writer import McapWriter
from mocap.mcap_source import RawMessage, chunk_records, iter_raw, iter_records

__all__ = ["TORN", "LogCopy", "log_channels"]

#: what mcap, lz4 and zstd raise at a torn end
TORN = (McapError, ValueError, RuntimeError, struct.error, zstandard.ZstdError)

_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_CHUNK_OP = int(Opcode.CHUNK)
_INDEX_OP = int(Opcode.MESSAGE_INDEX)
_MESSAGE_OP = int(Opcode.MESSAGE)

#: schema id -> (name, encoding, data); channel id -> (topic, schema id, encoding, metadata)
Schemas = dict[int, tuple[str, str, bytes]]
Channels = dict[int, tuple[str, int, str, dict[str, str]]]


def log_channels(path: Path | str) -> tuple[Schemas, Channels, tuple[int, int] | None]:
    """The schemas and channels of a log, by id, and the (first, last) message log time in ns
    if it has a summary. A killed log (no summary) is scanned for its Schema/Channel records
    up to its torn end."""
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except TORN:  # a killed log has no usable summary
            summary = None
    if summary is not None:
        schemas = {k: (s.name, s.encoding, s.data) for k, s in summary.schemas.items()}
        channels = {
            k: (c.topic, c.schema_id, c.message_encoding, dict(c.metadata))
            for k, c in summary.channels.items()
        }
        st = summary.statistics
        span = (st.message_start_time, st.message_end_time) if st is not None else None
        return schemas, channels, span
    schemas, channels = {}, {}
    with open(path, "rb") as f:
        try:
            record: Any
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = (record.name, record.encoding, record.data)
                elif isinstance(record, Channel):
                    channels[record.id] = (
                        record.topic,
                        record.schema_id,
                        record.message_encoding,
                        dict(record.metadata),
                    )
        except TORN:  # stop quietly at the torn end
            pass
    return schemas, channels, None


class LogCopy:
    """The messages of the log at `path` (on `topics`, all if None), copied into `writer` up
    to a log time (`until`), each message once, in the order described in the module doc.

    channel: registers a topic in the new log and returns its id, from (topic, schema name,
    schema bytes or None).  schemas_by_topic: (schema name, bytes) to register a topic with,
    instead of the original's.
    """

    def __init__(
        self,
        path: Path | str,
        topics: Iterable[str] | None,
        writer: Any,
        channel: Callable[[str, str, bytes | None], int],
        schemas_by_topic: Mapping[str, tuple[str, bytes]] | None = None,
    ) -> None:
        self._writer = writer
        self._channel = channel
        self._ids: dict[str, int] = {}
        schemas, channels, _ = log_channels(path)
        self._schemas_by_topic = {
            topic: (schemas.get(sid, ("", "", b""))[0], schemas.get(sid, ("", "", b""))[2])
            for topic, sid, _, _ in channels.values()
        }
        self._schemas_by_topic.update(schemas_by_topic or {})
        self._chunks = topics is None and self._same_ids(writer, schemas, channels)
        self._compression = writer.compression if isinstance(writer, McapWriter) else None
        self._records: Iterator[tuple[int, bytes]] = iter(())
        self._messages: Iterator[RawMessage] = iter(())
        self._next_message: RawMessage | None = None
        self._next_record: tuple[int, bytes] | None = None
        if self._chunks:
            self._records = iter_records(path, (_CHUNK_OP, _INDEX_OP, _MESSAGE_OP))
            self._next_record = next(self._records, None)
        else:
            self._messages = iter_raw(path, topics)
            self._next_message = next(self._messages, None)

    def _same_ids(self, writer: Any, schemas: Schemas, channels: Channels) -> bool:
        """Register the original's channels in id order; True if `writer` (a `McapWriter`)
        then has every one under the same channel and schema ids, alike."""
        if not isinstance(writer, McapWriter):
            return False
        for cid in sorted(channels):
            topic, sid, _, _ = channels[cid]
            name, _, data = schemas.get(sid, ("", "", b""))
            self._ids[topic] = self._channel(topic, name or "unknown", data or None)
        mine_channels, mine_schemas = writer.channels, writer.schemas
        for cid, (topic, sid, encoding, metadata) in channels.items():
            ch = mine_channels.get(cid)
            if ch is None or (ch.topic, ch.schema_id, ch.message_encoding) != (
                topic,
                sid,
                encoding,
            ):
                return False
            if dict(ch.metadata) != dict(metadata):
                return False
            sc = mine_schemas.get(sid)
            if sid != 0 and (sc is None or (sc.name, sc.encoding, sc.data) != schemas.get(sid)):
                return False
        return True

    def until(self, ns: float) -> int | None:
        """Copy what has not been copied up to log time `ns` (ns; inf: all); returns the log
        time (ns) of the last message copied, None if none."""
        return self._copy_chunks(ns) if self._chunks else self._copy_messages(ns)

    # --- message by message -------------------------------------------------------------------

    def _copy_messages(self, ns: float) -> int | None:
        m = self._next_message
        if m is None or m.log_time > ns:
            return None
        source, ids, add = self._messages, self._ids, self._writer.add_message
        last = None
        while m is not None and m.log_time <= ns:
            cid = ids.get(m.topic)
            if cid is None:
                name, schema = self._schemas_by_topic.get(m.topic, ("", b""))
                cid = ids[m.topic] = self._channel(m.topic, name or "unknown", schema or None)
            last = m.log_time
            add(cid, last, m.data, m.publish_time, m.sequence)
            m = next(source, None)
        self._next_message = m
        return last

    # --- chunk by chunk -----------------------------------------------------------------------

    def _copy_chunks(self, ns: float) -> int | None:
        last = None
        while (head := self._next_record) is not None:
            opcode, record = head
            if opcode == _MESSAGE_OP:  # a message outside any chunk
                cid, seq, log, pub = struct.unpack_from("<HIQQ", record, 9)
                if log > ns:
                    break
                self._writer.add_message(cid, log, record[31:], pub, seq)
                last = log
                self._next_record = next(self._records, None)
                continue
            if opcode != _CHUNK_OP:  # a message index of a chunk copied message by message
                self._next_record = next(self._records, None)
                continue
            _, end, _, _, clen = _CHUNK.unpack_from(record, 9)
            if end > ns:
                break
            indexes = []
            nxt = next(self._records, None)
            while nxt is not None and nxt[0] == _INDEX_OP:
                indexes.append(nxt[1])
                nxt = next(self._records, None)
            self._next_record = nxt
            compression = record[9 + _CHUNK.size : 9 + _CHUNK.size + clen].decode()
            # message by message: a chunk compressed otherwise than the new log, or without
            # its message indexes (a killed log's last chunk may have lost them)
            if not indexes or compression != self._compression:
                self._chunk_by_message(record)
            else:
                self._writer.add_chunk(record, indexes)
            last = end
        return last

    def _chunk_by_message(self, record: bytes) -> None:
        data = chunk_records(record)
        off, add = 0, self._writer.add_message
        while off + 9 <= len(data):
            opcode, length = struct.unpack_from("<BQ", data, off)
            off += 9
            if opcode == _MESSAGE_OP:
                cid, seq, log, pub = struct.unpack_from("<HIQQ", data, off)
                add(cid, log, data[off + 22 : off + length], pub, seq)
            off += length
