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

import dataclasses
import enum
import json
import math
import queue
import threading
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from groundstation.logs import scene
from groundstation.signals import ControlOutput, RcCommand, Setpoint, SystemState
from mocap.frames import PoseFrame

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

_COMPRESSION = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}


def load_schema(name: str) -> bytes | None:
    """The shipped JSON schema text of `name` (``foxglove.X`` or ``groundstation.X``), or None."""
    package, _, leaf = name.partition(".")
    node = resources.files("groundstation").joinpath("schemas", package, f"{leaf}.json")
    return node.read_bytes() if node.is_file() else None


def _ns(t: float) -> int:
    """Seconds (float) -> non-negative integer nanoseconds."""
    return round(t * 1e9) if t > 0.0 else 0


_stamp = scene.stamp


def _vec(a: Sequence[float]) -> dict:
    return {"x": a[0], "y": a[1], "z": a[2]}


def pose_message(ts: dict, position: np.ndarray, orientation: np.ndarray) -> dict:
    """A ``foxglove.PoseInFrame`` message as a dict (the reference the fast template matches)."""
    x, y, z = position.tolist()
    qx, qy, qz, qw = orientation.tolist()
    return {
        "timestamp": ts,
        "frame_id": scene.WORLD_FRAME,
        "pose": {
            "position": {"x": x, "y": y, "z": z},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
        },
    }


# Fast paths: the hot messages as %-templates of the exact text the JSON encoder writes for the
# dicts above (compact separators, floats by repr, keys in the same order; a test checks the
# bytes are equal). A template is filled only when every number is finite (`_all_finite`);
# otherwise the dict is built and non-finite numbers become null, as before.
_XYZ = '{"x":%r,"y":%r,"z":%r}'
_TS = '{"sec":%d,"nsec":%d}'
_POSE_TEXT = (
    '{"timestamp":' + _TS + ',"frame_id":' + json.dumps(scene.WORLD_FRAME)
    + ',"pose":{"position":' + _XYZ + ',"orientation":{"x":%r,"y":%r,"z":%r,"w":%r}}}'
)  # fmt: skip
_FRAME_TEXT = (
    '{"timestamp":' + _TS + ',"frame_number":%d,"capture_time":%r,"receive_time":%r,'
    '"bodies":%s,"valid":[%s]}'
)
_RC_TEXT = '{"timestamp":' + _TS + ',"vehicle":%s,"channels":[%s]}'
_UAV_TEXT = (
    '{"position":' + _XYZ + ',"velocity":' + _XYZ + ',"yaw":%r,"cable_dir":' + _XYZ
    + ',"cable_angle":%r,"force":' + _XYZ + ',"position_error":' + _XYZ
    + ',"velocity_error":' + _XYZ + ',"integral":%r}'
)  # fmt: skip
_CONTROL_TEXT = (
    '{"timestamp":' + _TS + ',"t":%r,"capture_time":%r,"valid":%s,'
    '"bar":{"position":' + _XYZ + ',"velocity":' + _XYZ + ',"n":' + _XYZ + ',"omega":' + _XYZ
    + ',"pitch":%r,"yaw":%r},"setpoint":{"position":' + _XYZ + ',"n":' + _XYZ + ',"yaw":%r},'
    '"uav1":' + _UAV_TEXT + ',"uav2":' + _UAV_TEXT + ',"extra":%s}'
)  # fmt: skip
_BOOL = ("false", "true")


def _all_finite(values: Sequence[float]) -> bool:
    """True if no value is NaN or infinite (a sum of finite floats is finite; NaN and inf
    propagate; a finite sum that overflows only sends the caller to the slow path)."""
    s = sum(values)
    return s - s == 0.0


def control_message(
    state: SystemState,
    setpoint: Setpoint,
    out: ControlOutput,
    extra: Mapping[str, float] | None,
) -> dict:
    """The ``/control/state`` message as a dict (the reference the fast template matches)."""
    pub_ns = _ns(out.t)
    nx, ny, nz = state.n.tolist()
    sx, sy, sz = setpoint.n.tolist()
    msg = {
        "timestamp": _stamp(pub_ns),
        "t": float(out.t),
        "capture_time": float(state.capture_time),
        "valid": bool(state.valid),
        "bar": {
            "position": _vec(state.p.tolist()),
            "velocity": _vec(state.v.tolist()),
            "n": {"x": nx, "y": ny, "z": nz},
            "omega": _vec(state.omega.tolist()),
            "pitch": math.asin(max(-1.0, min(1.0, nz))) if math.isfinite(nz) else None,
            "yaw": math.atan2(ny, nx),
        },
        "setpoint": {
            "position": _vec(setpoint.p.tolist()),
            "n": {"x": sx, "y": sy, "z": sz},
            "yaw": math.atan2(sy, sx),
        },
    }
    p_uav = state.p_uav.tolist()
    v_uav = state.v_uav.tolist()
    dirs = state.cable_dirs.tolist()
    force = out.force.tolist()
    e_p = out.position_error.tolist()
    e_v = out.velocity_error.tolist()
    xi = out.integral.tolist()
    yaw = state.yaw_uav.tolist()
    for i, name in enumerate(("uav1", "uav2")):
        cz = dirs[i][2]
        msg[name] = {
            "position": _vec(p_uav[i]),
            "velocity": _vec(v_uav[i]),
            "yaw": yaw[i],
            "cable_dir": _vec(dirs[i]),
            "cable_angle": math.acos(max(-1.0, min(1.0, cz))) if math.isfinite(cz) else None,
            "force": _vec(force[i]),
            "position_error": _vec(e_p[i]),
            "velocity_error": _vec(e_v[i]),
            "integral": xi[i],
        }
    msg["extra"] = {k: float(v) for k, v in extra.items()} if extra else {}
    return msg


def _pose(sec: int, nsec: int, position: np.ndarray, orientation: np.ndarray) -> Any:
    """A foxglove.PoseInFrame for `_emit`: the template when finite, else the dict."""
    values = (*position.tolist(), *orientation.tolist())
    if _all_finite(values):
        return (_POSE_TEXT, (sec, nsec, *values))
    return pose_message({"sec": sec, "nsec": nsec}, position, orientation)


def finite_or_none(obj: Any) -> Any:
    """`obj` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    return obj


def _plain(obj: Any) -> Any:
    """JSON fallback for config values: dataclasses, paths, enums, numpy."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to the log")


class Recorder:
    """Writes the loop's records to an MCAP file (docs/log-schema.md lists every channel).

    Parameters
    ----------
    path: the .mcap file (created; parent folders too).
    chunk_size: bytes of messages per MCAP chunk before it is written out.
    flush_period: s of log time between forced flushes (chunk finished + file flushed):
        the most a SIGKILL can lose.
    scene_rate: Hz of ``/scene`` and ``/tf`` (`write_scene` drops calls in between).
    threaded: encode and write on a background thread (a queue), keeping the JSON encoding
        and file I/O off the caller's hot path; the file's content is identical.
    compression: ``"lz4"`` (default), ``"zstd"`` or ``"none"``, per chunk.
    attachments, bar_length: the scene's geometry (`system.attachments`, d_i in m along n;
        `system.bar_length`, m), used when `write_scene` is not given them.
    live: a `groundstation.logs.live.LiveServer` to tee every written message into (the live
        Foxglove view), or None.
    """

    def __init__(
        self,
        path: Path | str,
        chunk_size: int = 65536,
        flush_period: float = 1.0,
        scene_rate: float = 20.0,
        threaded: bool = False,
        compression: str = "lz4",
        attachments: Sequence[float] = (1.0, -1.0),
        bar_length: float = 2.0,
        live: LiveServer | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        writer = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer = writer if live is None else live.tee(writer)  # the live view's hook
        self._writer.start(profile="", library="groundstation.logs.recorder")
        self._flush_ns = _ns(flush_period)
        self._next_flush = 0
        self._scene_rate = scene_rate
        self._attachments = tuple(attachments)
        self._bar_length = bar_length
        self._scene_tick = -1
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._names_text: dict[Any, str] = {}  # JSON text of body-name lists, vehicle names
        self._encode = json.JSONEncoder(separators=(",", ":"), check_circular=False).encode
        self._closed = False
        self._queue: queue.SimpleQueue | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        if threaded:
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
            self._thread.start()
        for topic, schema_name in REQUIRED_TOPICS.items():
            self._channel(topic, schema_name)

    # --- plumbing --------------------------------------------------------------------------

    def _channel(self, topic: str, schema_name: str, schema: Mapping | bytes | None = None) -> int:
        """The channel id of `topic`, registering it (and its schema: `schema` as a mapping or
        as the exact bytes, else the shipped one) on first use, in write order (ids are
        sequential, as the mcap writer assigns them)."""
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
            sid = self._schemas[schema_name] = len(self._schemas) + 1
            self._call(partial(self._register_schema, sid, schema_name, data))
        cid = self._channels[topic] = len(self._channels) + 1
        self._call(partial(self._register_channel, cid, topic, sid))
        return cid

    def _register_schema(self, sid: int, name: str, data: bytes) -> None:
        if self._writer.register_schema(name, "jsonschema", data) != sid:
            raise RuntimeError(f"schema id of {name} out of order")

    def _register_channel(self, cid: int, topic: str, sid: int) -> None:
        if self._writer.register_channel(topic, "json", sid) != cid:
            raise RuntimeError(f"channel id of {topic} out of order")

    def _emit(self, cid: int, log_ns: int, pub_ns: int, msg: Any, seq: int = 0) -> None:
        """Queue or write `msg`: a dict (JSON-encoded), a (template, values) pair of finite
        numbers (filled with %), or bytes (written as they are)."""
        if self._queue is None:
            self._write(cid, log_ns, pub_ns, msg, seq)
        else:
            if self._error is not None:
                raise RuntimeError("recorder thread failed") from self._error
            self._queue.put((cid, log_ns, pub_ns, msg, seq))

    def _write(self, cid: int, log_ns: int, pub_ns: int, msg: Any, seq: int) -> None:
        kind = type(msg)
        if kind is tuple:
            data = (msg[0] % msg[1]).encode()
        elif kind is bytes:
            data = msg
        else:
            text = self._encode(msg)
            if "NaN" in text or "Infinity" in text:
                text = self._encode(finite_or_none(msg))
            data = text.encode()
        self._writer.add_message(cid, log_ns, data, pub_ns, seq)
        if log_ns >= self._next_flush:
            self._flush()
            self._next_flush = log_ns + self._flush_ns

    def _flush(self) -> None:
        flush: Callable[[], None] | None = getattr(self._writer, "flush", None)
        if flush is not None:  # mcap >= 1.6; older writers finish chunks by size only
            flush()
        self._file.flush()

    def _drain(self) -> None:
        assert self._queue is not None
        while (item := self._queue.get()) is not None:
            if self._error is not None:
                continue
            try:
                if callable(item):
                    item()
                else:
                    self._write(*item)
            except BaseException as exc:
                self._error = exc

    # --- the loop's stages -----------------------------------------------------------------

    def write_config(self, t: float, config: Mapping) -> None:
        """``/config``: the full resolved config (plain mapping, e.g. `to_plain(config)`), once
        at start, flushed at once so even a killed log can be replayed."""
        ns = _ns(t)
        msg = json.loads(json.dumps(config, default=_plain))
        self._emit(self._channels["/config"], ns, ns, msg)
        self._call(self._flush)

    def write_frame(self, t: float, frame: PoseFrame, prefix: str = "/mocap") -> None:
        """``<prefix>/<body>`` (foxglove.PoseInFrame) per tracked body, then
        ``<prefix>/frame`` (groundstation.MocapFrame): frame number, exact capture and receive
        times, body names and valid flags. A lost body gets no pose message (JSON has no NaN,
        and a stale pose would be drawn as current); its valid flag says it was lost.
        The MCAP sequence of every message of the frame is the frame number (mod 2^32).
        """
        log_ns = _ns(t)
        pub_ns = _ns(frame.capture_time)
        sec, nsec = divmod(pub_ns, 1_000_000_000)
        seq = frame.frame_number & 0xFFFFFFFF
        names = []
        valid = []
        for body in frame.bodies:
            names.append(body.name)
            ok = bool(body.valid)
            valid.append(ok)
            if ok:
                cid = self._channel(f"{prefix}/{body.name}", POSE)
                self._emit(
                    cid, log_ns, pub_ns, _pose(sec, nsec, body.position, body.orientation), seq
                )
        capture, receive = float(frame.capture_time), float(frame.receive_time)
        key = tuple(names)
        bodies = self._names_text.get(key)
        if bodies is None:
            bodies = self._names_text[key] = self._encode(names)
        if _all_finite((capture, receive)):
            flags = ",".join([_BOOL[v] for v in valid])
            side: Any = (
                _FRAME_TEXT,
                (sec, nsec, frame.frame_number, capture, receive, bodies, flags),
            )
        else:
            side = {
                "timestamp": {"sec": sec, "nsec": nsec},
                "frame_number": int(frame.frame_number),
                "capture_time": capture,
                "receive_time": receive,
                "bodies": names,
                "valid": valid,
            }
        self._emit(self._channel(f"{prefix}/frame", MOCAP_FRAME), log_ns, pub_ns, side, seq)

    def write_truth(self, t: float, poses: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """``/sim/truth/<name>`` (foxglove.PoseInFrame): the plant's (position, quaternion
        x y z w) per body, world frame; the bar's body x along its n."""
        ns = _ns(t)
        sec, nsec = divmod(ns, 1_000_000_000)
        for name, (position, orientation) in poses.items():
            cid = self._channel(f"/sim/truth/{name}", POSE)
            msg = _pose(sec, nsec, np.asarray(position), np.asarray(orientation))
            self._emit(cid, ns, ns, msg)

    def write_rc(self, cmd: RcCommand, topic_prefix: str = "/rc") -> None:
        """``<topic_prefix>/<vehicle>`` (groundstation.RcCommand): the 18 channel values sent."""
        ns = _ns(cmd.t)
        name = self._names_text.get(cmd.vehicle)
        if name is None:
            name = self._names_text[cmd.vehicle] = self._encode(cmd.vehicle)
        channels = ",".join(map(str, map(int, cmd.channels)))
        msg = (_RC_TEXT, (*divmod(ns, 1_000_000_000), name, channels))
        self._emit(self._channel(f"{topic_prefix}/{cmd.vehicle}", RC), ns, ns, msg)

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
        log_ns = _ns(t)
        pub_ns = _ns(out.t)
        cid = self._channel(topic, CONTROL)
        extra_text = "{}"
        if extra:
            extra_text = self._encode({k: float(v) for k, v in extra.items()})
        nx, ny, nz = n = state.n.tolist()
        sn = setpoint.n.tolist()
        sx, sy = sn[0], sn[1]
        pu, vu, dirs = state.p_uav.tolist(), state.v_uav.tolist(), state.cable_dirs.tolist()
        force, e_p = out.force.tolist(), out.position_error.tolist()
        e_v, xi, yaw = out.velocity_error.tolist(), out.integral.tolist(), state.yaw_uav.tolist()
        values = (
            float(out.t), float(state.capture_time),
            *state.p.tolist(), *state.v.tolist(), *n, *state.omega.tolist(),
            math.asin(max(-1.0, min(1.0, nz))), math.atan2(ny, nx),
            *setpoint.p.tolist(), *sn, math.atan2(sy, sx),
            *pu[0], *vu[0], yaw[0], *dirs[0], math.acos(max(-1.0, min(1.0, dirs[0][2]))),
            *force[0], *e_p[0], *e_v[0], xi[0],
            *pu[1], *vu[1], yaw[1], *dirs[1], math.acos(max(-1.0, min(1.0, dirs[1][2]))),
            *force[1], *e_p[1], *e_v[1], xi[1],
        )  # fmt: skip
        if _all_finite(values) and "NaN" not in extra_text and "Infinity" not in extra_text:
            sec, nsec = divmod(pub_ns, 1_000_000_000)
            text = (sec, nsec, values[0], values[1], _BOOL[bool(state.valid)], *values[2:])
            msg: Any = (_CONTROL_TEXT, (*text, extra_text))
        else:  # an invalid estimate: the dict, its non-finite numbers written as null
            msg = control_message(state, setpoint, out, extra)
        self._emit(cid, log_ns, pub_ns, msg)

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
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic, schema_name or "unknown", schema_bytes or None)
        self._emit(cid, log_ns, pub_ns, bytes(data), seq)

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
        self._emit(self._channels["/events"], ns, ns, msg)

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
        update = scene.scene_update(
            ns,
            state,
            setpoint,
            self._attachments if attachments is None else attachments,
            self._bar_length if bar_length is None else bar_length,
        )
        self._emit(self._channels["/scene"], ns, ns, update)
        self._emit(self._channels["/tf"], ns, ns, scene.frame_transforms(ns, state, setpoint))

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
        self._emit(self._channel(topic, schema_name, schema), ns, ns, msg)

    # --- lifetime --------------------------------------------------------------------------

    def _call(self, fn: Callable[[], None]) -> None:
        """Run `fn` in write order (on the writer thread when threaded)."""
        if self._queue is None:
            fn()
        else:
            self._queue.put(fn)

    def close(self) -> None:
        """Finish the file (summary, index, footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._queue is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join()
        self._writer.finish()
        self._file.close()
        if self._error is not None:
            raise RuntimeError("recorder thread failed") from self._error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
