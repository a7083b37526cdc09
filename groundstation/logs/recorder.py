"""The flight recorder: every stage of the loop to one crash-safe MCAP file (docs/log-schema.md).

`Recorder` is the front end the loop and the other stages call: its ``write_*`` methods take
the loop's records apart into plain values (numbers, strings, lists, bytes) and submit them,
by name, to a transport (groundstation/logs/transport.py), which runs them in a `LogWriter`
(groundstation/logs/log_writer.py: the channels, the JSON, the MCAP file and its flushes) in
the call, on a thread, or in a writer process. The channels and their schemas are in
groundstation/logs/channels.py, the hot records' templates in groundstation/logs/templates.py,
``/loop/tick`` in groundstation/logs/tick_record.py.

Messages are JSON. Times: every message has log_time = the loop clock (ns) when it was
written and publish_time = the record's own time (capture time for mocap).

Crash safety: every `flush_period` of log time the open chunk is finished and the file
flushed (`McapWriter.flush`), so a killed process loses at most the messages of the last
`flush_period` (default 1 s); `groundstation.logs.read` reads such a file back.

A write error cannot end the run that records: on any `OSError` of the file (ENOSPC, EFBIG,
EIO ...), a log file removed from disk, or a writer process that is gone, the recorder stops
recording, leaves what it wrote as it is (a file without its footer, which the reader
recovers) and says so in `Recorder.stopped`; every later record is dropped.
"""

from __future__ import annotations

import functools
import json
import math
import multiprocessing
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from groundstation.logs import scene
from groundstation.logs.channels import (
    LOG_LEVELS,
    PHASE_EVENT_NAME,
    REQUIRED_TOPICS,
    load_schema,
)
from groundstation.logs.encode import ns as _ns
from groundstation.logs.encode import plain
from groundstation.logs.log_writer import LogWriter, RecordingStopped, stopped_by
from groundstation.logs.templates import (
    control_arrays,
    control_message,
    control_values,
    finite_or_none,
    pose_message,
)
from groundstation.logs.transport import (
    InlineWriter,
    RecorderThread,
    Transport,
    Unwritable,
    WriterProcess,
)
from groundstation.signals import ControlOutput, RcCommand, Setpoint, SystemState
from mocap.frames import PoseFrame

if TYPE_CHECKING:
    from groundstation.logs.live import LiveServer
    from groundstation.loop import Tick

__all__ = [
    "LOG_LEVELS",
    "PHASE_EVENT_NAME",
    "REQUIRED_TOPICS",
    "Recorder",
    "RecordingStopped",
    "control_message",
    "finite_or_none",
    "load_schema",
    "pose_message",
]

_WRITERS = ("inline", "thread", "process")
#: What a threaded recorder queues as called (`write_event` checks its level in the call).
_QUEUED = (
    "write_config",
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
_stamp = scene.stamp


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
        caller only takes the numbers out of its records and hands them over in batches,
        at least every tenth of `flush_period` of log time; groundstation/logs/transport.py
        says what a kill of either process loses). The file's content is the same in all
        three. The loop records a whole tick with one `write_tick`: the caller packs the
        tick's numbers (float64 arrays) into one buffer, the writer builds every record
        from it.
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
        self.writer = mode
        self._scene_rate = scene_rate
        self._attachments = tuple(attachments)
        self._bar_length = bar_length
        self._scene_tick = -1
        self._truth_rate = truth_rate
        self._truth_tick = -1
        self._closed = False
        flush_ns = _ns(flush_period)
        self._transport: Transport
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # nothing can be recorded: the run goes on all the same
            mode = "none"
            self._transport = Unwritable(stopped_by(0, exc))
        if mode == "process":
            self._transport = WriterProcess(self.path, chunk_size, compression, flush_ns)
        elif mode == "thread":
            # a recorder on the thread: the caller queues its calls as they are (its records
            # are immutable), the thread takes the numbers out, encodes and writes
            rec = Recorder(
                path, chunk_size, flush_period, scene_rate, False, compression,
                attachments, bar_length, live, inner, truth_rate,
            )  # fmt: skip
            thread = RecorderThread(rec, rec._submit)
            self._transport = thread
            for name in _QUEUED:
                setattr(self, name, functools.partial(thread.call, name))
            self.write_tick = functools.partial(_queue_tick, thread)  # type: ignore[method-assign]
        elif mode == "inline":
            try:
                self._transport = InlineWriter(
                    LogWriter(self.path, chunk_size, compression, flush_ns, live)
                )
            except OSError as exc:
                self._transport = Unwritable(stopped_by(0, exc))
        self._submit: Callable[..., None] = self._transport.submit

    # --- the loop's stages -----------------------------------------------------------------

    def write_config(self, t: float, config: Mapping) -> None:
        """``/config``: the full resolved config (plain mapping, e.g. `to_plain(config)`), once
        at start, flushed at once so even a killed log can be replayed."""
        msg = json.loads(json.dumps(config, default=plain))
        self._submit("config", _ns(t), msg)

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
        args = (_ns(capture), number & 0xFFFFFFFF, prefix, names, valid, poses, side)
        self._submit("frame", _ns(t), *args)

    def write_truth(self, t: float, poses: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """``/sim/truth/<name>`` (foxglove.PoseInFrame): the plant's (position, quaternion
        x y z w) per body, world frame; the bar's body x along its n. At `truth_rate`."""
        if not self._truth_due(t):
            return
        numbers: list[float] = []
        for position, orientation in poses.values():
            numbers += np.asarray(position).tolist()
            numbers += np.asarray(orientation).tolist()
        self._submit("truth", _ns(t), list(poses), numbers)

    def write_tick(
        self,
        tick: Tick,
        *,
        truth: Callable[[], Mapping[str, tuple[np.ndarray, np.ndarray]]] | None = None,
        rc_prefix: str = "/rc",
        scene: bool = False,
    ) -> None:
        """Everything the loop records of one `tick`, in one call (its one recording call): the
        messages of `write_frame`, `write_truth` (of `truth()`, called only when
        `truth_rate` keeps it), `write_rc` per sent command (on `rc_prefix`), `write_control`
        and the ``/loop/tick`` record (groundstation/logs/tick_record.py: latency s, deadline
        miss, valid, the supervisor's integrate flag and its own commands (a release), the
        set-point the law used: what a replay re-applies), in that order; then, if `scene`,
        `write_scene`. The numbers of the state, set-point and output (float64 arrays)
        travel as one packed buffer."""
        t, frame, state, setpoint, out = tick.t, tick.frame, tick.state, tick.setpoint, tick.output
        integrate, own_commands = tick.decision.integrate, tick.decision.commands
        names, valid, arrays = _frame_arrays(frame)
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
            _ns(t),
            (int(frame.frame_number), float(frame.capture_time), float(frame.receive_time),
             names, valid),
            b"".join([a.tobytes() for a in arrays]),
            (v is not None, n_dot is not None),
            (float(out.t), float(state.capture_time), float(tick.latency)),
            (bool(tick.missed), bool(state.valid), bool(integrate)),
            [(_ns(c.t), c.vehicle, tuple(c.channels)) for c in tick.commands],
            rc_prefix,
            own,
            truth_names,
        )  # fmt: skip
        if scene:
            self.write_scene(t, state, setpoint)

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
        self._submit("rc", _ns(cmd.t), topic_prefix, cmd.vehicle, tuple(cmd.channels))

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
        self._submit("control", _ns(t), _ns(out.t), topic, values, extra)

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
        ns = _ns(t)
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
        ns = _ns(t)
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
        ns = _ns(t)
        msg = dict(message)
        msg.setdefault("timestamp", _stamp(ns))
        self._submit("json", ns, topic, msg, schema_name, None if schema is None else dict(schema))

    # --- lifetime --------------------------------------------------------------------------

    @property
    def stopped(self) -> RecordingStopped | None:
        """None while recording; once a write error stopped it, when and why (the records
        after that are dropped, the file holds what came before)."""
        return self._transport.stopped

    def close(self) -> None:
        """Finish the file (summary, index, footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._transport.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _queue_tick(
    thread: RecorderThread,
    *args: Any,
    truth: Callable[[], Mapping] | None = None,
    **kw: Any,
) -> None:
    """`write_tick`, queued for a threaded recorder: the truth is read now, not when the
    thread gets to it."""
    if truth is not None:
        poses = truth()
        truth = lambda: poses  # noqa: E731
    thread.call("write_tick", *args, truth=truth, **kw)


def _frame_arrays(frame: PoseFrame) -> tuple[list[str], list[bool], list[np.ndarray]]:
    """A frame's body names, valid flags and the float64 position and orientation of each
    valid body, in order."""
    names = []
    valid = []
    arrays: list[np.ndarray] = []
    for body in frame.bodies:
        names.append(body.name)
        ok = bool(body.valid)
        valid.append(ok)
        if ok:
            arrays.append(np.asarray(body.position, dtype=float))
            arrays.append(np.asarray(body.orientation, dtype=float))
    return names, valid, arrays
