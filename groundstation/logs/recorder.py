"""The flight recorder: every stage of the loop to one crash-safe MCAP file (docs/log-schema.md).

Messages are JSON. Channels of a Foxglove well-known type carry Foxglove's published JSON
schema registered under its full name (``foxglove.PoseInFrame`` ...) with encoding
``jsonschema``, so the log opens in Foxglove; our own channels carry a JSON schema of ours
(``groundstation.RcCommand`` ...). Schemas ship in `groundstation/schemas/` and load through
importlib.resources, so an installed package finds them.

Times: every message has log_time = the loop clock (ns) when it was written and publish_time
= the record's own time (capture time for mocap). Foxglove ``timestamp`` fields use the
record's own time; times before the loop's epoch are clamped to 0 there (Foxglove times are
unsigned) while exact float seconds travel in our own fields.

Crash safety: small chunks, and every `flush_period` of log time the open chunk is finished
and the file flushed (`mcap.Writer.flush`), so a killed process loses at most the messages
of the last `flush_period` (default 1 s); `groundstation.logs.read` reads such a file back.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import json
import marshal
import math
import multiprocessing
import os
import pickle
import queue
import signal
import struct
import threading
import traceback
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.writer import CompressionType, Writer

from groundstation.logs import scene
from groundstation.logs.copy import LogCopy
from groundstation.logs.encode import Template, V, dumps, log_ns, xyz, xyzw
from groundstation.signals import ControlOutput, RcCommand, Setpoint, SystemState
from mocap.frames import PoseFrame
from mocap.geometry import cable_angle

if TYPE_CHECKING:
    from groundstation.logs.live import LiveServer

__all__ = [
    "LOG_LEVELS",
    "PHASE_EVENT_NAME",
    "REQUIRED_TOPICS",
    "Recorder",
    "control_message",
    "finite_or_none",
    "load_schema",
    "pose_message",
]

POSE = "foxglove.PoseInFrame"
LOG = "foxglove.Log"
SCENE = "foxglove.SceneUpdate"
TF = "foxglove.FrameTransforms"
RC = "groundstation.RcCommand"
CONTROL = "groundstation.ControlState"
MOCAP_FRAME = "groundstation.MocapFrame"
CONFIG = "groundstation.Config"
TICK = "groundstation.Tick"

#: Foxglove log levels by name (foxglove.Log ``level``).
LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
#: `write_event` name of mission-phase events (plot and info draw them as phases).
PHASE_EVENT_NAME = "mission"

#: Channels every log has, registered at start in this order, with their schemas.
REQUIRED_TOPICS: dict[str, str] = {
    "/config": CONFIG,
    "/events": LOG,
    "/mocap/frame": MOCAP_FRAME,
    "/mocap/bar": POSE,
    "/mocap/uav1": POSE,
    "/mocap/uav2": POSE,
    "/sim/truth/bar": POSE,
    "/sim/truth/uav1": POSE,
    "/sim/truth/uav2": POSE,
    "/rc/uav1": RC,
    "/rc/uav2": RC,
    "/control/state": CONTROL,
    "/scene": SCENE,
    "/tf": TF,
}

#: zstd level of the chunks: level 1 writes these JSON records both faster and smaller than
#: the library's default 3 (tests/benchmarks/bench_recorder.py measures 1 to 3)
ZSTD_LEVEL = 1

_COMPRESSION = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # MCAP Message record: opcode, length, header fields
_MESSAGE_OPCODE = 0x05


class _MessageIndex(MessageIndex):
    """`mcap.records.MessageIndex` written in one pack (the same bytes as its `write`)."""

    def write(self, stream: RecordBuilder) -> None:
        flat = [v for pair in self.records for v in pair]
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(8 * len(flat))
        stream.write(struct.pack(f"<{len(flat)}Q", *flat))
        stream.finish_record()


class FastWriter(Writer):
    """`mcap.writer.Writer` with a faster `add_message`: the same file (records, chunk times,
    message indexes and statistics; tests/groundstation/logs/test_recorder.py checks it is
    byte-identical to the stock writer's). A message is appended to the open chunk in one
    struct pack and one index append (about 0.6 us, the stock method about 4 us); the chunk's
    times and the file's statistics are folded in once per chunk, when it is finished. It
    reads the writer's private state, so it falls back to the stock methods if a future mcap
    release renames it."""

    def __init__(self, *args: Any, zstd_level: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._chunk = getattr(self, "_Writer__chunk_builder", None)
        self._stats = getattr(self, "_Writer__statistics", None)
        self._limit: int = getattr(self, "_Writer__chunk_size", 0)
        self._finish_chunk = getattr(Writer, "_Writer__finalize_chunk", None)
        if self._stats is None or self._finish_chunk is None:
            self._chunk = None
        private = ("_Writer__stream", "_Writer__record_builder", "_Writer__chunk_indices")
        zstd = getattr(self, "_Writer__compression", None) == CompressionType.ZSTD
        self._zstd = None  # None: the stock chunk end (zstd at its default level 3, lz4, none)
        if zstd and zstd_level is not None and all(hasattr(self, n) for n in private):
            self._zstd = zstandard.ZstdCompressor(level=zstd_level)

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        cb = self._chunk
        if cb is None:
            super().add_message(channel_id, log_time, data, publish_time, sequence)
            return
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _MessageIndex(channel_id, [])
        buf = cb.record_writer._buffer
        index.records.append((log_time, buf.tell()))
        buf.write(
            _MESSAGE_HEAD.pack(
                _MESSAGE_OPCODE, 22 + len(data), channel_id, sequence, log_time, publish_time
            )
        )
        buf.write(data)
        if buf.tell() > self._limit:
            self._Writer__finalize_chunk()

    def add_messages(self, messages: Sequence[tuple[int, int, int, bytes, int]]) -> None:
        """`add_message` of each (channel id, log time, publish time, data, sequence), in
        order, in one loop."""
        cb = self._chunk
        if cb is None:
            for cid, log_time, publish_time, data, seq in messages:
                super().add_message(cid, log_time, data, publish_time, seq)
            return
        indices = cb.message_indices
        head, limit = _MESSAGE_HEAD.pack, self._limit
        pos = cb.record_writer._buffer.tell()  # where the next message starts in the chunk
        parts: list[bytes] = []
        for cid, log_time, publish_time, data, seq in messages:
            index = indices.get(cid)
            if index is None:
                index = indices[cid] = _MessageIndex(cid, [])
            index.records.append((log_time, pos))
            size = len(data)
            parts += (head(_MESSAGE_OPCODE, 22 + size, cid, seq, log_time, publish_time), data)
            pos += _MESSAGE_HEAD.size + size
            if pos > limit:
                cb.record_writer._buffer.write(b"".join(parts))
                parts = []
                self._Writer__finalize_chunk()
                pos = cb.record_writer._buffer.tell()  # a new buffer for the next chunk
        cb.record_writer._buffer.write(b"".join(parts))

    def _Writer__finalize_chunk(self) -> None:
        """The stock writer's chunk end (the same records), after folding in the chunk's
        counts, and with zstd at `zstd_level` through one reused compressor."""
        cb = self._chunk
        if cb is not None and cb.num_messages == 0 and cb.message_indices:
            st = self._stats
            assert st is not None
            lo = hi = None
            for cid, index in cb.message_indices.items():
                times = [r[0] for r in index.records]
                st.channel_message_counts[cid] += len(times)
                cb.num_messages += len(times)
                first, last = min(times), max(times)
                lo = first if lo is None or first < lo else lo
                hi = last if hi is None or last > hi else hi
            assert lo is not None and hi is not None
            cb.message_start_time = lo
            cb.message_end_time = max(hi, 0)
            st.message_start_time = lo if st.message_count == 0 else min(lo, st.message_start_time)
            st.message_end_time = max(hi, st.message_end_time)
            st.message_count += cb.num_messages
        if self._zstd is None or cb is None:
            assert self._finish_chunk is not None
            self._finish_chunk(self)
            return
        if cb.num_messages == 0:
            return
        st = self._stats
        assert st is not None
        st.chunk_count += 1
        chunk_data = cb.end()
        chunk = Chunk(
            compression="zstd",
            data=self._zstd.compress(chunk_data),
            message_start_time=cb.message_start_time,
            message_end_time=cb.message_end_time,
            uncompressed_crc=zlib.crc32(chunk_data),
            uncompressed_size=len(chunk_data),
        )
        stream = self._Writer__stream  # type: ignore[attr-defined]
        records = self._Writer__record_builder  # type: ignore[attr-defined]
        flush = self._Writer__flush  # type: ignore[attr-defined]
        flush()
        chunk_start = stream.tell()
        chunk.write(records)
        chunk_index = ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            chunk_start_offset=chunk_start,
            chunk_length=records.count,
            message_index_offsets={},
            message_index_length=0,
            compression=chunk.compression,
            compressed_size=len(chunk.data),
            uncompressed_size=chunk.uncompressed_size,
        )
        flush()
        index_start = stream.tell()
        for cid, index in cb.message_indices.items():
            chunk_index.message_index_offsets[cid] = index_start + records.count
            index.write(records)
        chunk_index.message_index_length = records.count
        flush()
        self._Writer__chunk_indices.append(chunk_index)  # type: ignore[attr-defined]
        cb.reset()


def load_schema(name: str) -> bytes | None:
    """The shipped JSON schema text of `name` (``foxglove.X`` or ``groundstation.X``), or None."""
    package, _, leaf = name.partition(".")
    node = resources.files("groundstation").joinpath("schemas", package, f"{leaf}.json")
    return node.read_bytes() if node.is_file() else None


def _dumps(msg: Any) -> bytes:
    """Compact JSON of a record (orjson: shortest round-trip floats, NaN and infinities as
    null, since JSON has neither; numpy values and config objects through `_plain`)."""
    return orjson.dumps(msg, default=_plain, option=orjson.OPT_SERIALIZE_NUMPY)


_stamp = scene.stamp


def finite_or_none(obj: Any) -> Any:
    """`obj` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    return obj


_TS = {"sec": V, "nsec": V}
_E9 = 1_000_000_000
POSE_TEMPLATE = Template(
    {
        "timestamp": _TS,
        "frame_id": scene.WORLD_FRAME,
        "pose": {"position": xyz(), "orientation": xyzw()},
    }
)
FRAME_TEMPLATE = Template(
    {
        "timestamp": _TS,
        "frame_number": V,
        "capture_time": V,
        "receive_time": V,
        "bodies": V,
        "valid": V,
    }
)
RC_TEMPLATE = Template({"timestamp": _TS, "vehicle": V, "channels": V})
_UAV_CONTROL = {
    "position": xyz(),
    "velocity": xyz(),
    "yaw": V,
    "cable_dir": xyz(),
    "cable_angle": V,
    "force": xyz(),
    "position_error": xyz(),
    "velocity_error": xyz(),
    "integral": V,
}
CONTROL_TEMPLATE = Template(
    {
        "timestamp": _TS,
        "t": V,
        "capture_time": V,
        "valid": V,
        "bar": {
            "position": xyz(),
            "velocity": xyz(),
            "n": xyz(),
            "omega": xyz(),
            "pitch": V,
            "yaw": V,
        },
        "setpoint": {"position": xyz(), "n": xyz(), "yaw": V},
        "uav1": _UAV_CONTROL,
        "uav2": _UAV_CONTROL,
        "extra": V,
    }
)
_EMPTY = b"{}"


def pose_message(ts: dict, position: np.ndarray, orientation: np.ndarray) -> dict:
    values = [ts["sec"], ts["nsec"], *position.tolist(), *orientation.tolist()]
    return POSE_TEMPLATE.fill(values)


def control_arrays(state: SystemState, setpoint: Setpoint, out: ControlOutput) -> tuple:
    """The float64 arrays of a ``/control/state`` record in the order `control_leaves` reads
    their numbers (`CONTROL_FLOATS` in all)."""
    return (
        state.p, state.v, state.n, state.omega, setpoint.p, setpoint.n, state.p_uav,
        state.v_uav, state.cable_dirs, state.yaw_uav, out.force, out.position_error,
        out.velocity_error, out.integral,
    )  # fmt: skip


CONTROL_FLOATS = 58


def control_leaves(out_t: float, capture: float, valid: bool, f: Sequence[float], k: int) -> list:
    """The ``/control/state`` leaves in order, ``extra`` excepted (`CONTROL_TEMPLATE`), from the
    numbers of `control_arrays` at f[k:k + CONTROL_FLOATS]. Bar pitch and yaw follow
    n = (cos(theta) cos(psi), cos(theta) sin(psi), sin(theta)); cable angles from vertical."""
    sec, nsec = divmod(log_ns(out_t), _E9)
    nx, ny, nz = f[k + 6 : k + 9]
    sx, sy, sz = f[k + 15 : k + 18]
    values = [
        sec,
        nsec,
        out_t,
        capture,
        valid,
        *f[k : k + 6],
        nx,
        ny,
        nz,
        *f[k + 9 : k + 12],
        math.asin(max(-1.0, min(1.0, nz))) if math.isfinite(nz) else None,
        math.atan2(ny, nx),
        *f[k + 12 : k + 15],
        sx,
        sy,
        sz,
        math.atan2(sy, sx),
    ]
    for i in (0, 1):
        j = k + 3 * i
        cz = f[j + 32]
        values += (
            *f[j + 18 : j + 21],
            *f[j + 24 : j + 27],
            f[k + 36 + i],
            *f[j + 30 : j + 33],
            cable_angle(cz) if math.isfinite(cz) else None,
            *f[j + 38 : j + 41],
            *f[j + 44 : j + 47],
            *f[j + 50 : j + 53],
            f[k + 56 + i],
        )
    return values


def control_values(state: SystemState, setpoint: Setpoint, out: ControlOutput) -> list:
    """The ``/control/state`` leaves in order, ``extra`` excepted (`CONTROL_TEMPLATE`)."""
    f = np.concatenate(control_arrays(state, setpoint, out), axis=None).tolist()
    return control_leaves(float(out.t), float(state.capture_time), bool(state.valid), f, 0)


def control_message(
    state: SystemState,
    setpoint: Setpoint,
    out: ControlOutput,
    extra: Mapping[str, float] | None,
) -> dict:
    """The ``/control/state`` message as a dict (what `CONTROL_TEMPLATE` writes as JSON).

    Bar pitch and yaw follow n = (cos(theta) cos(psi), cos(theta) sin(psi), sin(theta));
    cable angles are from vertical."""
    extra_dict = {k: float(v) for k, v in extra.items()} if extra else {}
    return CONTROL_TEMPLATE.fill([*control_values(state, setpoint, out), extra_dict])


def _plain(obj: Any) -> Any:
    """JSON fallback for config values and records: dataclasses, paths, enums, numpy."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to the log")


class _LogWriter:
    """The writer side of a `Recorder`: channels, the JSON of each record, the MCAP file and
    its flushes. Its record methods take plain values only (numbers, strings, lists, dicts,
    bytes; the first one the log time in ns), so a writer process can run them."""

    def __init__(
        self,
        path: Path,
        chunk_size: int,
        compression: str,
        flush_ns: int,
        live: LiveServer | None = None,
    ) -> None:
        self._file = path.open("wb")
        writer = FastWriter(
            self._file,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
            zstd_level=ZSTD_LEVEL,
        )
        self._writer = writer if live is None else live.tee(writer)  # the live view's hook
        # a batch of messages in one call (not through a live tee: it publishes each one)
        self._add_all = writer.add_messages if live is None else None
        self._mocap: dict[str, int] = {}  # the /mocap/<body> channels by body name
        self._writer.start(profile="", library="groundstation.logs.recorder")
        self._flush_ns = flush_ns
        self._next_flush = 0
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._copy: LogCopy | None = None
        for topic, schema_name in REQUIRED_TOPICS.items():
            self._channel(topic, schema_name)

    def _channel(self, topic: str, schema_name: str, schema: Mapping | bytes | None = None) -> int:
        """The channel id of `topic`, registering it (and its schema: `schema` as a mapping or
        as the exact bytes, else the shipped one) on first use."""
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        sid = self._schemas.get(schema_name)
        if sid is None:
            if isinstance(schema, bytes):
                data = schema
            elif schema is not None:
                data = json.dumps(schema).encode()
            else:
                data = (
                    load_schema(schema_name)
                    or json.dumps({"title": schema_name, "type": "object"}).encode()
                )
            sid = self._schemas[schema_name] = self._writer.register_schema(
                schema_name, "jsonschema", data
            )
        cid = self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        return cid

    def _write(self, cid: int, log_ns: int, pub_ns: int, data: bytes, seq: int = 0) -> None:
        """Write one encoded message and flush when `flush_period` of log time has passed."""
        self._writer.add_message(cid, log_ns, data, pub_ns, seq)
        if log_ns >= self._next_flush:
            self.flush()
            self._next_flush = log_ns + self._flush_ns

    def flush(self) -> None:
        flush: Callable[[], None] | None = getattr(self._writer, "flush", None)
        if flush is not None:  # mcap >= 1.6; older writers finish chunks by size only
            flush()
        self._file.flush()

    def close(self) -> None:
        self._writer.finish()
        self._file.close()

    # --- the records (plain values in, see the Recorder's write_* for what they mean) --------

    def config(self, ns: int, msg: dict) -> None:
        self._write(self._channels["/config"], ns, ns, _dumps(msg))
        self.flush()

    def frame(
        self,
        log_ns: int,
        pub_ns: int,
        seq: int,
        prefix: str,
        names: list[str],
        valid: list[bool],
        poses: list[float],
        side: list,
    ) -> None:
        sec, nsec = divmod(pub_ns, _E9)
        pose = POSE_TEMPLATE.json
        k = 0
        for name, ok in zip(names, valid, strict=True):
            if ok:
                cid = self._channel(f"{prefix}/{name}", POSE)
                self._write(cid, log_ns, pub_ns, pose([sec, nsec, *poses[k : k + 7]]), seq)
                k += 7
        msg = FRAME_TEMPLATE.json([sec, nsec, *side], dumps(names), dumps(valid))
        self._write(self._channel(f"{prefix}/frame", MOCAP_FRAME), log_ns, pub_ns, msg, seq)

    def truth(self, ns: int, names: list[str], poses: Sequence[float]) -> None:
        sec, nsec = divmod(ns, _E9)
        pose = POSE_TEMPLATE.json
        for k, name in enumerate(names):
            cid = self._channel(f"/sim/truth/{name}", POSE)
            self._write(cid, ns, ns, pose([sec, nsec, *poses[7 * k : 7 * k + 7]]))

    def rc(self, ns: int, prefix: str, vehicle: str, channels: Sequence[int]) -> None:
        msg = RC_TEMPLATE.json(divmod(ns, _E9), dumps(vehicle), dumps(channels))
        self._write(self._channel(f"{prefix}/{vehicle}", RC), ns, ns, msg)

    def control(
        self, log_ns: int, pub_ns: int, topic: str, values: list, extra: dict | None
    ) -> None:
        msg = CONTROL_TEMPLATE.json(values, _EMPTY if extra is None else dumps(extra))
        self._write(self._channel(topic, CONTROL), log_ns, pub_ns, msg)

    def raw(
        self,
        log_ns: int,
        topic: str,
        schema_name: str,
        schema_bytes: bytes,
        pub_ns: int,
        seq: int,
        data: bytes,
    ) -> None:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic, schema_name or "unknown", schema_bytes or None)
        self._write(cid, log_ns, pub_ns, data, seq)

    def copy_from(
        self, ns: int, path: str, topics: list[str] | None, schemas: dict[str, tuple[str, bytes]]
    ) -> None:
        self._copy = LogCopy(path, topics, self._writer, self._channel, schemas)

    def copy_until(self, ns: float) -> None:
        """The `copy_from` log up to `ns` (groundstation/logs/copy.py: chunk by chunk, or
        message by message), then a flush when `flush_period` of log time has passed."""
        last = None if self._copy is None else self._copy.until(ns)
        if last is not None and last >= self._next_flush:
            self.flush()
            self._next_flush = last + self._flush_ns

    def tick(
        self,
        ns: int,
        frame: tuple,
        numbers: bytes,
        setpoint_rates: tuple[bool, bool],
        scalars: tuple[float, float, float],
        flags: tuple[bool, bool, bool, bool],
        rcs: list[tuple[int, str, Sequence[int]]],
        rc_prefix: str,
        own_commands: dict | None,
        truth_names: list[str] | None,
    ) -> None:
        """One loop tick (`Recorder.write_tick`): the records of write_frame, write_truth,
        write_rc, write_control and the /loop/tick write_json, in that order, from the
        float64 `numbers` (the frame's valid poses, `control_arrays`, the set-point's rates,
        the truth poses)."""
        f = _floats(numbers)
        mocap = self._mocap
        number, capture, receive, names, valid = frame
        pub_ns = log_ns(capture)
        seq = number & 0xFFFFFFFF
        sec, nsec = divmod(pub_ns, _E9)
        # the numeric leaves of the frame's, the commands' and the control state's messages
        # in one orjson dump, split at its commas (what each `Template.json` does alone)
        leaves: list = []
        poses = []
        k = 0
        for name, ok in zip(names, valid, strict=True):
            if ok:
                cid = mocap.get(name)
                if cid is None:
                    cid = mocap[name] = self._channel(f"/mocap/{name}", POSE)
                poses.append(cid)
                leaves += (sec, nsec, *f[k : k + 7])
                k += 7
        leaves += (sec, nsec, number, capture, receive)
        latest = ns  # the newest log time of the tick's messages
        for cmd_ns, _, _ in rcs:
            leaves += divmod(cmd_ns, _E9)
            latest = cmd_ns if cmd_ns > latest else latest
        out_t, state_capture, latency = scalars
        missed, state_valid, integrate, released = flags
        leaves += control_leaves(out_t, state_capture, state_valid, f, k)
        parts = dumps(leaves)[1:-1].split(b",")
        pose = POSE_TEMPLATE.format
        out = []  # (channel, log time, publish time, data, sequence) in the writing order
        j = 0
        for cid in poses:
            out.append((cid, ns, pub_ns, pose % tuple(parts[j : j + 9]), seq))
            j += 9
        data = FRAME_TEMPLATE.format % (*parts[j : j + 5], dumps(names), dumps(valid))
        out.append((self._channel("/mocap/frame", MOCAP_FRAME), ns, pub_ns, data, seq))
        j += 5
        c = k + CONTROL_FLOATS
        has_v, has_n_dot = setpoint_rates
        end = c + 3 * has_v + 3 * has_n_dot
        if truth_names is not None:
            self._write_all(out, ns)
            out = []
            self.truth(ns, truth_names, f[end:])
        rc = RC_TEMPLATE.format
        for cmd_ns, vehicle, channels in rcs:
            data = rc % (parts[j], parts[j + 1], dumps(vehicle), dumps(channels))
            out.append((self._channel(f"{rc_prefix}/{vehicle}", RC), cmd_ns, cmd_ns, data, 0))
            j += 2
        data = CONTROL_TEMPLATE.format % (*parts[j:], _EMPTY)
        out.append((self._channel("/control/state", CONTROL), ns, log_ns(out_t), data, 0))
        v = f[c : c + 3] if has_v else None
        n_dot = f[end - 3 : end] if has_n_dot else None
        msg = {
            "latency": latency,
            "deadline_miss": missed,
            "valid": state_valid,
            "integrate": integrate,
            "released": released,
            **({} if own_commands is None else {"commands": own_commands}),
            "setpoint": {"p": f[k + 12 : k + 15], "n": f[k + 15 : k + 18], "v": v, "n_dot": n_dot},
            "timestamp": _stamp(ns),
        }
        out.append((self._channel("/loop/tick", TICK), ns, ns, _dumps(msg), 0))
        self._write_all(out, latest)

    def _write_all(self, messages: list[tuple[int, int, int, bytes, int]], latest: int) -> None:
        """`_write` of each (channel, log ns, publish ns, data, sequence), in order; `latest`:
        the newest log time among them."""
        add_all = self._add_all
        if add_all is not None and latest < self._next_flush:
            add_all(messages)  # no flush due among them: one loop in the writer
            return
        add = self._writer.add_message
        for cid, at_ns, pub_ns, data, seq in messages:
            add(cid, at_ns, data, pub_ns, seq)
            if at_ns >= self._next_flush:
                self.flush()
                self._next_flush = at_ns + self._flush_ns

    def event(self, ns: int, msg: dict) -> None:
        self._write(self._channels["/events"], ns, ns, _dumps(msg))

    def scene(self, ns: int, bar_length: float, scene_values: list, tf_values: list) -> None:
        self._write(
            self._channels["/scene"], ns, ns, scene.scene_template(bar_length).json(scene_values)
        )
        self._write(self._channels["/tf"], ns, ns, scene.TF_TEMPLATE.json(tf_values))

    def json(
        self, ns: int, topic: str, msg: dict, schema_name: str, schema: Mapping | None
    ) -> None:
        self._write(self._channel(topic, schema_name, schema), ns, ns, _dumps(msg))


_WRITERS = ("inline", "thread", "process")
_F64 = {n: struct.Struct(f"={n}d") for n in range(0, 160)}


def _floats(numbers: bytes) -> tuple[float, ...]:
    """The float64 numbers packed by `Recorder.write_tick`, as Python floats."""
    n = len(numbers) >> 3
    unpack = _F64.get(n)
    return unpack.unpack(numbers) if unpack is not None else tuple(np.frombuffer(numbers).tolist())


_BATCH = 64  # records a writer process gets at once (the caller sends no later than that)


def _pack(batch: list) -> bytes:
    """A batch of (record, args) for the writer process: marshal (plain values, fast), or
    pickle when a value is not plain (a numpy scalar in a `write_json` message ...)."""
    try:
        return b"m" + marshal.dumps(batch)
    except ValueError:
        return b"p" + pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)


def _unpack(data: bytes) -> list:
    return marshal.loads(data[1:]) if data[:1] == b"m" else pickle.loads(data[1:])


def _serve(conn: Any, parent_end: Any, args: tuple, forked: bool) -> None:
    """The writer process: write every batch the recorder sends until it says stop (an empty
    message) or its end of the pipe closes (the recorder's process died: the file is then
    finished all the same), and answer the first error (text) or None. A forked one first
    closes every file it inherited but its pipe and stdio, so the sockets and files of the
    recorder's process close when that process closes them."""
    parent_end.close()
    if forked:
        keep = conn.fileno()
        os.closerange(3, keep)
        os.closerange(keep + 1, os.sysconf("SC_OPEN_MAX"))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the recorder's to handle
    writer = _LogWriter(*args)
    error: str | None = None
    try:
        while True:
            try:
                data = conn.recv_bytes()
            except (EOFError, OSError):
                break
            if not data:
                break
            if error is not None:
                continue
            try:
                for name, values in _unpack(data):
                    getattr(writer, name)(*values)
            except Exception:
                error = traceback.format_exc(limit=4)
    finally:
        writer.close()
        with contextlib.suppress(BrokenPipeError, OSError):
            conn.send(error)


class Recorder:
    """Writes the loop's records to an MCAP file (docs/log-schema.md lists every channel).

    Parameters
    ----------
    path: the .mcap file (created; parent folders too).
    chunk_size: bytes of messages per MCAP chunk before it is written out.
    flush_period: s of log time between forced flushes (chunk finished + file flushed):
        the most a SIGKILL can lose.
    scene_rate: Hz of ``/scene`` and ``/tf`` (`write_scene` drops calls in between).
    threaded: the caller only queues its calls for a thread (``writer="thread"``); with
        ``writer="process"`` that thread hands the numbers on to the writer process (in
        flight: the least time in the loop's tick).
    compression: ``"zstd"`` (default: 40 % smaller files than lz4 at the same speed for
        these JSON records, docs/benchmarks.md), ``"lz4"`` or ``"none"``, per chunk.
    attachments, bar_length: the scene's geometry (`system.attachments`, d_i in m along n;
        `system.bar_length`, m), used when `write_scene` is not given them.
    live: a `LiveServer` that gets every message too (not with a writer process: then the
        writer is a thread).
    truth_rate: Hz of ``/sim/truth/*`` (`write_truth` drops calls in between); 0: every call.
    writer: where the JSON encoding and the file writing happen: ``"inline"`` (in the call),
        ``"thread"`` (a background thread: the caller only queues its records, but the thread
        holds the GIL while it encodes) or ``"process"`` (a writer process on another core: the
        caller only takes the numbers out of its records and hands them over in batches of
        `_BATCH`, at least every tenth of `flush_period` of log time; the writer process
        flushes that much earlier, so a SIGKILL of either process still loses at most
        `flush_period`; killing the caller alone loses only the last batch, the writer
        process then finishes the file). The file's content is the same in all three. The
        loop records a whole tick with one `write_tick`: the caller packs the tick's numbers
        (float64 arrays) into one buffer, the writer builds every record from it.
    """

    def __init__(
        self,
        path: Path | str,
        chunk_size: int = 1 << 20,
        flush_period: float = 1.0,
        scene_rate: float = 20.0,
        threaded: bool = False,
        compression: str = "zstd",
        attachments: Sequence[float] = (1.0, -1.0),
        bar_length: float = 2.0,
        live: LiveServer | None = None,
        writer: str | None = None,
        truth_rate: float = 0.0,
    ) -> None:
        mode = writer if writer is not None else ("thread" if threaded else "inline")
        if mode not in _WRITERS:
            raise ValueError(f"Recorder: writer must be one of {', '.join(_WRITERS)}, got {mode!r}")
        inner = "inline"  # what the thread of a threaded recorder writes through
        if mode == "process" and (live is not None or multiprocessing.current_process().daemon):
            mode = "thread"  # the live server lives in this process; a daemon has no children
        elif threaded:
            inner = "process" if mode == "process" else "inline"
            mode = "thread"
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = mode
        self._scene_rate = scene_rate
        self._attachments = tuple(attachments)
        self._bar_length = bar_length
        self._scene_tick = -1
        self._truth_rate = truth_rate
        self._truth_tick = -1
        self._closed = False
        self._error: BaseException | None = None
        flush_ns = log_ns(flush_period)
        self._send_ns = flush_ns // 10
        self._next_send = 0
        self._batch: list = []
        self._queue: queue.SimpleQueue | None = None
        self._thread: threading.Thread | None = None
        self._process: Any = None
        self._conn: Any = None
        self._ops: dict[str, Callable[..., None]] = {}
        if mode == "process":
            forked = "fork" in multiprocessing.get_all_start_methods()
            ctx: Any = multiprocessing.get_context("fork" if forked else "spawn")
            mine, theirs = ctx.Pipe()
            args = (self.path, chunk_size, compression, flush_ns - self._send_ns)
            self._process = ctx.Process(
                target=_serve, args=(theirs, mine, args, forked), name="recorder", daemon=True
            )
            self._process.start()
            theirs.close()
            self._conn = mine
            self._submit = self._submit_process  # type: ignore[method-assign]
            return
        if mode == "thread":
            # an inline recorder on the thread: the caller queues its calls as they are (its
            # records are immutable), the thread takes the numbers out, encodes and writes
            self._inner = Recorder(
                path, chunk_size, flush_period, scene_rate, False, compression,
                attachments, bar_length, live, inner, truth_rate,
            )  # fmt: skip
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
            self._thread.start()
            self._submit = self._submit_thread  # type: ignore[method-assign]
            for name in _QUEUED:
                setattr(self, name, functools.partial(self._queue_call, name))
            self.write_tick = self._queue_tick  # type: ignore[method-assign]
            return
        sink = _LogWriter(self.path, chunk_size, compression, flush_ns, live)
        self._sink = sink
        self._ops = {name: getattr(sink, name) for name in _RECORDS}

    # --- plumbing --------------------------------------------------------------------------

    def _submit(self, name: str, *args: Any) -> None:
        """Run writer record `name` with `args` (plain values, the log time in ns first): now,
        queued for the writer thread, or batched for the writer process, in call order."""
        self._ops[name](*args)

    def _submit_thread(self, name: str, *args: Any) -> None:
        if self._error is not None:
            raise RuntimeError("recorder thread failed") from self._error
        assert self._queue is not None
        self._queue.put((None, name, args, None))

    def _queue_call(self, name: str, *args: Any, **kwargs: Any) -> None:
        """A `write_*` call, queued as it is for the writer thread's inline recorder."""
        if self._error is not None:
            raise RuntimeError("recorder thread failed") from self._error
        assert self._queue is not None
        self._queue.put((name, None, args, kwargs))

    def _queue_tick(
        self, *args: Any, truth: Callable[[], Mapping] | None = None, **kw: Any
    ) -> None:
        """`write_tick`, queued: the truth is read now, not when the thread gets to it."""
        if truth is not None:
            poses = truth()
            truth = lambda: poses  # noqa: E731
        self._queue_call("write_tick", *args, truth=truth, **kw)

    def _submit_process(self, name: str, *args: Any) -> None:
        batch = self._batch
        batch.append((name, args))
        if len(batch) >= _BATCH or args[0] >= self._next_send:
            self._send()
            self._next_send = args[0] + self._send_ns

    def _send(self) -> None:
        if self._batch:
            try:
                self._conn.send_bytes(_pack(self._batch))
            except (BrokenPipeError, OSError):  # the writer process is gone: say why
                self._stop()
                raise RuntimeError("recorder process ended early") from None
            self._batch = []

    def _stop(self) -> None:
        """End the writer process (what it has is written, the file finished); raise its
        error, if it had one."""
        conn, self._conn = self._conn, None
        if conn is None:
            return
        try:
            if not conn.poll():
                conn.send_bytes(b"")
            error = conn.recv()
        except (EOFError, OSError) as exc:
            error = f"the writer process ended without an answer ({exc})"
        finally:
            conn.close()
            self._process.join()
        if error is not None:
            raise RuntimeError(f"recorder process failed:\n{error}")

    def _drain(self) -> None:
        assert self._queue is not None
        inner = self._inner
        while (item := self._queue.get()) is not None:
            if self._error is not None:
                continue
            call, record, args, kwargs = item
            try:
                if call is not None:
                    getattr(inner, call)(*args, **kwargs)
                else:
                    inner._submit(record, *args)
            except BaseException as exc:
                self._error = exc

    # --- the loop's stages -----------------------------------------------------------------

    def write_config(self, t: float, config: Mapping) -> None:
        """``/config``: the full resolved config (plain mapping, e.g. `to_plain(config)`), once
        at start, flushed at once so even a killed log can be replayed."""
        msg = json.loads(json.dumps(config, default=_plain))
        self._submit("config", log_ns(t), msg)

    def write_frame(self, t: float, frame: PoseFrame, prefix: str = "/mocap") -> None:
        """``<prefix>/<body>`` (foxglove.PoseInFrame) per tracked body, then
        ``<prefix>/frame`` (groundstation.MocapFrame): frame number, exact capture and receive
        times, body names and valid flags. A lost body gets no pose message (JSON has no NaN,
        and a stale pose would be drawn as current); its valid flag says it was lost.
        The MCAP sequence of every message of the frame is the frame number (mod 2^32).
        """
        names = []
        valid = []
        poses: list[float] = []
        for body in frame.bodies:
            names.append(body.name)
            ok = bool(body.valid)
            valid.append(ok)
            if ok:
                poses += body.position.tolist()
                poses += body.orientation.tolist()
        number = int(frame.frame_number)
        capture = float(frame.capture_time)
        side = [number, capture, float(frame.receive_time)]
        args = (log_ns(capture), number & 0xFFFFFFFF, prefix, names, valid, poses, side)
        self._submit("frame", log_ns(t), *args)

    def write_truth(self, t: float, poses: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """``/sim/truth/<name>`` (foxglove.PoseInFrame): the plant's (position, quaternion
        x y z w) per body, world frame; the bar's body x along its n. At `truth_rate`."""
        if not self._truth_due(t):
            return
        numbers: list[float] = []
        for position, orientation in poses.values():
            numbers += np.asarray(position).tolist()
            numbers += np.asarray(orientation).tolist()
        self._submit("truth", log_ns(t), list(poses), numbers)

    def write_tick(
        self,
        t: float,
        frame: PoseFrame,
        state: SystemState,
        setpoint: Setpoint,
        out: ControlOutput,
        commands: Sequence[RcCommand],
        latency: float,
        missed: bool,
        *,
        integrate: bool = True,
        own_commands: Sequence[RcCommand] | None = None,
        truth: Callable[[], Mapping[str, tuple[np.ndarray, np.ndarray]]] | None = None,
        rc_prefix: str = "/rc",
    ) -> None:
        """Everything the loop records of one tick, in one call: the messages of
        `write_frame`, `write_truth` (of `truth()`, called only when `truth_rate` keeps
        it), `write_rc` per sent command (on `rc_prefix`), `write_control` and the
        ``/loop/tick`` record (groundstation.Tick: latency s, deadline miss, valid, the
        supervisor's integrate flag and its `own_commands` (a release), the set-point the law
        used: what a replay re-applies), in that order. The numbers of the state, set-point
        and output (float64 arrays) travel as one packed buffer."""
        names = []
        valid = []
        arrays: list = []
        for body in frame.bodies:
            names.append(body.name)
            ok = bool(body.valid)
            valid.append(ok)
            if ok:
                arrays.append(np.asarray(body.position, dtype=float))
                arrays.append(np.asarray(body.orientation, dtype=float))
        arrays += control_arrays(state, setpoint, out)
        v, n_dot = setpoint.v, setpoint.n_dot
        if v is not None:
            arrays.append(v)
        if n_dot is not None:
            arrays.append(n_dot)
        truth_names = None
        if truth is not None and self._truth_due(t):
            poses = truth()
            truth_names = list(poses)
            for position, orientation in poses.values():
                arrays.append(np.asarray(position, dtype=float))
                arrays.append(np.asarray(orientation, dtype=float))
        own = None
        if own_commands is not None:
            own = {c.vehicle: list(c.channels) for c in own_commands}
        self._submit(
            "tick",
            log_ns(t),
            (int(frame.frame_number), float(frame.capture_time), float(frame.receive_time),
             names, valid),
            b"".join([a.tobytes() for a in arrays]),
            (v is not None, n_dot is not None),
            (float(out.t), float(state.capture_time), float(latency)),
            (bool(missed), bool(state.valid), bool(integrate), own_commands is not None),
            [(log_ns(c.t), c.vehicle, tuple(c.channels)) for c in commands],
            rc_prefix,
            own,
            truth_names,
        )  # fmt: skip

    def _truth_due(self, t: float) -> bool:
        """Whether `truth_rate` keeps a truth record at t (and count it as kept)."""
        if self._truth_rate > 0.0:
            tick = math.floor(t * self._truth_rate + 1e-6)
            if tick <= self._truth_tick:
                return False
            self._truth_tick = tick
        return True

    def write_rc(self, cmd: RcCommand, topic_prefix: str = "/rc") -> None:
        """``<topic_prefix>/<vehicle>`` (groundstation.RcCommand): the 18 channel values sent."""
        self._submit("rc", log_ns(cmd.t), topic_prefix, cmd.vehicle, tuple(cmd.channels))

    def write_control(
        self,
        t: float,
        state: SystemState,
        setpoint: Setpoint,
        out: ControlOutput,
        extra: Mapping[str, float] | None = None,
        topic: str = "/control/state",
    ) -> None:
        """``/control/state`` (groundstation.ControlState; or `topic`, e.g. a replay's
        ``/replay/control/state``): estimate, set-point, errors, integral states xi_i
        (42)-(43), forces u_i, cable angles from vertical.

        Bar pitch and yaw follow n = (cos(theta) cos(psi), cos(theta) sin(psi), sin(theta)).
        """
        extra = {k: float(v) for k, v in extra.items()} if extra else None
        values = control_values(state, setpoint, out)
        self._submit("control", log_ns(t), log_ns(out.t), topic, values, extra)

    def write_raw(
        self,
        topic: str,
        schema_name: str,
        schema_bytes: bytes,
        log_ns: int,
        pub_ns: int,
        seq: int,
        data: bytes,
    ) -> None:
        """One already-encoded JSON message, copied verbatim (e.g. from another log): `data`
        with its log and publish times (ns) and MCAP sequence, unchanged.

        A new `topic` is registered with the schema already registered under `schema_name`,
        else `schema_bytes` as given (e.g. the source log's), else the shipped schema of that
        name, else a bare object schema. An empty `schema_name` is registered as "unknown".
        """
        self._submit("raw", log_ns, topic, schema_name, schema_bytes, pub_ns, seq, bytes(data))

    def copy_from(
        self,
        path: Path | str,
        topics: Iterable[str] | None = None,
        schemas: Mapping[str, tuple[str, bytes]] | None = None,
    ) -> None:
        """Open another log whose messages (on `topics`, all if None) `copy_until` copies
        verbatim, as `write_raw` would (`schemas`: topic -> (schema name, schema bytes) for
        new topics). The writer reads that log itself: the caller hands over only a time."""
        wanted = None if topics is None else sorted(topics)
        self._submit("copy_from", 0, str(path), wanted, dict(schemas or {}))

    def copy_until(self, log_ns: float) -> None:
        """Copy the `copy_from` log's next messages up to log time `log_ns` (ns; inf: all)."""
        self._submit("copy_until", log_ns)

    def write_event(self, t: float, level: str, name: str, message: str) -> None:
        """``/events`` (foxglove.Log). level: debug, info, warning, error or fatal. name: the
        emitter; `PHASE_EVENT_NAME` ("mission") marks a mission phase, anything else (e.g.
        "supervisor") an event."""
        try:
            code = LOG_LEVELS[level.lower()]
        except KeyError:
            raise ValueError(
                f"write_event: unknown level {level!r} ({', '.join(LOG_LEVELS)})"
            ) from None
        ns = log_ns(t)
        msg = {
            "timestamp": _stamp(ns),
            "level": code,
            "message": message,
            "name": name,
            "file": "",
            "line": 0,
        }
        self._submit("event", ns, msg)

    def write_scene(
        self,
        t: float,
        state: SystemState,
        setpoint: Setpoint,
        attachments: Sequence[float] | None = None,
        bar_length: float | None = None,
    ) -> None:
        """``/scene`` (foxglove.SceneUpdate) and ``/tf`` (foxglove.FrameTransforms) at
        `scene_rate`: calls between two rate ticks, and invalid states, are dropped.

        attachments: d_i (m) along n, as `system.attachments`; bar_length: m (defaults: the
        constructor's).
        """
        tick = math.floor(t * self._scene_rate + 1e-6)
        if tick <= self._scene_tick or not state.valid:
            return
        self._scene_tick = tick
        ns = log_ns(t)
        poses = scene.scene_poses(state, setpoint)
        attachments = self._attachments if attachments is None else attachments
        p_uav = [poses["uav1"][0], poses["uav2"][0]]
        values = scene.scene_values(ns, state, attachments, p_uav)
        length = float(self._bar_length if bar_length is None else bar_length)
        self._submit("scene", ns, length, values, scene.tf_values(ns, poses))

    def write_json(
        self,
        topic: str,
        t: float,
        message: Mapping,
        schema_name: str,
        schema: Mapping | None = None,
    ) -> None:
        """Any JSON record on `topic` (tick latency ``/loop/tick``, link health ...).

        The schema is `schema` if given, else the shipped one of `schema_name`, else a bare
        ``{"type": "object"}`` titled `schema_name`. A ``timestamp`` (t) is added if absent.
        """
        ns = log_ns(t)
        msg = dict(message)
        msg.setdefault("timestamp", _stamp(ns))
        self._submit("json", ns, topic, msg, schema_name, None if schema is None else dict(schema))

    # --- lifetime --------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the file (summary, index, footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._process is not None:
            if self._conn is not None:
                try:
                    self._send()
                finally:
                    self._stop()
            return
        if self._queue is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._inner.close()
        else:
            self._sink.close()
        if self._error is not None:
            raise RuntimeError("recorder thread failed") from self._error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: What a threaded recorder queues as called (`write_event` checks its level in the call).
_QUEUED = (
    "write_config",
    "write_tick",
    "write_frame",
    "write_truth",
    "write_rc",
    "write_control",
    "write_raw",
    "write_scene",
    "write_json",
    "copy_from",
    "copy_until",
)
_RECORDS = (
    "config",
    "frame",
    "truth",
    "rc",
    "control",
    "raw",
    "event",
    "scene",
    "json",
    "copy_from",
    "copy_until",
    "tick",
)
