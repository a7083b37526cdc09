"""The firmware's JSON physics interface (ArduPilot libraries/SITL/SIM_JSON.cpp), one UDP
socket per firmware process.

Each physics step the firmware sends one datagram, little-endian::

    uint16 magic = 18458, uint16 frame_rate (Hz, SIM_RATE_HZ), uint32 frame_count,
    uint16 pwm[16]                                              (40 bytes, pwm in us)

and waits for one reply: a JSON object on one line, framed by newlines before and after,
no spaces inside arrays (the firmware's parser is minimal, ``JSON::parse_sensors``)::

    {"timestamp":T,"imu":{"gyro":[p,q,r],"accel_body":[ax,ay,az]},
     "position":[n,e,d],"velocity":[vn,ve,vd],"quaternion":[w,x,y,z]}

timestamp s of physics time; gyro rad/s and accel_body (specific force) m/s^2 in the body
frame FRD; position m and velocity m/s NED about home; the attitude body FRD -> NED.
A datagram that is not a servo frame is counted and dropped (`JsonPort.malformed`).
"""

from __future__ import annotations

import contextlib
import socket
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["MAGIC", "JsonPort", "ServoFrame", "parse_servo", "sensor_json"]

MAGIC = 18458
_SERVO = struct.Struct("<HHI16H")


@dataclass(frozen=True)
class ServoFrame:
    """One servo datagram: the firmware's physics rate (Hz), its frame counter and the 16
    servo outputs (us; 0 where an output is off)."""

    rate: int
    count: int
    pwm: tuple[int, ...]


def parse_servo(data: bytes) -> ServoFrame | None:
    """The servo frame in `data`, or None when it is not one (size or magic)."""
    if len(data) != _SERVO.size:
        return None
    magic, rate, count, *pwm = _SERVO.unpack(data)
    if magic != MAGIC or rate <= 0:
        return None
    return ServoFrame(rate, count, tuple(pwm))


Vector = Sequence[float] | np.ndarray

_REPLY = (
    '\n{"timestamp":%.9f,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
    '"position":[%.9g,%.9g,%.9g],"velocity":[%.9g,%.9g,%.9g],"quaternion":[%.9g,%.9g,%.9g,%.9g]}\n'
)


def sensor_json(
    t: float,
    gyro: Vector,
    accel: Vector,
    position: Vector,
    velocity: Vector,
    quaternion: Vector,
) -> bytes:
    """The reply to one servo frame (see the module docstring): time s; gyro rad/s and
    specific force m/s^2, body FRD; position m and velocity m/s, NED; quaternion (w, x, y,
    z) body FRD -> NED."""
    values = (t, *gyro, *accel, *position, *velocity, *quaternion)
    return (_REPLY % tuple(float(v) for v in values)).encode()


class JsonPort:
    """The world's end of one firmware's JSON interface: a UDP socket on `host` (port 0: a
    free one, `port`), whose peer is the address the servo frames come from."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = None
        self.frames = 0
        self.malformed = 0
        self.resent = 0  # frames the firmware sent again (its reply did not come in time)
        self.last_count: int | None = None

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self) -> ServoFrame | None:
        """The newest servo frame queued (non-blocking), None when none is; older frames in
        the queue are counted and dropped."""
        newest = None
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return newest
            except OSError:  # e.g. an ICMP port-unreachable of an earlier reply
                continue
            frame = parse_servo(data)
            if frame is None:
                self.malformed += 1
                continue
            self.peer = addr
            self.frames += 1
            if frame.count == self.last_count:
                self.resent += 1
            self.last_count = frame.count
            newest = frame

    def reply(self, data: bytes) -> None:
        """Send one sensor reply to the firmware (nothing before its first frame)."""
        if self.peer is None:
            return
        with contextlib.suppress(OSError):  # the firmware is gone: its process end tells
            self.sock.sendto(data, self.peer)

    def close(self) -> None:
        self.sock.close()
