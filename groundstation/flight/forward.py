"""MAVLink forwarding to a second ground station, as MAVProxy's ``--out`` does it.

``--forward uav1=udpout:127.0.0.1:14550`` relays every MAVLink message the ground station
accepts from uav1 (its bytes as received, so QGroundControl or Mission Planner sees the
vehicle's own sysid, status, parameters and messages) to that address. What the second
station sends back is parsed (pymavlink) and filtered before it may reach the vehicle: a
second station must not fight the ground station for the sticks. Reads pass (heartbeats,
parameter and mission reads, requests for messages or streams); everything else (RC
overrides, arming, mode changes, parameter writes, any other command) is refused and counted
by name, unless the operator allows that name (``--forward-allow PARAM_SET``). A malformed
datagram is counted and dropped.

Messages are named as `refusal` counts them: the message type (``RC_CHANNELS_OVERRIDE``,
``PARAM_SET``, ``SET_MODE``), or for COMMAND_LONG / COMMAND_INT the command
(``MAV_CMD_COMPONENT_ARM_DISARM``, ``MAV_CMD_DO_SET_MODE``); ``--forward-allow`` takes the
same names.
"""

from __future__ import annotations

import select
import socket
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = [
    "PASSING_COMMANDS",
    "PASSING_MESSAGES",
    "ForwardSpec",
    "Forwarder",
    "check_allow",
    "parse_forward",
    "refusal",
]

#: Messages from a second station that pass to the vehicle: they read, never command.
PASSING_MESSAGES = frozenset(
    {
        "HEARTBEAT",
        "PARAM_REQUEST_LIST",
        "PARAM_REQUEST_READ",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST",
        "MISSION_REQUEST_INT",
        "MISSION_ACK",  # ends a mission download (an upload starts with MISSION_COUNT: refused)
        "REQUEST_DATA_STREAM",  # start only: a stop (start_stop 0, rate 0) is refused
        "TIMESYNC",
    }
)
#: COMMAND_LONG / COMMAND_INT commands that pass: each asks the vehicle to send something.
PASSING_COMMANDS = frozenset(
    {
        mavlink2.MAV_CMD_REQUEST_MESSAGE,
        mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        mavlink2.MAV_CMD_REQUEST_PROTOCOL_VERSION,
        mavlink2.MAV_CMD_GET_HOME_POSITION,
    }
)
_COMMAND_NAMES = {k: v.name for k, v in mavlink2.enums["MAV_CMD"].items()}
_COMMAND_MESSAGES = ("COMMAND_LONG", "COMMAND_INT")
_SCHEMES = ("udpout", "udpin")


@dataclass(frozen=True)
class ForwardSpec:
    """One forward: `vehicle`'s telemetry to `scheme:host:port` (udpout: sent to that address;
    udpin: bound there, sent to the station that last spoke to it)."""

    vehicle: str
    scheme: str
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_forward(text: str) -> ForwardSpec:
    """``VEHICLE=udpout:HOST:PORT`` or ``VEHICLE=udpin:HOST:PORT``; ValueError saying why not."""
    vehicle, eq, url = text.partition("=")
    if not eq or not vehicle.strip():
        raise ValueError("expected VEHICLE=udpout:HOST:PORT (e.g. uav1=udpout:127.0.0.1:14550)")
    scheme, _, rest = url.partition(":")
    host, _, port_text = rest.rpartition(":")
    if scheme not in _SCHEMES:
        raise ValueError(f"scheme {scheme!r}: only {' and '.join(_SCHEMES)} are forwarded")
    if not host:
        raise ValueError(f"{url!r}: expected {scheme}:HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"port {port_text!r} is not a number") from None
    low = 1 if scheme == "udpout" else 0
    if not low <= port <= 65535:
        raise ValueError(f"port {port} outside {low}..65535")
    return ForwardSpec(vehicle.strip(), scheme, host, port)


def check_allow(name: str) -> str:
    """`name` if it is a MAVLink message or MAV_CMD name of the ardupilotmega dialect (the
    names `refusal` counts), else ValueError."""
    if name in _COMMAND_MESSAGES:
        return name  # every command
    if name.startswith("MAV_CMD_"):
        if name in _COMMAND_NAMES.values():
            return name
        raise ValueError(f"{name!r} is no MAV_CMD of the ardupilotmega dialect")
    if getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None) is None:
        raise ValueError(f"{name!r} is no MAVLink message (e.g. PARAM_SET, SET_MODE)")
    return name


def refusal(m: Any, allow: frozenset[str] = frozenset()) -> str | None:
    """None if message `m` from the second station may reach the vehicle, else the name it is
    refused and counted under (its type, or its MAV_CMD for COMMAND_LONG / COMMAND_INT)."""
    mtype: str = m.get_type()
    if mtype in _COMMAND_MESSAGES:
        if m.command in PASSING_COMMANDS or mtype in allow:
            return None
        name = _COMMAND_NAMES.get(m.command, f"MAV_CMD {m.command}")
        return None if name in allow else name
    if mtype in allow:
        return None
    if mtype == "REQUEST_DATA_STREAM":
        return None if m.start_stop and m.req_message_rate > 0 else mtype
    return None if mtype in PASSING_MESSAGES else mtype


class _Port:
    """One forward's non-blocking UDP socket and the station it talks to."""

    def __init__(self, spec: ForwardSpec) -> None:
        """OSError naming the forward (``--forward uav1=udpin:...: Address already in use``)
        when its host does not resolve or its port cannot be bound."""
        self.spec = spec
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            addr = (socket.gethostbyname(spec.host), spec.port)
            self.sock.setblocking(False)
            if spec.scheme == "udpin":
                self.sock.bind(addr)
                self.peer: tuple[str, int] | None = None  # the station that spoke last
                self.fixed = False
            else:
                self.sock.bind(("0.0.0.0", 0))  # the station answers to this port
                self.peer = addr
                self.fixed = True
        except OSError as exc:
            self.sock.close()
            reason = exc.strerror or str(exc)
            raise OSError(f"--forward {spec.vehicle}={spec.url}: {reason}") from None
        self.sendto = self.sock.sendto


class Forwarder:
    """One vehicle's forwards: `relay` sends the vehicle's messages out on every port,
    `drain` reads the stations' messages and hands those `refusal` passes to `to_vehicle`.

    allow: names let through anyway (see the module docstring). Every count is in `counters`.
    """

    def __init__(
        self,
        specs: Sequence[ForwardSpec],
        to_vehicle: Callable[[Any], None],
        allow: Iterable[str] = (),
    ) -> None:
        self.specs = tuple(specs)
        self.allow = frozenset(allow)
        self.to_vehicle = to_vehicle
        self.ports: list[_Port] = []
        try:
            for s in self.specs:
                self.ports.append(_Port(s))
        except OSError:
            self.close()
            raise
        self._targets = [(p.sendto, p) for p in self.ports]
        self._by_fd = {p.sock.fileno(): p for p in self.ports}
        self._poller = select.poll()
        for fd in self._by_fd:
            self._poller.register(fd, select.POLLIN)
        self._parser = _parser()
        self.sent = 0
        self.received = 0
        self.passed = 0
        self.refused: dict[str, int] = {}
        self.malformed = 0
        self.foreign = 0
        self.io_errors = 0

    def fds(self) -> list[int]:
        """The ports' file descriptors (readable when a station sent something)."""
        return list(self._by_fd)

    def relay(self, buf: bytes | bytearray) -> None:
        """One message from the vehicle, its bytes as received, to every station."""
        for sendto, port in self._targets:
            peer = port.peer
            if peer is None:
                continue  # udpin: no station has spoken yet
            try:
                sendto(buf, peer)
                self.sent += 1
            except OSError:
                self.io_errors += 1

    def poll(self) -> None:
        """`drain` what has arrived on any port (one poll(2) when nothing has)."""
        for fd, _ in self._poller.poll(0):
            self.drain(fd)

    def drain(self, fd: int, max_reads: int = 32) -> None:
        """Read the port of `fd` (non-blocking, at most `max_reads` datagrams) and filter."""
        port = self._by_fd[fd]
        for _ in range(max_reads):
            try:
                data, addr = port.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from a station not listening yet
                self.io_errors += 1
                return
            if port.fixed:
                if addr != port.peer:
                    self.foreign += 1
                    continue
            else:
                port.peer = addr  # udpin: answer the station that spoke last
            self._datagram(data)

    def _datagram(self, data: bytes) -> None:
        try:
            msgs = self._parser.parse_buffer(data) or []
            whole = bool(msgs) and self._parser.buf_len() == 0
        except Exception:  # pymavlink raises on some malformed input even when robust
            msgs, whole = [], False
        if not whole or any(m.get_type() == "BAD_DATA" for m in msgs):
            self.malformed += 1  # the whole datagram is dropped
            self._parser = _parser()  # no partial message carried into the next one
            return
        allow = self.allow
        for m in msgs:
            self.received += 1
            name = refusal(m, allow)
            if name is None:
                self.passed += 1
                self.to_vehicle(m)
            else:
                self.refused[name] = self.refused.get(name, 0) + 1

    def counters(self) -> dict[str, Any]:
        """Every count, as the log's ``/link/<vehicle>`` ``forward`` record holds them."""
        return {
            "endpoints": [s.url for s in self.specs],
            "sent": self.sent,
            "received": self.received,
            "passed": self.passed,
            "refused": dict(self.refused),
            "malformed": self.malformed,
            "foreign": self.foreign,
            "io_errors": self.io_errors,
        }

    def close(self) -> None:
        for p in self.ports:
            p.sock.close()


def _parser() -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return mav
