"""An emulated Qualisys QTM real-time server (TCP, little-endian protocol 1.x).

Speaks what docs/protocols.md lists and the official `qtm_rt` SDK uses: the
"QTM RT Interface connected" greeting, ``version``, ``qtmversion``, ``byteorder``,
``getstate``, ``getparameters general|6d|all``, ``getcurrentframe``, ``streamframes
[allframes|frequency:n|frequencydivisor:n] [udp[:addr]:port] <components>`` and
``streamframes stop`` (no reply), ``takecontrol``/``releasecontrol``.  Components: 6D (5),
6DRes (11), 6DEuler (6), 6DEulerRes (12), and an empty 3DNoLabels (2).  Commands are
case-insensitive; the server never sends an unsolicited Command or XML packet.

Wire facts written here: positions float32 mm; the rotation matrix float32 column-major
(QTM's order, see mocap/qualisys.py); lost bodies all NaN; the data timestamp is the
capture time on the server's `clock` in microseconds, and the truth is sampled at exactly
that quantised time, so a client sharing the clock can compare against the truth.
Euler angles (6DEuler) use QTM's default convention, R = Rx(a1) Ry(a2) Rz(a3), degrees.
For protocol versions below 1.21 the 6D parameters use the older layout (``<Bodies>``
count, ``<RGBColor>``, bare ``<Point>``s) that the older C++ SDK reads.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
import struct
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mocap.geometry import matrix_to_quat, quat_to_matrix, skew

__all__ = [
    "NO_FAULTS",
    "MocapFaults",
    "MocapSampler",
    "QtmServer",
    "SampledServer",
    "Truth",
    "encode_data_packet",
]

LOG = logging.getLogger(__name__)

Truth = Callable[[float], Mapping[str, tuple[Sequence[float], Sequence[float]]]]
"""t (s) -> {body name: (position m (3,), quaternion x, y, z, w (4,))}; a body missing
from the mapping, or with a non-finite pose, is lost in that frame."""

PACKET = struct.Struct("<II")
DATA = struct.Struct("<qII")
COMPONENT = struct.Struct("<II")
SIX_D = struct.Struct("<Ihh")
BODY_6D = struct.Struct("<12f")
BODY_6D_RES = struct.Struct("<13f")
BODY_EULER = struct.Struct("<6f")
BODY_EULER_RES = struct.Struct("<7f")
T_ERROR, T_COMMAND, T_XML, T_DATA, T_EVENT = 0, 1, 2, 3, 6
COMPONENTS = {"6d": 5, "6dres": 11, "6deuler": 6, "6deulerres": 12, "3dnolabels": 2}
EVENT_CONNECTED = 1
MAX_WRITE_BUFFER = 1 << 20


@dataclass(frozen=True)
class MocapFaults:
    """Injected imperfections of an emulated mocap system.

    position_noise: m, standard deviation per axis.  rotation_noise: rad, standard
    deviation per axis of a small body-frame rotation.  latency: s from capture to send.
    latency_jitter: s, each frame's extra latency is uniform in [0, latency_jitter] (order
    is kept).  frame_drop: probability a frame is not sent (its number is skipped).
    body_loss: probability per body per frame that an occlusion starts, lasting
    body_loss_duration s (the body is NaN / lost meanwhile).
    """

    position_noise: float = 0.0
    rotation_noise: float = 0.0
    latency: float = 0.0
    latency_jitter: float = 0.0
    frame_drop: float = 0.0
    body_loss: float = 0.0
    body_loss_duration: float = 0.1


NO_FAULTS = MocapFaults()
"""A perfect mocap system: no noise, latency, drops or loss."""


def _small_rotation(w: np.ndarray) -> np.ndarray:
    """Rodrigues: exp(S(w))."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3) + skew(w)
    k = skew(w / th)
    return np.eye(3) + math.sin(th) * k + (1.0 - math.cos(th)) * (k @ k)


class MocapSampler:
    """Samples a truth provider with faults: one call per mocap frame.

    `sample(t)` returns None for a dropped frame, else per body of `bodies` either None
    (lost) or (position m, quaternion x, y, z, w, rotation matrix) with noise applied.
    """

    def __init__(
        self,
        bodies: Sequence[str],
        truth: Truth,
        faults: MocapFaults,
        rng: np.random.Generator,
    ) -> None:
        self.bodies = tuple(bodies)
        self.truth = truth
        self.faults = faults
        self._rng = rng
        self._lost_until = dict.fromkeys(self.bodies, -math.inf)

    def latency(self) -> float:
        """This frame's capture-to-send delay (s)."""
        f = self.faults
        jitter = self._rng.uniform(0.0, f.latency_jitter) if f.latency_jitter > 0 else 0.0
        return f.latency + jitter

    def sample(
        self, t: float
    ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray] | None, ...] | None:
        """The faulty poses at capture time `t` (s), or None if the frame is dropped."""
        f = self.faults
        rng = self._rng
        if f.frame_drop > 0 and rng.random() < f.frame_drop:
            return None
        poses = self.truth(t)
        out: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = []
        for name in self.bodies:
            if f.body_loss > 0 and rng.random() < f.body_loss:
                self._lost_until[name] = t + f.body_loss_duration
            pose = poses.get(name)
            if pose is None or t < self._lost_until[name]:
                out.append(None)
                continue
            p = np.asarray(pose[0], dtype=float)
            q = np.asarray(pose[1], dtype=float)
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
                out.append(None)
                continue
            q = q / np.linalg.norm(q)
            r = quat_to_matrix(q)
            if f.position_noise > 0:
                p = p + rng.normal(0.0, f.position_noise, 3)
            if f.rotation_noise > 0:
                r = r @ _small_rotation(rng.normal(0.0, f.rotation_noise, 3))
                q = matrix_to_quat(r)
            out.append((p, q, r))
        return tuple(out)


def _euler_deg(r: np.ndarray) -> tuple[float, float, float]:
    """(a1, a2, a3) deg with R = Rx(a1) Ry(a2) Rz(a3)."""
    a2 = math.asin(max(-1.0, min(1.0, r[0, 2])))
    a1 = math.atan2(-r[1, 2], r[2, 2])
    a3 = math.atan2(-r[0, 1], r[0, 0])
    return math.degrees(a1), math.degrees(a2), math.degrees(a3)


def encode_data_packet(
    timestamp_us: int,
    frame_number: int,
    poses: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray] | None],
    components: Sequence[str] = ("6d",),
) -> bytes:
    """A whole Data packet (header included) with the requested 6D components."""
    nan = float("nan")
    parts = []
    for comp in components:
        ctype = COMPONENTS[comp]
        if ctype == 2:  # unlabelled markers: the emulator has none (libmotioncapture asks)
            body = SIX_D.pack(0, 0, 0)
            parts.append(COMPONENT.pack(COMPONENT.size + len(body), ctype) + body)
            continue
        bodies = []
        for pose in poses:
            if pose is None:
                pos_mm, mat, euler = (nan,) * 3, (nan,) * 9, (nan,) * 3
            else:
                pos_mm = tuple(pose[0] * 1000.0)
                mat = tuple(pose[2].T.reshape(9))  # column-major
                euler = _euler_deg(pose[2]) if ctype in (6, 12) else (nan, nan, nan)
            if ctype == 5:
                bodies.append(BODY_6D.pack(*pos_mm, *mat))
            elif ctype == 11:
                bodies.append(BODY_6D_RES.pack(*pos_mm, *mat, 0.0 if pose else nan))
            elif ctype == 6:
                bodies.append(BODY_EULER.pack(*pos_mm, *euler))
            else:
                bodies.append(BODY_EULER_RES.pack(*pos_mm, *euler, 0.0 if pose else nan))
        body = SIX_D.pack(len(poses), 0, 0) + b"".join(bodies)
        parts.append(COMPONENT.pack(COMPONENT.size + len(body), ctype) + body)
    payload = DATA.pack(timestamp_us, frame_number, len(parts)) + b"".join(parts)
    return PACKET.pack(PACKET.size + len(payload), T_DATA) + payload


def _packet(ptype: int, text: str) -> bytes:
    raw = text.encode("utf-8") + b"\0"
    return PACKET.pack(PACKET.size + len(raw), ptype) + raw


class SampledServer:
    """A mocap emulator that serves a `MocapSampler`'s frames: its injected faults, settable
    while it runs (`faults`)."""

    _sampler: MocapSampler

    @property
    def faults(self) -> MocapFaults:
        """The injected faults in force."""
        return self._sampler.faults

    @faults.setter
    def faults(self, value: MocapFaults) -> None:
        self._sampler.faults = value


@dataclass(eq=False)
class _Client:
    writer: asyncio.StreamWriter
    version: str = "1.25"
    components: tuple[str, ...] | None = None  # streaming when set
    divisor: int = 1
    udp_target: tuple[str, int] | None = None
    dropped: int = 0


class QtmServer(SampledServer):
    """The emulated QTM: a TCP server in a background thread streaming `truth` as 6D.

    Parameters
    ----------
    bodies: the 6D body names, in stream order (what ``getparameters 6d`` lists).
    truth: t -> poses, see `Truth`; called from the server thread, once per frame, at the
        frame's capture time on `clock`; must be thread-safe.
    host, port: where to listen; port 0 picks a free port (read `port` after start()).
    rate_hz: the capture rate (frames numbered from 1, a dropped frame skips its number).
    faults: injected noise, latency, frame drops and body loss (see `MocapFaults`); may be
        replaced while running through the `faults` attribute.
    rng: random generator of the faults (default: seeded 0, reproducible).
    clock: s, paces the frames and stamps them (QTM's timestamp = clock in us).
    """

    def __init__(
        self,
        bodies: Sequence[str],
        truth: Truth,
        host: str = "127.0.0.1",
        port: int = 22223,
        rate_hz: float = 100.0,
        faults: MocapFaults = NO_FAULTS,
        rng: np.random.Generator | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.host = host
        self.port = port
        self.rate_hz = rate_hz
        self._sampler = MocapSampler(
            bodies, truth, faults, rng if rng is not None else np.random.default_rng(0)
        )
        self._clock = clock
        self._clients: set[_Client] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: asyncio.base_events.Server | None = None
        self._ticker: asyncio.Task[None] | None = None
        self._udp: socket.socket | None = None
        self.frame_number = 0
        self.frames_sent = 0

    @property
    def bodies(self) -> tuple[str, ...]:
        """The 6D body names."""
        return self._sampler.bodies

    @property
    def client_count(self) -> int:
        """Connected clients."""
        return len(self._clients)

    # --- lifecycle -----------------------------------------------------------------------
    def start(self) -> QtmServer:
        """Bind and start serving in a thread; raises OSError if the port is taken."""
        ready = threading.Event()
        error: list[BaseException] = []

        def main() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._open())
            except BaseException as e:
                error.append(e)
                ready.set()
                loop.close()
                return
            ready.set()
            loop.run_forever()
            loop.run_until_complete(self._close())
            loop.close()

        self._thread = threading.Thread(target=main, name="qtm-server", daemon=True)
        self._thread.start()
        ready.wait()
        if error:
            self._thread.join()
            raise error[0]
        return self

    def stop(self) -> None:
        """Close every connection and the listening socket; join the thread."""
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join()
        self._thread = None

    def drop_clients(self) -> None:
        """Close every client connection (as a crashed QTM would) but keep listening."""
        if self._loop is None:
            return
        asyncio.run_coroutine_threadsafe(self._drop_all(), self._loop).result(timeout=5.0)

    def __enter__(self) -> QtmServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    async def _open(self) -> None:
        self._server = await asyncio.start_server(self._serve, self.host, self.port)
        self.port = self._server.sockets[0].getsockname()[1]
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.setblocking(False)
        self._ticker = asyncio.get_running_loop().create_task(self._tick())

    async def _close(self) -> None:
        if self._ticker is not None:
            self._ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._ticker
        if self._server is not None:
            self._server.close()
        await self._drop_all()
        if self._server is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 1.0)
        if self._udp is not None:
            self._udp.close()

    async def _drop_all(self) -> None:
        for c in list(self._clients):
            c.writer.close()
        self._clients.clear()

    # --- frames --------------------------------------------------------------------------
    async def _tick(self) -> None:
        loop = asyncio.get_running_loop()
        dt = 1.0 / self.rate_hz
        t0 = self._clock()
        k = 0
        last_send = -math.inf
        while True:
            k += 1
            t_k = t0 + k * dt
            delay = t_k - self._clock()
            if delay > 0:
                await asyncio.sleep(delay)
            elif delay < -0.5:  # stalled (debugger, suspended): restart the schedule
                t0, k = self._clock(), 0
                continue
            self.frame_number += 1
            ts_us = round(t_k * 1e6)
            try:
                poses = self._sampler.sample(ts_us * 1e-6)
            except Exception:  # a broken truth provider must not kill the server
                LOG.exception("truth provider failed")
                continue
            if poses is None or not self._clients:
                continue
            send_at = max(ts_us * 1e-6 + self._sampler.latency(), last_send)
            last_send = send_at
            frame = (ts_us, self.frame_number, poses)
            wait = send_at - self._clock()
            if wait > 0:
                loop.call_later(wait, self._broadcast, frame)
            else:
                self._broadcast(frame)

    def _broadcast(self, frame: tuple[int, int, tuple]) -> None:
        ts_us, number, poses = frame
        cache: dict[tuple[str, ...], bytes] = {}
        for c in list(self._clients):
            if c.components is None or number % c.divisor:
                continue
            data = cache.get(c.components)
            if data is None:
                data = cache[c.components] = encode_data_packet(ts_us, number, poses, c.components)
            self._send(c, data)

    def _send(self, c: _Client, data: bytes) -> None:
        if c.udp_target is not None and self._udp is not None:
            with contextlib.suppress(OSError):
                self._udp.sendto(data, c.udp_target)
            return
        if c.writer.transport.get_write_buffer_size() > MAX_WRITE_BUFFER:
            c.dropped += 1
            return
        c.writer.write(data)
        self.frames_sent += 1

    # --- commands ------------------------------------------------------------------------
    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        c = _Client(writer)
        LOG.debug("client %s", writer.get_extra_info("peername"))
        self._clients.add(c)
        writer.write(_packet(T_COMMAND, "QTM RT Interface connected"))
        try:
            while True:
                size, ptype = PACKET.unpack(await reader.readexactly(PACKET.size))
                if not PACKET.size <= size <= 1 << 16:
                    break  # not the QTM protocol: hang up
                body = await reader.readexactly(size - PACKET.size)
                if ptype == T_COMMAND:
                    self._command(c, body.rstrip(b"\0").decode("utf-8", "replace").strip())
                else:
                    writer.write(_packet(T_ERROR, "Only commands are supported"))
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            self._clients.discard(c)
            writer.close()

    def _command(self, c: _Client, text: str) -> None:
        LOG.debug("command %r", text)
        words = text.split()
        cmd = words[0].lower() if words else ""
        args = [w.lower() for w in words[1:]]
        w = c.writer.write
        if cmd == "version" and len(args) == 1:
            c.version = args[0]
            w(_packet(T_COMMAND, f"Version set to {args[0]}"))
        elif cmd == "version":
            w(_packet(T_COMMAND, f"Version is {c.version}"))
        elif cmd == "qtmversion":
            w(_packet(T_COMMAND, "QTM Version is 2.17 (build 0) [sitl emulator]"))
        elif cmd == "byteorder":
            w(_packet(T_COMMAND, "Byte order is little endian"))
        elif cmd == "getstate":
            w(PACKET.pack(PACKET.size + 1, T_EVENT) + bytes([EVENT_CONNECTED]))
        elif cmd == "takecontrol":
            w(_packet(T_COMMAND, "You are now master"))
        elif cmd == "releasecontrol":
            w(_packet(T_COMMAND, "You are now a regular client"))
        elif cmd == "getparameters":
            w(_packet(T_XML, self._parameters_xml(args or ["all"], c.version)))
        elif cmd == "getcurrentframe":
            comps = self._components(c, args)
            if comps is not None:
                t = self._clock()
                ts_us = round(t * 1e6)
                poses = self._sampler.sample(ts_us * 1e-6) or (None,) * len(self.bodies)
                w(encode_data_packet(ts_us, self.frame_number, poses, comps))
        elif cmd == "streamframes":
            self._stream(c, args)
        else:
            w(_packet(T_ERROR, "Parse error"))

    def _components(self, c: _Client, names: Sequence[str]) -> tuple[str, ...] | None:
        bad = [n for n in names if n not in COMPONENTS]
        if bad or not names:
            c.writer.write(_packet(T_ERROR, f"Unsupported component(s): {' '.join(bad)}"))
            return None
        return tuple(names)

    def _stream(self, c: _Client, args: list[str]) -> None:
        if args == ["stop"]:
            c.components = None  # QTM does not answer
            return
        divisor = 1
        udp = None
        rest = []
        for a in args:
            if a == "allframes":
                divisor = 1
            elif a.startswith("frequencydivisor:"):
                divisor = max(1, int(a.split(":")[1]))
            elif a.startswith("frequency:"):
                divisor = max(1, round(self.rate_hz / max(float(a.split(":")[1]), 1e-9)))
            elif a.startswith("udp:"):
                parts = a.split(":")
                peer = c.writer.get_extra_info("peername")[0]
                udp = (parts[1], int(parts[2])) if len(parts) == 3 else (peer, int(parts[1]))
            else:
                rest.append(a)
        comps = self._components(c, rest)
        if comps is not None:
            c.components, c.divisor, c.udp_target = comps, divisor, udp

    def _parameters_xml(self, sections: Sequence[str], version: str) -> str:
        out = []
        if "all" in sections or "general" in sections:
            out.append(
                f"<General><Frequency>{self.rate_hz:g}</Frequency>"
                "<Capture_Time>1000</Capture_Time><Start_On_External_Trigger>False"
                "</Start_On_External_Trigger></General>"
            )
        if "all" in sections or "6d" in sections:
            try:
                old = tuple(int(x) for x in version.split(".")[:2]) < (1, 21)
            except ValueError:
                old = False
            bodies = []
            points = "".join(
                f"<Point><X>{x:g}</X><Y>{y:g}</Y><Z>{z:g}</Z></Point>"
                for x, y, z in ((50, 0, 0), (-50, 0, 0), (0, 50, 0), (0, 0, 30))
            )
            for name in self.bodies:
                if old:
                    bodies.append(
                        f"<Body><Name>{name}</Name><RGBColor>255</RGBColor>{points}</Body>"
                    )
                else:
                    bodies.append(
                        f'<Body><Name>{name}</Name><Enabled>true</Enabled><Color R="255" G="0" '
                        f'B="0"/><MaximumResidual>10</MaximumResidual><MinimumMarkersInBody>3'
                        f"</MinimumMarkersInBody><Points>{points}</Points></Body>"
                    )
            count = f"<Bodies>{len(self.bodies)}</Bodies>" if old else ""
            euler = (
                "<Euler><First>X</First><Second>Y</Second><Third>Z</Third>"
                "<Define_As_Rotations>Local</Define_As_Rotations></Euler>"
            )
            out.append(f"<The_6D>{count}{''.join(bodies)}{euler}</The_6D>")
        tag = f"QTM_Parameters_Ver_{version}"
        return f"<{tag}>{''.join(out)}</{tag}>"
