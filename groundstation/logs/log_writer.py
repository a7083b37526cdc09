"""The writer side of a `Recorder`: the log's channels, the JSON of each record, the MCAP
file and its flushes (docs/log-schema.md).

Its record methods take plain values only (numbers, strings, lists, dicts, bytes; the first
one the log time in ns), so a writer process can run them (groundstation/logs/transport.py);
`Recorder`'s ``write_*`` methods say what each record means.

Crash safety: small chunks, and every `flush_period` of log time the open chunk is finished
and the file flushed, so a killed process loses at most the messages of the last
`flush_period`; `groundstation.logs.read` reads such a file back.

A write error cannot end the run that records: on an `OSError` of the file (ENOSPC, EFBIG,
EIO ..., or the file removed from disk, which a flush checks) `run` stops the file where it
is (no footer: the reader recovers what it holds) and says when and why
(`RecordingStopped`); the transports then drop every later record.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from groundstation.logs import scene
from groundstation.logs.channels import (
    CONTROL,
    MOCAP_FRAME,
    POSE,
    RC,
    REQUIRED_TOPICS,
    TICK,
    load_schema,
)
from groundstation.logs.copy import LogCopy
from groundstation.logs.encode import dumps, dumps_record
from groundstation.logs.encode import ns as to_ns
from groundstation.logs.mcap_writer import McapWriter
from groundstation.logs.templates import (
    CONTROL_FLOATS,
    CONTROL_TEMPLATE,
    EMPTY,
    FRAME_TEMPLATE,
    POSE_TEMPLATE,
    RC_TEMPLATE,
    control_leaves,
)
from groundstation.logs.tick_record import TOPIC as TICK_TOPIC
from groundstation.logs.tick_record import tick_message

if TYPE_CHECKING:
    from groundstation.logs.live import LiveServer

__all__ = ["RECORDS", "ZSTD_LEVEL", "LogWriter", "RecordingStopped", "stopped_by"]

#: zstd level of the chunks: level 1 writes these JSON records both faster and smaller than
#: the library's default 3 (tests/benchmarks/bench_recorder.py measures 1 to 3)
ZSTD_LEVEL = 1
#: The header's library name (what every log written by this recorder says).
LIBRARY = "groundstation.logs.recorder"
#: The record methods of a `LogWriter` (what a recorder submits by name).
RECORDS = (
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
_E9 = 1_000_000_000
_F64 = {n: struct.Struct(f"={n}d") for n in range(0, 160)}
Message = tuple[int, int, int, bytes, int]  # channel, log time, publish time, data, sequence


def unpack_floats(numbers: bytes) -> tuple[float, ...]:
    """The float64 numbers packed by `Recorder.write_tick`, as Python floats."""
    n = len(numbers) >> 3
    unpack = _F64.get(n)
    return unpack.unpack(numbers) if unpack is not None else tuple(np.frombuffer(numbers).tolist())


@dataclasses.dataclass(frozen=True)
class RecordingStopped:
    """Why and when a recorder stopped recording: t, the log time (s) of the first record it
    could not write; reason, the error (``EFBIG: File too large``)."""

    t: float
    reason: str

    def describe(self) -> str:
        """One line for the console and the summaries."""
        return f"recording stopped at {self.t:.2f} s ({self.reason}): the log ends there"


def stopped_by(ns: float, exc: BaseException | str) -> RecordingStopped:
    """A `RecordingStopped` at log time `ns` for an error (an OSError names its errno)."""
    if isinstance(exc, OSError) and exc.errno is not None:
        why = f"{errno.errorcode.get(exc.errno, exc.errno)}: {exc.strerror}"
    else:
        why = str(exc)
    return RecordingStopped(max(float(ns), 0.0) * 1e-9, why)


class LogWriter:
    """The MCAP file at `path` (chunks of `chunk_size` bytes, `compression` per chunk, flushed
    every `flush_ns` of log time), teed to `live` if given."""

    def __init__(
        self,
        path: Path,
        chunk_size: int,
        compression: str,
        flush_ns: int,
        live: LiveServer | None = None,
    ) -> None:
        self._file = path.open("wb")
        writer = McapWriter(self._file, chunk_size, compression, zstd_level=ZSTD_LEVEL)
        self._writer = writer if live is None else live.tee(writer)  # the live view's hook
        # a batch of messages in one call (not through a live tee: it publishes each one)
        self._add_all = writer.add_messages if live is None else None
        self._mocap: dict[str, int] = {}  # the /mocap/<body> channels by body name
        self._writer.start(profile="", library=LIBRARY)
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

    def _write_all(self, messages: list[Message], latest: int) -> None:
        """`_write` of each (channel, log ns, publish ns, data, sequence), in order; `latest`:
        the newest log time among them."""
        add_all = self._add_all
        if add_all is not None and latest < self._next_flush:
            add_all(messages)  # no flush due among them: one loop in the writer
            return
        add = self._writer.add_message
        for cid, log_ns, pub_ns, data, seq in messages:
            add(cid, log_ns, data, pub_ns, seq)
            if log_ns >= self._next_flush:
                self.flush()
                self._next_flush = log_ns + self._flush_ns

    def flush(self) -> None:
        self._writer.flush()
        self._file.flush()
        if os.fstat(self._file.fileno()).st_nlink == 0:  # its folder removed, or the file
            raise OSError(errno.ENOENT, "the log file was removed from disk")

    def run(self, name: str, args: Sequence) -> RecordingStopped | None:
        """Record `name` with `args`; on a write error stop the file and say why."""
        try:
            getattr(self, name)(*args)
        except OSError as exc:
            return self.stop(stopped_by(args[0], exc))
        return None

    def stop(self, why: RecordingStopped) -> RecordingStopped:
        """Stop writing after an error: the file closed as it is (no footer: the reader
        recovers what it holds), nothing more written to it."""
        with contextlib.suppress(OSError):
            self._file.close()  # what the buffer still holds continues the file in order
        return why

    def close(self) -> RecordingStopped | None:
        """Finish the file (summary, index, footer); a write error stops it instead."""
        try:
            self._writer.finish()
            self._file.close()
        except OSError as exc:
            return self.stop(stopped_by(self._next_flush - self._flush_ns, exc))
        return None

    # --- the records (plain values in, see the Recorder's write_* for what they mean) --------

    def config(self, ns: int, msg: dict) -> None:
        self._write(self._channels["/config"], ns, ns, dumps_record(msg))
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
        msg = CONTROL_TEMPLATE.json(values, EMPTY if extra is None else dumps(extra))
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

    def event(self, ns: int, msg: dict) -> None:
        self._write(self._channels["/events"], ns, ns, dumps_record(msg))

    def scene(self, ns: int, bar_length: float, scene_values: list, tf_values: list) -> None:
        self._write(
            self._channels["/scene"], ns, ns, scene.scene_template(bar_length).json(scene_values)
        )
        self._write(self._channels["/tf"], ns, ns, scene.TF_TEMPLATE.json(tf_values))

    def json(
        self, ns: int, topic: str, msg: dict, schema_name: str, schema: Mapping | None
    ) -> None:
        self._write(self._channel(topic, schema_name, schema), ns, ns, dumps_record(msg))

    # --- one loop tick -----------------------------------------------------------------------

    def tick(
        self,
        ns: int,
        frame: tuple,
        numbers: bytes,
        setpoint_rates: tuple[bool, bool],
        scalars: tuple[float, float, float],
        flags: tuple[bool, bool, bool],
        rcs: list[tuple[int, str, Sequence[int]]],
        rc_prefix: str,
        own_commands: dict | None,
        truth_names: list[str] | None,
    ) -> None:
        """One loop tick (`Recorder.write_tick`): the records of frame, truth, rc, control and
        the ``/loop/tick`` record, in that order, from the float64 `numbers` (the frame's
        valid poses, `control_arrays`, the set-point's rates, the truth poses)."""
        f = unpack_floats(numbers)
        number, capture, receive, names, valid = frame
        pub_ns, seq = to_ns(capture), number & 0xFFFFFFFF
        out_t, state_capture, latency = scalars
        missed, state_valid, integrate = flags
        poses = self._pose_channels(names, valid)
        k = 7 * len(poses)  # where the control state's numbers start
        # the numeric leaves of the frame's, the commands' and the control state's messages
        # in one orjson dump, split at its commas (what each `Template.json` does alone)
        stamp = divmod(pub_ns, _E9)
        leaves: list = []
        for j in range(0, k, 7):
            leaves += (*stamp, *f[j : j + 7])
        leaves += (*stamp, number, capture, receive)
        for cmd_ns, _, _ in rcs:
            leaves += divmod(cmd_ns, _E9)
        leaves += control_leaves(out_t, state_capture, state_valid, f, k)
        parts = dumps(leaves)[1:-1].split(b",")
        out = self._frame_messages(parts, poses, (ns, pub_ns, seq), names, valid)
        c = k + CONTROL_FLOATS
        has_v, has_n_dot = setpoint_rates
        end = c + 3 * has_v + 3 * has_n_dot
        if truth_names is not None:
            self._write_all(out, ns)
            out = []
            self.truth(ns, truth_names, f[end:])
        j, latest, rc = 9 * len(poses) + 5, ns, RC_TEMPLATE.format
        for cmd_ns, vehicle, channels in rcs:
            data = rc % (parts[j], parts[j + 1], dumps(vehicle), dumps(channels))
            out.append((self._channel(f"{rc_prefix}/{vehicle}", RC), cmd_ns, cmd_ns, data, 0))
            latest = cmd_ns if cmd_ns > latest else latest
            j += 2
        data = CONTROL_TEMPLATE.format % (*parts[j:], EMPTY)
        out.append((self._channel("/control/state", CONTROL), ns, to_ns(out_t), data, 0))
        v = f[c : c + 3] if has_v else None
        n_dot = f[end - 3 : end] if has_n_dot else None
        sp = (f[k + 12 : k + 15], f[k + 15 : k + 18], v, n_dot)
        msg = tick_message(ns, latency, missed, state_valid, integrate, own_commands, sp)
        out.append((self._channel(TICK_TOPIC, TICK), ns, ns, dumps_record(msg), 0))
        self._write_all(out, latest)

    def _pose_channels(self, names: Sequence[str], valid: Sequence[bool]) -> list[int]:
        """The ``/mocap/<body>`` channel of each tracked body of a frame, in order."""
        mocap = self._mocap
        out = []
        for name, ok in zip(names, valid, strict=True):
            if ok:
                cid = mocap.get(name)
                if cid is None:
                    cid = mocap[name] = self._channel(f"/mocap/{name}", POSE)
                out.append(cid)
        return out

    def _frame_messages(
        self,
        parts: list[bytes],
        poses: list[int],
        times: tuple[int, int, int],
        names: list[str],
        valid: list[bool],
    ) -> list[Message]:
        """The tick's pose messages and its ``/mocap/frame`` message from the encoded leaves
        `parts` (9 a pose, then 5 of the frame); `times`: (log ns, publish ns, sequence)."""
        log_ns, pub_ns, seq = times
        pose = POSE_TEMPLATE.format
        out = [
            (cid, log_ns, pub_ns, pose % tuple(parts[9 * j : 9 * j + 9]), seq)
            for j, cid in enumerate(poses)
        ]
        j = 9 * len(poses)
        data = FRAME_TEMPLATE.format % (*parts[j : j + 5], dumps(names), dumps(valid))
        out.append((self._channel("/mocap/frame", MOCAP_FRAME), log_ns, pub_ns, data, seq))
        return out
