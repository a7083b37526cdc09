"""Replay source: the mocap frames of a recorded MCAP log, as the loop received them.

The recorder writes, per frame, one ``/mocap/<body>`` foxglove.PoseInFrame per tracked body
and then one ``/mocap/frame`` side message (groundstation.MocapFrame: frame number, the exact
float capture and receive times, body names, valid flags); see docs/log-schema.md.
`McapPoseSource` regroups them into the identical `PoseFrame` (values, times and frame
numbers; lost bodies come back NaN with valid False), so a replay feeds the estimator exactly
what it got in flight. Logs without ``/mocap/frame`` are regrouped by publish time (the
capture time), with the MCAP sequence as frame number and log time as receive time.

Files whose writer was killed (no footer) are read up to their last whole chunk.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Literal, NamedTuple, Protocol

import numpy as np
import orjson
from mcap.exceptions import InvalidMagic
from mcap.opcode import Opcode
from mcap.writer import MCAP0_MAGIC

from mocap.frames import BodyPose, PoseFrame

__all__ = [
    "McapPoseSource",
    "PacingClock",
    "RawMessage",
    "chunk_records",
    "iter_raw",
    "iter_records",
    "read_json_messages",
]

_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


class RawMessage(NamedTuple):
    """One MCAP message: times in ns (loop clock), data the undecoded bytes."""

    topic: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


_RECORD = struct.Struct("<BQ")  # opcode, length
_RECORD_CHANNEL = struct.Struct("<BQH")  # opcode, length, a Message's channel id
_MESSAGE_TIMES = struct.Struct("<IQQ")  # a Message's sequence, log time, publish time
_CHANNEL = struct.Struct("<HHI")  # channel id, schema id, topic length
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_WANTED = frozenset((Opcode.MESSAGE, Opcode.CHANNEL, Opcode.CHUNK))
_MESSAGE_OPCODE = int(Opcode.MESSAGE)  # plain ints: no enum lookups in the scan
_CHANNEL_OPCODE = int(Opcode.CHANNEL)
_CHUNK_OPCODE = int(Opcode.CHUNK)
_DATA_END_OPCODE = int(Opcode.DATA_END)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "lz4":
        import lz4.frame  # a dependency of mcap

        return lz4.frame.decompress(data)
    if compression == "zstd":
        import zstandard  # a dependency of mcap

        return zstandard.decompress(data, size)
    if compression:
        raise ValueError(f"unsupported MCAP chunk compression {compression!r}")
    return data


def iter_raw(path: Path | str, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """The messages of `path` on `topics` (all if None), in file order.

    A linear scan of the data section (MCAP spec: records are opcode u8, length u64, body),
    decoding only Channel and Message records, in and out of Chunks, and skipping the rest
    (message indexes, ...) unparsed, so a replay reads fast. It stops at DataEnd, or quietly at
    a torn last record (a killed writer). A file that is not MCAP raises
    `mcap.exceptions.InvalidMagic`.
    """
    wanted = None if topics is None else frozenset(topics)
    names: dict[int, str | None] = {}  # channel id -> topic, None if not wanted

    def scan(data: bytes, off: int, end: int) -> Iterator[RawMessage]:
        head, message, topic_of, message_op, new = (
            _RECORD_CHANNEL.unpack_from,
            _MESSAGE_TIMES.unpack_from,
            names.get,
            _MESSAGE_OPCODE,
            RawMessage._make,
        )
        while off + 11 <= end:  # any record in a chunk is longer than 2 bytes
            opcode, length, cid = head(data, off)  # cid: a Message's channel id
            off += 9
            if off + length > end:
                return  # torn record
            if opcode == message_op:
                topic = topic_of(cid)
                if topic is not None:
                    seq, log, pub = message(data, off + 2)
                    yield new((topic, log, pub, seq, data[off + 22 : off + length]))
            elif opcode == _CHANNEL_OPCODE:
                cid, _, size = _CHANNEL.unpack_from(data, off)
                topic = data[off + 8 : off + 8 + size].decode()
                names[cid] = topic if wanted is None or topic in wanted else None
            elif opcode == _CHUNK_OPCODE:
                records = chunk_records(data, off)
                yield from scan(records, 0, len(records))
            elif opcode == _DATA_END_OPCODE:
                return
            off += length

    for _, record in iter_records(path, _WANTED):
        yield from scan(record, 0, len(record))


def chunk_records(data: bytes, off: int = 9) -> bytes:
    """The records a Chunk holds, decompressed (`off`: where the chunk's body starts in
    `data`, after its opcode and length)."""
    _, _, usize, _, clen = _CHUNK.unpack_from(data, off)
    at = off + _CHUNK.size
    compression = data[at : at + clen].decode()
    (rlen,) = struct.unpack_from("<Q", data, at + clen)
    return _decompress(compression, data[at + clen + 8 : at + clen + 8 + rlen], usize)


def iter_records(path: Path | str, opcodes: Iterable[int]) -> Iterator[tuple[int, bytes]]:
    """The top-level records of `path` whose opcode is in `opcodes`, in file order, as (opcode,
    the whole record: opcode u8, length u64, body); the others are skipped unread. It stops
    at DataEnd, or quietly at a torn last record (a killed writer). A file that is not MCAP
    raises `mcap.exceptions.InvalidMagic`."""
    wanted = frozenset(opcodes)
    with open(path, "rb") as f:
        magic = f.read(8)
        if len(magic) < 8:
            return  # killed before the header reached the disk
        if magic != MCAP0_MAGIC:
            raise InvalidMagic(magic)
        while len(head := f.read(9)) == 9:
            opcode, length = _RECORD.unpack(head)
            if opcode == _DATA_END_OPCODE:
                return
            if opcode in wanted:
                body = f.read(length)
                if len(body) < length:
                    return  # torn record
                yield opcode, head + body
            else:
                f.seek(length, 1)


def read_json_messages(
    path: Path | str, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, int, dict]]:
    """(topic, log_time ns, publish_time ns, decoded JSON) in file order (see `iter_raw`)."""
    for m in iter_raw(path, topics):
        yield m.topic, m.log_time, m.publish_time, orjson.loads(m.data)


class PacingClock(Protocol):
    """What recorded-pace replay needs from a clock (s)."""

    def now(self) -> float: ...

    def sleep(self, dt: float) -> None: ...


def _pose(msg: dict) -> tuple[np.ndarray, np.ndarray]:
    p = msg["pose"]["position"]
    q = msg["pose"]["orientation"]
    return np.array([p["x"], p["y"], p["z"]]), np.array([q["x"], q["y"], q["z"], q["w"]])


class McapPoseSource:
    """`MocapSource` over a log's ``<prefix>/<body>`` and ``<prefix>/frame`` channels.

    body_names: the configured bodies, in config order; each yielded frame carries exactly
    these (a body the log does not have in a frame comes back lost). pace: ``"fast"`` yields
    as fast as the consumer takes frames; ``"recorded"`` sleeps on `clock` so frames come out
    with their recorded receive-time spacing (the first frame at once). side_topics: other
    channels read in the same pass, each message handed to `on_side` as read; a frame is then
    yielded once the next frame's first message (or the end) is read, so every side message
    written after a frame and before the next one (e.g. the loop's own records of that tick)
    has been handed over when it comes out.
    """

    def __init__(
        self,
        path: Path | str,
        body_names: Sequence[str],
        pace: Literal["recorded", "fast"] = "fast",
        clock: PacingClock | None = None,
        prefix: str = "/mocap",
        side_topics: Iterable[str] = (),
        on_side: Callable[[RawMessage], None] | None = None,
    ) -> None:
        if pace not in ("recorded", "fast"):
            raise ValueError(f"McapPoseSource: pace must be 'recorded' or 'fast', got {pace!r}")
        if pace == "recorded" and clock is None:
            raise ValueError("McapPoseSource: pace='recorded' needs a clock")
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"replay log not found: {self.path}")
        self.body_names = tuple(body_names)
        self.pace = pace
        self.clock = clock
        self.prefix = prefix
        self.side_topics = frozenset(side_topics)
        self.on_side = on_side
        self._closed = False

    def frames(self) -> Iterator[PoseFrame]:
        """Yield the recorded frames in order (see the class docstring)."""
        frame_topic = f"{self.prefix}/frame"
        body_topics = {f"{self.prefix}/{name}": name for name in self.body_names}
        pending: dict[str, tuple[RawMessage, np.ndarray, np.ndarray]] = {}
        origin: tuple[float, float] | None = None
        has_side = False
        side = self.side_topics - body_topics.keys() - {frame_topic}
        on_side = self.on_side if side else None
        held: PoseFrame | None = None  # with `on_side`: the frame read, yielded at the next
        loads = orjson.loads
        for message in iter_raw(self.path, {frame_topic, *body_topics, *side}):
            topic = message.topic
            if self._closed:
                return
            if on_side is not None:
                if topic in side:
                    on_side(message)
                    continue
                if held is not None:
                    if self.pace == "recorded":
                        origin = self._wait(held.receive_time, origin)
                    yield held
                    held = None
                    if self._closed:
                        return
            frame = None
            if topic == frame_topic:
                has_side = True
                frame = self._frame(loads(message.data), message.publish_time, pending)
                pending = {}
            else:
                if not has_side and pending:
                    first = next(iter(pending.values()))[0]
                    if first.publish_time != message.publish_time:
                        frame = self._grouped(pending)
                        pending = {}
                pending[body_topics[topic]] = (message, *_pose(loads(message.data)))
            if frame is None:
                continue
            if on_side is not None:
                held = frame
                continue
            if self.pace == "recorded":
                origin = self._wait(frame.receive_time, origin)
            yield frame
        if held is not None:
            if self.pace == "recorded":
                origin = self._wait(held.receive_time, origin)
            yield held
        if pending and not has_side:
            yield self._grouped(pending)

    def _bodies(self, pending: dict, publish_ns: int, flags: dict | None) -> tuple[BodyPose, ...]:
        out = []
        for name in self.body_names:
            got = pending.get(name)
            ok = got is not None and got[0].publish_time == publish_ns
            if ok and got is not None and (flags is None or flags.get(name, False)):
                out.append(BodyPose(name, got[1], got[2], True))
            else:
                out.append(BodyPose(name, _NAN3.copy(), _NAN4.copy(), False))
        return tuple(out)

    def _frame(self, side: dict, publish_ns: int, pending: dict) -> PoseFrame:
        flags = dict(zip(side["bodies"], side["valid"], strict=True))
        bodies = self._bodies(pending, publish_ns, flags)
        return PoseFrame(
            int(side["frame_number"]), side["capture_time"], side["receive_time"], bodies
        )

    def _grouped(self, pending: dict) -> PoseFrame:
        """A frame from publish-time grouping, for logs without the side channel."""
        first = next(iter(pending.values()))[0]
        bodies = self._bodies(pending, first.publish_time, None)
        return PoseFrame(first.sequence, first.publish_time * 1e-9, first.log_time * 1e-9, bodies)

    def _wait(self, receive_time: float, origin: tuple[float, float] | None) -> tuple[float, float]:
        assert self.clock is not None
        if origin is None:
            return (self.clock.now(), receive_time)
        delay = origin[0] + (receive_time - origin[1]) - self.clock.now()
        if delay > 0.0:
            self.clock.sleep(delay)
        return origin

    def close(self) -> None:
        """Stop the replay (the file is closed when `frames` returns)."""
        self._closed = True
