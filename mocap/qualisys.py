"""Qualisys QTM as a pose source, through the official real-time SDK `qtm_rt` (asyncio).

The SDK's client runs in a background thread with its own event loop; frames reach the
synchronous loop through a bounded thread-safe queue.  After a lost connection the thread
reconnects (every `reconnect_delay` s) while `frames()` / `poll()` keep serving.

Rotation matrix order.  A 6D body is 3 float32 position (mm) and 9 float32 rotation-matrix
entries.  `qtm_rt` does not reorder them: `packet.get_6d()` returns the 9 wire floats as
`RT6DBodyRotation.matrix` in wire order (qtm_rt/packet.py, `_get_tuple(RT6DBodyRotation..)`
unpacks ``<9f`` as-is).  QTM sends them column-major, R = [[m0, m3, m6], [m1, m4, m7],
[m2, m5, m8]], which is how Qualisys' own Python drone SDK reads them (qfly/pose.py,
`Pose.from_qtm_6d`).  The emulator `sitl.wire.qtm_server` writes R column-major, and
tests/mocap/test_qualisys.py checks a known non-symmetric rotation (90 deg about z, where the two
orders give opposite quaternions) end to end through the real SDK.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import queue
import struct
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import qtm_rt
from qtm_rt.packet import (
    QRTComponentType,
    RT6DBodyPosition,
    RT6DBodyRotation,
    RT6DComponent,
)

from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import shepperd
from mocap.udp import DEFAULT_BODY_NAMES, CaptureClockMap

__all__ = [
    "QualisysSource",
    "QualisysStats",
    "frame_from_6d",
    "parse_6d_body_names",
    "rotation_from_qtm",
]

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class QualisysStats:
    """Counters of a `QualisysSource`.

    frames: frames decoded and queued.  dropped: frames discarded because the consumer
    fell behind (queue full; the oldest goes).  skipped: frames passed over by `poll()`
    because a newer one was queued.  decode_errors: data packets without a usable 6D
    component.  missed_frames: gaps in QTM's frame numbers (frames QTM did not send).
    connects: successful (re)connections; reconnects = connects - 1 when positive.
    connected: streaming now.  qtm_bodies: the 6D body names QTM last reported.
    rejected: packets whose frame number or timestamp did not advance on the last frame's
    (a replayed or reordered packet), dropped.
    """

    frames: int
    dropped: int
    skipped: int
    decode_errors: int
    missed_frames: int
    connects: int
    reconnects: int
    connected: bool
    qtm_bodies: tuple[str, ...]
    rejected: int = 0


def parse_6d_body_names(xml: bytes | str) -> tuple[str, ...]:
    """The 6D body names, in stream order, of a ``getparameters 6d`` answer.

    Works for the current layout (``<The_6D><Body><Name>``) and the older one
    (``<The_6D><Bodies>n</Bodies><Body><Name>``), both reading ``Body/Name``.
    """
    text = xml.decode("utf-8", "replace") if isinstance(xml, bytes) else xml
    root = ET.fromstring(text.rstrip("\0"))
    six_d = root if root.tag == "The_6D" else root.find("The_6D")
    if six_d is None:
        return ()
    return tuple((b.findtext("Name") or "").strip() for b in six_d.findall("Body"))


def rotation_from_qtm(matrix: Sequence[float]) -> np.ndarray:
    """Body-to-world rotation matrix from QTM's 9 column-major floats (see module doc)."""
    return np.asarray(matrix, dtype=float).reshape(3, 3).T


def frame_from_6d(
    packet: qtm_rt.QRTPacket,
    index: Mapping[str, int | None],
    receive_time: float,
    capture_time: float,
) -> PoseFrame | None:
    """Assemble a PoseFrame from a 6D data packet; None if it has no 6D component.

    index: config name -> position of its body in the 6D component (None: QTM lacks it).
    Positions mm -> m; a NaN body (QTM lost it) is a BodyPose with valid=False.

    Only the 6D component is read, through the SDK's own layout (`packet.components`, the
    ``RT6DComponent`` header, then per body ``RT6DBodyPosition`` + ``RT6DBodyRotation``), and
    only the configured bodies are unpacked; a component shorter than its body count raises
    ``struct.error`` as `packet.get_6d()` does. The quaternion is `matrix_to_quat` of
    `rotation_from_qtm` in the same arithmetic on floats (`_quat_from_qtm`), bit for bit.
    """
    start = packet.components.get(_COMPONENT_6D)
    if start is None:
        return None
    data = packet.data
    body_count = _6D_HEADER.unpack_from(data, start)[0]
    first = start + _6D_HEADER.size
    if body_count > 0 and len(data) < first + body_count * _6D_BODY.size:
        raise struct.error(f"6D component of {body_count} bodies is {len(data) - first} bytes")
    unpack = _6D_BODY.unpack_from
    poses = []
    for name, i in index.items():
        if i is None or i >= body_count:
            poses.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), False))
            continue
        v = unpack(data, first + i * _6D_BODY.size)
        # 12 float32 values summed in float64 cannot overflow: finite sum = all finite
        if not math.isfinite(
            v[0] + v[1] + v[2] + v[3] + v[4] + v[5] + v[6] + v[7] + v[8] + v[9] + v[10] + v[11]
        ):
            poses.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), False))
            continue
        p = np.array((v[0] / 1000.0, v[1] / 1000.0, v[2] / 1000.0))
        poses.append(BodyPose(name, p, _quat_from_qtm(v), True))
    return PoseFrame(packet.framenumber, capture_time, receive_time, tuple(poses))


_COMPONENT_6D = QRTComponentType.Component6d
_6D_HEADER = RT6DComponent.format
# one body: RT6DBodyPosition (3 float32, mm) then RT6DBodyRotation (9 float32), as get_6d reads
_6D_BODY = struct.Struct(
    "<" + RT6DBodyPosition.format.format[1:] + RT6DBodyRotation.format.format[1:]
)


def _quat_from_qtm(v: Sequence[float]) -> np.ndarray:
    """`matrix_to_quat(rotation_from_qtm(v[3:12]))` on floats (Shepperd's method), bit for bit.

    The wire's column-major entries v[3 + 3c + r] are R[r][c]; the normalisation divides by
    ``sqrt(q . q)`` with numpy's dot, as `np.linalg.norm` computes it.
    """
    m00, m10, m20, m01, m11, m21, m02, m12, m22 = v[3:12]
    q = shepperd(m00, m01, m02, m10, m11, m12, m20, m21, m22)
    a = np.array(q)
    n = math.sqrt(a.dot(a))
    x, y, z, w = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    if w < 0.0:
        return np.array((-x, -y, -z, -w))
    return np.array((x, y, z, w))


class QualisysSource:
    """Streams 6D frames from QTM (or `sitl.wire.qtm_server.QtmServer`) as PoseFrames.

    Parameters
    ----------
    host, port: QTM's address; 22223 is the little-endian port `qtm_rt` speaks.
    body_names: config name -> QTM 6D body name; frames carry the config names in this
        order.  A configured body QTM does not report is always lost (valid=False).
    clock: the loop clock (s), stamps receive_time.
    version: RT protocol version requested.
    reconnect_delay: s between connection attempts.
    timeout: s allowed for each command answer (and for the connect handshake).
    clock_offset, nominal_latency: how QTM's timestamp (us) maps to the loop clock, see
        `mocap.udp.CaptureClockMap`; clock_offset=0 when QTM stamps with the loop's clock
        (the emulator with a shared clock).
    queue_size: frames buffered for the consumer; when full the oldest is dropped.

    The connection starts at construction; `close()` stops it.
    """

    def __init__(
        self,
        host: str,
        port: int = 22223,
        body_names: Mapping[str, str] = DEFAULT_BODY_NAMES,
        clock: Callable[[], float] = time.monotonic,
        version: str = "1.25",
        reconnect_delay: float = 0.5,
        timeout: float = 5.0,
        clock_offset: float | None = None,
        nominal_latency: float = 0.0,
        queue_size: int = 64,
    ) -> None:
        self._host = host
        self._port = port
        self._names = dict(body_names)
        self._clock = clock
        self._version = version
        self._reconnect_delay = reconnect_delay
        self._timeout = timeout
        self._map = CaptureClockMap(clock_offset, nominal_latency)
        self._queue: queue.Queue[PoseFrame] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._counts = dict.fromkeys(
            (
                "frames",
                "dropped",
                "skipped",
                "decode_errors",
                "missed_frames",
                "connects",
                "rejected",
            ),
            0,
        )
        self._connected = False
        self._qtm_bodies: tuple[str, ...] = ()
        self._index: dict[str, int | None] = dict.fromkeys(self._names)
        self._last_frame_number: int | None = None
        self._last_timestamp = -1
        self._closed = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._thread_main, name="qualisys", daemon=True)
        self._thread.start()
        self._ready.wait()

    # --- consumer side -------------------------------------------------------------------
    @property
    def stats(self) -> QualisysStats:
        """A snapshot of the counters."""
        with self._lock:
            c = dict(self._counts)
            return QualisysStats(
                c["frames"],
                c["dropped"],
                c["skipped"],
                c["decode_errors"],
                c["missed_frames"],
                c["connects"],
                max(c["connects"] - 1, 0),
                self._connected,
                self._qtm_bodies,
                c["rejected"],
            )

    def poll(self, timeout: float = 0.0) -> PoseFrame | None:
        """The newest queued frame (older queued ones are skipped), waiting up to
        `timeout` s for one; None if none came."""
        try:
            frame = self._queue.get(timeout=timeout) if timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            return None
        skipped = 0
        while True:
            try:
                frame = self._queue.get_nowait()
                skipped += 1
            except queue.Empty:
                break
        if skipped:
            with self._lock:
                self._counts["skipped"] += skipped
        return frame

    def next_frame(self, timeout: float) -> PoseFrame | None:
        """The oldest queued frame (none skipped), waiting up to `timeout` s; else None."""
        try:
            return self._queue.get(timeout=timeout) if timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            return None

    def frames(self, idle_timeout: float = 0.1) -> Iterator[PoseFrame]:
        """Yield every frame in order as it arrives, across reconnections, until close()."""
        while not self._closed.is_set():
            frame = self.next_frame(idle_timeout)
            if frame is not None:
                yield frame

    def close(self) -> None:
        """Stop streaming, disconnect and end the thread; `frames()` then ends."""
        if self._closed.is_set():
            return
        self._closed.set()
        if self._loop is not None and self._stop is not None:
            with contextlib.suppress(RuntimeError):  # loop already gone
                self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=self._timeout + 2.0)

    def __enter__(self) -> QualisysSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- SDK side (runs in the thread's event loop) ---------------------------------------
    def _thread_main(self) -> None:
        asyncio.run(self._run())

    async def _run(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._ready.set()
        if self._closed.is_set():
            return
        while not self._stop.is_set():
            try:
                await self._session()
            except Exception as e:  # any failure means: log, reconnect later
                LOG.warning("QTM %s:%d: %s", self._host, self._port, e)
            with self._lock:
                self._connected = False
            if self._stop.is_set():
                break
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._stop.wait(), self._reconnect_delay)

    async def _session(self) -> None:
        loop = asyncio.get_running_loop()
        lost: asyncio.Future[Any] = loop.create_future()

        def on_disconnect(exc: object) -> None:
            if not lost.done():
                lost.set_result(exc)

        conn = await asyncio.wait_for(
            qtm_rt.connect(
                self._host,
                self._port,
                version=self._version,
                on_disconnect=on_disconnect,
                timeout=self._timeout,
            ),
            self._timeout,
        )
        if conn is None:  # refused, or the version was not accepted (the SDK logs why)
            return
        try:
            names = parse_6d_body_names(await conn.get_parameters(["6d"]))
            missing = [q for q in self._names.values() if q not in names]
            if missing:
                LOG.warning("QTM has no 6D body %s (it has %s)", missing, names)
            self._index = {
                c: (names.index(q) if q in names else None) for c, q in self._names.items()
            }
            self._map.reset()
            self._last_frame_number = None
            self._last_timestamp = -1
            await conn.stream_frames(components=["6d"], on_packet=self._on_packet)
            with self._lock:
                self._qtm_bodies = names
                self._connected = True
                self._counts["connects"] += 1
            assert self._stop is not None  # set by _run before connecting
            stop_wait = asyncio.ensure_future(self._stop.wait())
            await asyncio.wait([lost, stop_wait], return_when=asyncio.FIRST_COMPLETED)
            stop_wait.cancel()
            if not lost.done():
                with contextlib.suppress(qtm_rt.QRTCommandException):
                    await conn.stream_frames_stop()
        finally:
            if conn.has_transport():
                conn.disconnect()

    def _on_packet(self, packet: qtm_rt.QRTPacket) -> None:
        now = self._clock()
        last = self._last_frame_number
        if last is not None and not (
            packet.framenumber > last and packet.timestamp > self._last_timestamp
        ):
            with self._lock:
                self._counts["rejected"] += 1
            return
        self._last_timestamp = packet.timestamp
        try:
            capture = self._map(packet.timestamp * 1e-6, now)
            frame = frame_from_6d(packet, self._index, now, capture)
        except Exception:  # a bad packet must not tear down the SDK's transport
            LOG.exception("bad QTM data packet")
            frame = None
        with self._lock:
            if frame is None:
                self._counts["decode_errors"] += 1
                return
            last = self._last_frame_number
            if last is not None and frame.frame_number > last + 1:
                self._counts["missed_frames"] += frame.frame_number - last - 1
            self._last_frame_number = frame.frame_number
            self._counts["frames"] += 1
            while True:
                try:
                    self._queue.put_nowait(frame)
                    break
                except queue.Full:
                    with contextlib.suppress(queue.Empty):
                        self._queue.get_nowait()
                        self._counts["dropped"] += 1
