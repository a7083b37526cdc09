"""The project's "VRPN-style" UDP pose stream: one datagram per mocap frame.

Any bridge (a ROS node, a VRPN or Vicon/OptiTrack client) can feed the ground station with
`send_pose_frame`; the format is specified in docs/mocap.md and here:

Little-endian. Header, 24 bytes (`HEADER`, ``<4sBBHQd``)::

    magic        4 bytes  b"GSPF"
    version      uint8    1
    flags        uint8    0 (reserved; receivers ignore it)
    body_count   uint16   0 .. MAX_BODIES
    frame_number uint64   strictly increasing per sender
    capture_time float64  s, sender's clock, when the cameras exposed

then `body_count` bodies, 84 bytes each (`BODY`, ``<16sB3xd3d4d``)::

    name         16 bytes UTF-8, NUL-padded, 1..16 bytes, unique in the datagram
    valid        uint8    1 tracked, 0 lost (position/quaternion then ignored, NaN allowed)
    (pad)        3 bytes  zero
    capture_time float64  s, sender's clock, of this body's pose
    position     3 float64, m, world frame z up
    orientation  4 float64, quaternion x, y, z, w, body to world, unit norm (+-1e-3)

A datagram is exactly 24 + 84 * body_count bytes, at most `MAX_DATAGRAM` = 1200 bytes
(`MAX_BODIES` = 14), so it is never fragmented on a 1280-byte-MTU path.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from mocap.frames import BodyPose, PoseFrame

__all__ = [
    "BODY",
    "DEFAULT_BODY_NAMES",
    "DROP_REASONS",
    "HEADER",
    "MAGIC",
    "MAX_BODIES",
    "MAX_DATAGRAM",
    "NAME_BYTES",
    "VERSION",
    "CaptureClockMap",
    "DatagramError",
    "DecodedBody",
    "DecodedFrame",
    "UdpPoseSource",
    "UdpStats",
    "decode_frame",
    "encode_frame",
    "send_pose_frame",
]

MAGIC = b"GSPF"
VERSION = 1
HEADER = struct.Struct("<4sBBHQd")
BODY = struct.Struct("<16sB3xd3d4d")
MAX_DATAGRAM = 1200
MAX_BODIES = (MAX_DATAGRAM - HEADER.size) // BODY.size
NAME_BYTES = 16
QUAT_NORM_TOL = 1e-3
DROP_REASONS = (
    "source",
    "oversized",
    "truncated",
    "malformed",
    "nan",
    "unknown_body",
    "duplicate",
    "out_of_order",
    "frame_jump",
    "time_jump",
    "implausible",
)
MAX_TIME = 1e10  # s: |capture time| beyond this (317 years) is no clock's reading
DEFAULT_BODY_NAMES: Mapping[str, str] = MappingProxyType(
    {"bar": "bar", "uav1": "uav1", "uav2": "uav2"}
)


class DatagramError(ValueError):
    """A datagram that is not a pose frame; `reason` is one of `DROP_REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class DecodedBody:
    """One body of a datagram, in the sender's names and clock."""

    name: str
    valid: bool
    capture_time: float
    position: np.ndarray
    orientation: np.ndarray


@dataclass(frozen=True)
class DecodedFrame:
    """One datagram: frame number, capture time (s, sender's clock) and bodies."""

    frame_number: int
    capture_time: float
    bodies: tuple[DecodedBody, ...]


@dataclass(frozen=True)
class UdpStats:
    """Counters of a `UdpPoseSource`: datagrams read, frames accepted, drops by reason, and
    accepted frames `poll()` passed over for a newer one of the same drain (`skipped`).
    received == accepted + dropped_total, always."""

    received: int
    accepted: int
    dropped: dict[str, int]
    skipped: int = 0

    @property
    def dropped_total(self) -> int:
        """Sum of every drop reason."""
        return sum(self.dropped.values())


class CaptureClockMap:
    """Maps a mocap system's timestamps (s, its clock) onto the loop clock.

    With `offset` given, capture = mocap_time + offset (clocks synchronised, or the emulator
    sharing the loop's clock: offset 0).  Otherwise the offset is estimated as the smallest
    receive_time - mocap_time seen since the last reset, so the fastest frame is taken to
    have had `nominal_latency` (s) of transport; a timestamp going backwards (a new
    measurement, a restarted sender) resets the estimate.
    """

    def __init__(self, offset: float | None = None, nominal_latency: float = 0.0) -> None:
        self._fixed = offset
        self._latency = nominal_latency
        self._estimate: float | None = None
        self._last: float | None = None

    def reset(self) -> None:
        """Forget the estimated offset (after a reconnection)."""
        self._estimate = None
        self._last = None

    def peek(self, mocap_time: float, receive_time: float) -> float:
        """What `__call__` would return, without updating the estimate."""
        if self._fixed is not None:
            return mocap_time + self._fixed
        estimate = self._estimate
        if self._last is not None and mocap_time < self._last:
            estimate = None
        d = receive_time - mocap_time
        if estimate is None or d < estimate:
            estimate = d
        return mocap_time + estimate - self._latency

    def __call__(self, mocap_time: float, receive_time: float) -> float:
        """The loop-clock capture time of a frame stamped `mocap_time`."""
        if self._fixed is not None:
            return mocap_time + self._fixed
        if self._last is not None and mocap_time < self._last:
            self._estimate = None
        self._last = mocap_time
        d = receive_time - mocap_time
        if self._estimate is None or d < self._estimate:
            self._estimate = d
        return mocap_time + self._estimate - self._latency


def _pack_name(name: str) -> bytes:
    raw = name.encode("utf-8")
    if not 0 < len(raw) <= NAME_BYTES or b"\0" in raw:
        raise ValueError(f"body name must be 1..{NAME_BYTES} UTF-8 bytes without NUL: {name!r}")
    return raw


def encode_frame(
    frame_number: int,
    capture_time: float,
    bodies: Sequence[BodyPose],
    body_capture_times: Sequence[float] | None = None,
) -> bytes:
    """One datagram of the format above.

    bodies: poses named as the receiver expects them (its `body_names` values).
    body_capture_times: s, sender's clock, per body; default `capture_time` for each.
    Raises ValueError for too many bodies, a bad name or a non-finite tracked pose.
    """
    if len(bodies) > MAX_BODIES:
        raise ValueError(f"at most {MAX_BODIES} bodies per datagram, got {len(bodies)}")
    times = [capture_time] * len(bodies) if body_capture_times is None else body_capture_times
    parts = [HEADER.pack(MAGIC, VERSION, 0, len(bodies), frame_number, capture_time)]
    for body, t in zip(bodies, times, strict=True):
        p = np.asarray(body.position, dtype=float)
        q = np.asarray(body.orientation, dtype=float)
        if body.valid and not all(map(math.isfinite, (*p, *q))):
            raise ValueError(f"tracked body {body.name!r} has a non-finite pose")
        parts.append(BODY.pack(_pack_name(body.name), int(body.valid), t, *p, *q))
    return b"".join(parts)


def send_pose_frame(
    sock: socket.socket,
    addr: tuple[str, int],
    frame_number: int,
    capture_time: float,
    bodies: Sequence[BodyPose],
    body_capture_times: Sequence[float] | None = None,
) -> int:
    """Encode a frame (see `encode_frame`) and send it to `addr`; returns the bytes sent."""
    return sock.sendto(encode_frame(frame_number, capture_time, bodies, body_capture_times), addr)


def decode_frame(data: bytes) -> DecodedFrame:
    """Parse one datagram; raises `DatagramError` with the drop reason.

    Checks, in order: size (oversized, truncated), header and layout (malformed), finite
    times and tracked poses (nan); a tracked quaternion is renormalised.
    """
    n = len(data)
    if n > MAX_DATAGRAM:
        raise DatagramError("oversized", f"{n} bytes")
    if n < HEADER.size:
        raise DatagramError("truncated", f"{n} bytes, header is {HEADER.size}")
    magic, version, _flags, count, frame_number, capture_time = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise DatagramError("malformed", "bad magic")
    if version != VERSION:
        raise DatagramError("malformed", f"version {version}")
    if count > MAX_BODIES:
        raise DatagramError("malformed", f"{count} bodies")
    expected = HEADER.size + count * BODY.size
    if n < expected:
        raise DatagramError("truncated", f"{n} bytes, {count} bodies need {expected}")
    if n > expected:
        raise DatagramError("malformed", f"{n - expected} trailing bytes")
    if not math.isfinite(capture_time):
        raise DatagramError("nan", "capture time")
    if abs(capture_time) > MAX_TIME:
        raise DatagramError("time_jump", f"capture time {capture_time:g} s")
    bodies = []
    names = set()
    for i in range(count):
        raw, valid, t, *vals = BODY.unpack_from(data, HEADER.size + i * BODY.size)
        stripped = raw.rstrip(b"\0")
        if not stripped or b"\0" in stripped or valid > 1:
            raise DatagramError("malformed", f"body {i} name or flag")
        try:
            name = stripped.decode("utf-8")
        except UnicodeDecodeError as e:
            raise DatagramError("malformed", f"body {i} name") from e
        if name in names:
            raise DatagramError("malformed", f"body {name!r} twice")
        names.add(name)
        if valid:
            x, y, z, qx, qy, qz, qw = vals
            # a finite sum means every term is finite (a NaN or an inf makes it NaN or inf);
            # an overflowing sum of finite terms is checked term by term
            if not math.isfinite(t + x + y + z + qx + qy + qz + qw) and not all(
                map(math.isfinite, (t, *vals))
            ):
                raise DatagramError("nan", f"body {name!r}")
            norm = math.hypot(qx, qy, qz, qw)
            if abs(norm - 1.0) > QUAT_NORM_TOL:
                raise DatagramError("malformed", f"body {name!r} quaternion norm {norm}")
            p = np.array((x, y, z))
            q = np.array((qx / norm, qy / norm, qz / norm, qw / norm))
        else:
            p = np.full(3, np.nan)
            q = np.full(4, np.nan)
        bodies.append(DecodedBody(name, bool(valid), t, p, q))
    return DecodedFrame(frame_number, capture_time, tuple(bodies))


class UdpPoseSource:
    """Receives the UDP pose stream on a non-blocking socket.

    Parameters
    ----------
    bind: (address, port) to listen on; port 0 picks one (see `address`).
    allowed_sources: sender IP addresses accepted; datagrams from others are dropped.
    body_names: config name -> name in the stream; frames carry the config names, in this
        order.  A configured body missing from a datagram is reported lost.
    clock: the loop clock (s), stamps `receive_time`.
    clock_offset, nominal_latency: see `CaptureClockMap`.
    sequence_timeout: s without an accepted frame after which a lower frame number is
        taken as a restarted sender instead of out of order.
    max_frame_rate: Hz, the fastest a sender counts frames: a frame number more than
        ``max_frame_rate * (time since the last accepted frame) + 10`` ahead is a
        "frame_jump".  max_time_jump: s, how far the sender's capture clock may run ahead
        of ours between two accepted frames ("time_jump"; going backwards is one too).
    rcvbuf: socket receive buffer (bytes).
    gate: a plausibility check (`mocap.plausibility.PlausibilityGate.check`) applied before
        a frame counts as the stream's: a frame it drops, or whose every tracked body it
        marks lost, is dropped as "implausible" and does not advance the frame number, so a
        forged frame cannot displace the genuine one of the same number.

    Every bad datagram is counted in `stats.dropped` under one of `DROP_REASONS` and
    dropped; nothing a sender does raises out of `receive`, `poll` or `frames`.
    """

    def __init__(
        self,
        bind: tuple[str, int] = ("127.0.0.1", 0),
        allowed_sources: Sequence[str] = ("127.0.0.1",),
        body_names: Mapping[str, str] = DEFAULT_BODY_NAMES,
        clock: Callable[[], float] = time.monotonic,
        clock_offset: float | None = None,
        nominal_latency: float = 0.0,
        sequence_timeout: float = 1.0,
        rcvbuf: int = 1 << 20,
        max_frame_rate: float = 2000.0,
        max_time_jump: float = 0.1,
        gate: Callable[[PoseFrame], PoseFrame | None] | None = None,
    ) -> None:
        self._allowed = frozenset(allowed_sources)
        self._names = dict(body_names)
        self._stream_to_config = {v: k for k, v in self._names.items()}
        self._clock = clock
        self._map = CaptureClockMap(clock_offset, nominal_latency)
        self._sequence_timeout = sequence_timeout
        self._max_frame_rate = max_frame_rate
        self._max_time_jump = max_time_jump
        self._gate = gate
        self._last_capture = -math.inf
        self._last_frame: int | None = None
        self._last_accept_time = -math.inf
        self._received = 0
        self._accepted = 0
        self._skipped = 0
        self._dropped = dict.fromkeys(DROP_REASONS, 0)
        self._closed = False
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self._sock.bind(bind)
        self._sock.setblocking(False)

    @property
    def address(self) -> tuple[str, int]:
        """The bound (address, port)."""
        return self._sock.getsockname()

    @property
    def stats(self) -> UdpStats:
        """A snapshot of the counters."""
        return UdpStats(self._received, self._accepted, dict(self._dropped), self._skipped)

    def _drop(self, reason: str) -> None:
        self._dropped[reason] += 1

    def _accept(self, data: bytes, addr: tuple[str, int], now: float) -> PoseFrame | None:
        if addr[0] not in self._allowed:
            self._drop("source")
            return None
        try:
            frame = decode_frame(data)
        except DatagramError as e:
            self._drop(e.reason)
            return None
        by_name = {}
        for b in frame.bodies:
            if b.name not in self._stream_to_config:
                self._drop("unknown_body")
                return None
            by_name[b.name] = b
        restarted = now - self._last_accept_time > self._sequence_timeout
        if self._last_frame is not None and not restarted:
            if frame.frame_number == self._last_frame:
                self._drop("duplicate")
                return None
            if frame.frame_number < self._last_frame:
                self._drop("out_of_order")
                return None
            elapsed = now - self._last_accept_time
            if frame.frame_number - self._last_frame > self._max_frame_rate * elapsed + 10:
                self._drop("frame_jump")
                return None
            ahead = frame.capture_time - self._last_capture
            if not 0.0 < ahead <= elapsed + self._max_time_jump:
                self._drop("time_jump")
                return None
        last = self._last_frame
        if restarted and last is not None and frame.frame_number <= last:
            self._map.reset()
        poses = []
        tracked = 0
        for config_name, stream_name in self._names.items():
            got = by_name.get(stream_name)
            if got is None or not got.valid:
                poses.append(BodyPose(config_name, np.full(3, np.nan), np.full(4, np.nan), False))
            else:
                tracked += 1
                poses.append(BodyPose(config_name, got.position, got.orientation, True))
        pose_frame = PoseFrame(
            frame.frame_number, self._map.peek(frame.capture_time, now), now, tuple(poses)
        )
        if self._gate is not None:
            gated = self._gate(pose_frame)
            if gated is None or (tracked and not any(b.valid for b in gated.bodies)):
                self._drop("implausible")
                return None
            pose_frame = gated
        self._map(frame.capture_time, now)
        self._last_frame = frame.frame_number
        self._last_capture = frame.capture_time
        self._last_accept_time = now
        self._accepted += 1
        return pose_frame

    def receive(self, max_datagrams: int = 10_000) -> list[PoseFrame]:
        """Read every queued datagram (at most `max_datagrams`) without blocking; return
        the accepted frames in arrival order."""
        out = []
        for _ in range(max_datagrams):
            try:
                data, addr = self._sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable surfaced on Linux, or closed
                break
            self._received += 1
            frame = self._accept(data, addr, self._clock())
            if frame is not None:
                out.append(frame)
        return out

    def poll(self, timeout: float = 0.0) -> PoseFrame | None:
        """Wait up to `timeout` s for data, drain the socket, return the newest accepted
        frame (older ones of the same drain are skipped) or None."""
        if self._closed:
            return None
        if timeout > 0.0:
            select.select([self._sock], [], [], timeout)
        frames = self.receive()
        if not frames:
            return None
        self._skipped += len(frames) - 1
        return frames[-1]

    def frames(self, idle_timeout: float = 0.1) -> Iterator[PoseFrame]:
        """Yield every accepted frame as it arrives, until `close()`."""
        while not self._closed:
            try:
                select.select([self._sock], [], [], idle_timeout)
            except (OSError, ValueError):  # closed under us
                return
            yield from self.receive()

    def close(self) -> None:
        """Close the socket; `frames()` then ends."""
        self._closed = True
        self._sock.close()
