"""pymavlink vehicle links: one `MavlinkVehicleLink` per vehicle, owned by the control loop.

pymavlink's ``mavutil.mavlink_connection`` opens the transport (``udpout:``, ``udpin:``,
serial device with baud); everything above it is ours, because the library's defaults do
not suit a control loop (see docs/mavlink.md): the dialect is fixed here once (ardupilotmega,
MAVLink 2) on a parser this link owns, instead of pymavlink's environment-driven globals;
messages are drained with non-blocking reads in a bounded loop (never ``recv_match``, which
blocks and drops other types), stamped with our clock, and the link health is computed from
our clock and the sequence numbers. The RC override sent every tick is packed by
`sitl.protocol.frames.MessageFrames` (pymavlink's bytes from pymavlink's definitions, on this
link's sequence numbers and signing state, tests/sitl/protocol/test_frames.py); every other
message is pymavlink's own.

RC overrides follow ArduPilot's semantics (GCS_Common.cpp handle_rc_channels_override):
channels 1-8: 65535 = leave alone, 0 = release to the receiver; channels 9-18: 0 or 65535 =
ignore, 65534 = release. `send_rc` refuses the release values, so channels are released only
by `release_rc`, on purpose.
"""

from __future__ import annotations

import functools
import math
import select
import socket
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from groundstation.flight.forward import Forwarder
from groundstation.flight.link_health import LinkError, LinkHealth
from sitl.protocol.frames import MessageFrames
from sitl.protocol.signing import SignedMAVLink
from sitl.protocol.signing import read_signing_key as signing_key

__all__ = [
    "ARDUCOPTER_MODES",
    "STREAM_RATES_HZ",
    "LinkError",
    "LinkHealth",
    "MavlinkVehicleLink",
    "read_signing_key",
]

RC_CHANNEL_COUNT = 18
_UINT16_MAX = 65535
_RELEASE_AUX = 65534
# What pads n given channels to all 18 (missing 1-8: 65535 = leave alone, missing 9-18: 0 =
# ignore), by n.
_RC_PAD = tuple(
    (_UINT16_MAX,) * max(8 - n, 0) + (0,) * (RC_CHANNEL_COUNT - max(n, 8))
    for n in range(RC_CHANNEL_COUNT + 1)
)
_GCS_COMPONENT = mavlink2.MAV_COMP_ID_MISSIONPLANNER
_DISARM_FORCE = 21196
_PREARM = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
# ArduCopter custom_mode numbers (pymavlink's table), name -> number.
ARDUCOPTER_MODES = {name: num for num, name in mavutil.mode_mapping_acm.items()}
# What the ground station asks each vehicle to stream, Hz (see docs/mavlink.md, budget).
# HEARTBEAT at 4 Hz: its mode and armed flag are how the supervisor sees a vehicle leave the
# plan (GCS_MAVLINK::set_ap_message_interval sets the heartbeat's interval like a stream's).
STREAM_RATES_HZ = {
    "HEARTBEAT": 4.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 5.0,
    "RC_CHANNELS": 2.0,
}
_RESULT_NAMES = {k: v.name for k, v in mavlink2.enums["MAV_RESULT"].items()}


_new_health = object.__new__


def _sendto(
    sendto: Callable[[bytes, tuple[str, int]], int], peer: tuple[str, int], frame: bytes
) -> None:
    sendto(frame, peer)


def read_signing_key(path: Path) -> bytes:
    """`sitl.protocol.signing.read_signing_key`, its refusal a LinkError naming the file."""
    try:
        return signing_key(path)
    except ValueError as exc:
        raise LinkError(str(exc)) from None


class MavlinkVehicleLink:
    """The ground station's MAVLink link to one vehicle.

    Parameters
    ----------
    url: pymavlink connection string: ``udpout:127.0.0.1:14561``, ``udpin:0.0.0.0:14550``
        or a serial device (``/dev/ttyUSB0``, with `baud`).
    target_sysid: the vehicle's system id (component 1).
    gcs_sysid: our system id; ArduCopter accepts overrides only from SYSID_MYGCS (255).
    signing_key_file: file with the MAVLink 2 key (see `read_signing_key`); then every
        message we send is signed and unsigned vehicle messages are dropped (the signature
        is checked before a stream's timestamp moves: `sitl.protocol.signing`).

    On UDP the link hears only its peer: for ``udpout:`` the configured address, for
    ``udpin:`` the first address that sent a datagram; datagrams from any other address
    are counted (`LinkHealth.foreign_datagrams`) and dropped unparsed.
    clock: monotonic time source, s (stamps every message and every age in `health`).
    name: the vehicle's name, used in errors.
    """

    def __init__(
        self,
        url: str,
        target_sysid: int,
        gcs_sysid: int = 255,
        baud: int = 57600,
        signing_key_file: Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        name: str = "uav1",
    ) -> None:
        self.name = name
        self.target_sysid = target_sysid
        self._clock = clock
        self._conn = mavutil.mavlink_connection(
            url, baud=baud, source_system=gcs_sysid, source_component=_GCS_COMPONENT
        )
        # Our own MAVLink 2 ardupilotmega parser/encoder on the connection (the dialect is
        # set once, here, not through pymavlink's MAVLINK20 environment global).
        self._mav = SignedMAVLink(self._conn, srcSystem=gcs_sysid, srcComponent=_GCS_COMPONENT)
        self._mav.robust_parsing = True
        self._conn.mav = self._mav
        self._conn.first_byte = False  # no protocol auto-switch
        if signing_key_file is not None:
            key = read_signing_key(signing_key_file)
            self._conn.setup_signing(key, sign_outgoing=True, link_id=target_sysid & 0xFF)
        self._signed = signing_key_file is not None
        self._fd = getattr(self._conn, "fd", None)
        # `poll` asks the kernel first (one poll(2), no exception) whether anything arrived
        self._readable: Callable[[int], list[tuple[int, int]]] | None = None
        if self._fd is not None:
            poller = select.poll()
            poller.register(self._fd, select.POLLIN)
            self._readable = poller.poll
        self._rc_last: tuple[int, ...] | None = None
        self._peer: tuple[str, int] | None = None
        write: Callable[[bytes], object] = self._conn.write
        if isinstance(self._conn, mavutil.mavudp) and not (
            self._conn.udp_server or self._conn.broadcast
        ):
            host, port = self._conn.destination_addr
            self._peer = (socket.gethostbyname(host), int(port))
            # udpout: what mavudp.write does for it (sendto the resolved address on the same
            # socket) without its per-call checks; an error is counted, not dropped unseen
            write = functools.partial(_sendto, self._conn.port.sendto, self._peer)
        self._write = write
        self._forwarder: Forwarder | None = None
        self._relay: Callable[[bytearray], None] | None = None
        # RC_CHANNELS_OVERRIDE frames packed from pymavlink's definitions on this link's
        # sequence numbers and signing state (`sitl.protocol.frames`: pymavlink's bytes at a
        # fraction of its per-message cost); every other message goes through pymavlink.
        self._rc_frames = MessageFrames(
            self._mav, mavlink2.MAVLink_rc_channels_override_message, write
        )
        self._rc_frames.set(target_sysid, 1, *_RC_PAD[0])
        self._rc_send = self._rc_frames.send
        self._foreign = 0
        self._other_sysid = 0
        self._last_seq: dict[int, int] = {}
        self._received = 0
        self._lost = 0
        self._sig_rejects = 0
        self._bad_data = 0
        self._io_errors = 0
        self._last_heartbeat = -math.inf
        self._last_message = -math.inf
        self._next_gcs_heartbeat = -math.inf
        self._armed = False
        self._mode = "UNKNOWN"
        self._voltage: float | None = None
        self._prearm: bool | None = None
        self._attitude: tuple[float, float, float] | None = None
        self._acks: list[tuple[int, int]] = []
        self._last_ack: dict[int, int] = {}
        self._texts: list[str] = []
        self._texts_received = 0
        self._texts_before_command = 0  # STATUSTEXTs received before the last command
        self._params: dict[str, float] = {}
        self._param_indices: set[int] = set()
        self._param_count: int | None = None

    # --- receive ----------------------------------------------------------------------------
    def fileno(self) -> int | None:
        """The transport's file descriptor (None when it has none): readable when `poll` has
        something to read."""
        return self._fd

    def poll(self, max_reads: int = 32) -> None:
        """Drain what has arrived (non-blocking, at most `max_reads` reads) and update health;
        the forwards' stations too (`attach_forwarder`)."""
        if self._forwarder is not None:
            self._forwarder.poll()
        readable = self._readable
        if readable is not None and not readable(0):
            return  # nothing queued (the common tick): one system call
        self.drain(max_reads)

    def drain(self, max_reads: int = 32) -> None:
        """`poll` without asking the kernel first (for a caller whose poll(2) saw data)."""
        udp = isinstance(self._conn, mavutil.mavudp)
        for _ in range(max_reads):
            try:
                data = self._recv_udp() if udp else self._conn.recv(4096)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break  # nothing queued; a refused datagram is pymavlink's "no data" too
            except OSError:
                self._io_errors += 1
                break
            if data is None:
                continue  # a datagram from another address: counted, dropped
            if not data:
                break
            msgs = self._mav.parse_buffer(data)
            if msgs:
                now = self._clock()
                for m in msgs:
                    self._handle(m, now)

    def _recv_udp(self) -> bytes | None:
        """One datagram from the peer; None for one from another address (counted)."""
        conn = self._conn
        data, addr = conn.port.recvfrom(65535)
        if self._peer is None:  # udpin/udpbcast: the first sender is the peer, replies too
            self._peer = addr
            if conn.udp_server:
                conn.clients.add(addr)
                conn.clients_last_alive[addr] = time.time()
            else:
                conn.last_address = addr
        if addr != self._peer:
            self._foreign += 1
            return None
        if conn.udp_server:
            conn.clients_last_alive[addr] = time.time()
        return data

    def _handle(self, m: mavlink2.MAVLink_message, now: float) -> None:
        if m.get_type() == "BAD_DATA":
            if "signature" in str(getattr(m, "reason", "")):
                self._sig_rejects += 1
            else:
                self._bad_data += 1
            return
        if m.get_srcSystem() != self.target_sysid:
            self._other_sysid += 1
            return
        if self._relay is not None:
            self._relay(m.get_msgbuf())  # to the second stations, as received
        comp = m.get_srcComponent()
        seq = m.get_seq()
        last = self._last_seq.get(comp)
        if last is not None:
            self._lost += (seq - last - 1) % 256
        self._last_seq[comp] = seq
        self._received += 1
        self._last_message = now
        mtype = m.get_type()
        if mtype == "HEARTBEAT":
            if comp != 1:
                return  # only the autopilot's heartbeat carries armed / mode
            self._last_heartbeat = now
            self._armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            self._mode = mavutil.mode_mapping_acm.get(m.custom_mode, str(m.custom_mode))
        elif mtype == "SYS_STATUS":
            self._voltage = m.voltage_battery / 1000.0 if m.voltage_battery != _UINT16_MAX else None
            if m.onboard_control_sensors_present & _PREARM:
                self._prearm = bool(m.onboard_control_sensors_health & _PREARM)
        elif mtype == "ATTITUDE":
            self._attitude = (m.roll, m.pitch, m.yaw)
        elif mtype == "COMMAND_ACK":
            if m.target_system not in (0, self._mav.srcSystem):
                return  # a second station's answer (`attach_forwarder`), relayed to it
            self._acks.append((m.command, m.result))
            self._last_ack[m.command] = m.result
        elif mtype == "PARAM_VALUE":
            name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else str(m.param_id)
            self._params[name] = float(m.param_value)
            self._param_count = int(m.param_count)
            if 0 <= m.param_index < 0xFFFF:
                self._param_indices.add(int(m.param_index))
        elif mtype == "STATUSTEXT":
            self._texts.append(m.text)
            del self._texts[:-8]
            self._texts_received += 1

    def wait_heartbeat(self, timeout: float) -> bool:
        """Send our heartbeat (a udpout peer must speak first) and wait up to `timeout` s for
        the vehicle's. True if one arrived."""
        self._next_gcs_heartbeat = -math.inf
        seen = self._last_heartbeat
        return self._wait(lambda: self._last_heartbeat > seen, timeout)

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        deadline = self._clock() + timeout
        while True:
            self.send_heartbeat_if_due()
            self.poll()
            if done():
                return True
            remaining = deadline - self._clock()
            if remaining <= 0:
                return False
            self._select(min(remaining, 0.05))

    def _select(self, timeout: float) -> None:
        if self._fd is None:
            time.sleep(timeout)
            return
        try:
            select.select([self._fd], [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)

    # --- send -------------------------------------------------------------------------------
    def send_heartbeat_if_due(self) -> None:
        """HEARTBEAT as a GCS (MAV_TYPE_GCS) at 1 Hz on our clock."""
        now = self._clock()
        if now < self._next_gcs_heartbeat:
            return
        self._next_gcs_heartbeat = max(self._next_gcs_heartbeat + 1.0, now - 0.5)
        self._send(
            self._mav.heartbeat_send,
            mavlink2.MAV_TYPE_GCS,
            mavlink2.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink2.MAV_STATE_ACTIVE,
        )

    def _send(self, fn: Callable[..., Any], *args: Any) -> None:
        """Send from the loop: a transport error is counted, never raised into the loop."""
        try:
            fn(*args)
        except OSError:
            self._io_errors += 1

    def request_streams(self, rates_hz: dict[str, float] | None = None) -> None:
        """Ask for only the streams we use, at low rates (default `STREAM_RATES_HZ`).

        First REQUEST_DATA_STREAM(ALL, stop) cuts ArduPilot's default SRx streams, then
        MAV_CMD_SET_MESSAGE_INTERVAL sets each wanted message (HEARTBEAT too: 1 Hz by default).
        Fire and forget: the acks are drained by `poll`; call again to repeat.
        """
        rates = STREAM_RATES_HZ if rates_hz is None else rates_hz
        self._mav.request_data_stream_send(self.target_sysid, 1, mavlink2.MAV_DATA_STREAM_ALL, 0, 0)
        for name, hz in rates.items():
            msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
            interval_us = round(1e6 / hz) if hz > 0 else -1
            self._command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)

    def send_rc(self, channels: Sequence[int]) -> None:
        """RC_CHANNELS_OVERRIDE with up to 18 channel values (us PWM).

        Missing channels 1-8 are sent as 65535 (leave alone), missing 9-18 as 0 (ignore).
        Release values (0 on channels 1-8, 65534 on 9-18) raise ValueError: use `release_rc`.
        """
        if type(channels) is not tuple or channels != self._rc_last:
            # a new override (equal values give the same frame): check it, set the frame's
            ch = tuple(map(int, channels))
            n = len(ch)
            if n > RC_CHANNEL_COUNT:
                raise ValueError(f"{self.name}: {n} RC channels, at most {RC_CHANNEL_COUNT}")
            if n and (
                min(ch) < 0 or max(ch) > _UINT16_MAX or 0 in ch[:8] or _RELEASE_AUX in ch[8:]
            ):
                i = next(
                    i
                    for i, v in enumerate(ch)
                    if not 0 <= v <= _UINT16_MAX or (v == 0 if i < 8 else v == _RELEASE_AUX)
                )
                raise ValueError(f"{self.name}: RC channel {i + 1} value {ch[i]} (use release_rc)")
            self._rc_frames.set(self.target_sysid, 1, *ch, *_RC_PAD[n])
            self._rc_last = ch
        try:
            self._rc_send()
        except OSError:
            self._io_errors += 1

    def release_rc(self) -> None:
        """Hand every channel back to the vehicle's receiver: 1-8 = 0, 9-18 = 65534."""
        ch = [0] * 8 + [_RELEASE_AUX] * 10
        self._send(self._mav.rc_channels_override_send, self.target_sysid, 1, *ch)

    def _command(self, command: int, *params: float) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self._send(self._mav.command_long_send, self.target_sysid, 1, command, 0, *p)

    def request_mode(self, mode: str) -> None:
        """MAV_CMD_DO_SET_MODE without waiting for the ack (for the loop: never blocks)."""
        if mode not in ARDUCOPTER_MODES:
            raise ValueError(f"{self.name}: unknown ArduCopter mode {mode!r}")
        self._command(
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ARDUCOPTER_MODES[mode],
        )

    def request_disarm(self, force: bool = False) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(0) without waiting (the kill key: never blocks)."""
        self._last_ack.pop(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, None)
        self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, _DISARM_FORCE if force else 0)

    def _command_acked(
        self, what: str, command: int, params: Sequence[float], timeout: float, retries: int
    ) -> None:
        """Send COMMAND_LONG, wait for its COMMAND_ACK, retry on silence, raise on refusal."""
        self._texts_before_command = self._texts_received
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for attempt in range(max(retries, 1)):
            self._acks.clear()
            self._mav.command_long_send(self.target_sysid, 1, command, attempt, *p)
            if self._wait(lambda: any(c == command for c, _ in self._acks), timeout):
                result = next(r for c, r in self._acks if c == command)
                if result == mavlink2.MAV_RESULT_ACCEPTED:
                    return
                if result in (
                    mavlink2.MAV_RESULT_TEMPORARILY_REJECTED,
                    mavlink2.MAV_RESULT_IN_PROGRESS,
                ):
                    continue
                self.poll()  # a STATUSTEXT reason may follow the ack
                texts = self.recent_texts()
                reason = f" ({'; '.join(texts)})" if texts else ""
                raise LinkError(
                    f"{self.name} (sysid {self.target_sysid}): {what} refused: "
                    f"{_RESULT_NAMES.get(result, result)}{reason}"
                )
        raise LinkError(
            f"{self.name} (sysid {self.target_sysid}): {what}: no COMMAND_ACK after "
            f"{max(retries, 1)} tries of {timeout:g} s"
        )

    def arm(self, timeout: float = 3.0, retries: int = 3) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(1); blocks up to timeout x retries (not in the loop).

        Raises LinkError naming the vehicle and the MAV_RESULT (with the vehicle's
        STATUSTEXT reason, e.g. "Arm: Throttle too high") or the silence.
        """
        self._command_acked("arm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, [1], timeout, retries)

    def disarm(self, force: bool = False, timeout: float = 3.0, retries: int = 3) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(0); `force` (param2 21196) disarms even in flight."""
        params = [0, _DISARM_FORCE if force else 0]
        self._command_acked(
            "disarm", mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, params, timeout, retries
        )

    def set_mode(self, mode: str, timeout: float = 3.0, retries: int = 3) -> None:
        """MAV_CMD_DO_SET_MODE to an ArduCopter mode by name ("STABILIZE", "LAND", ...)."""
        if mode not in ARDUCOPTER_MODES:
            raise ValueError(f"{self.name}: unknown ArduCopter mode {mode!r}")
        params = [mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER_MODES[mode]]
        self._command_acked(
            f"set mode {mode}", mavlink2.MAV_CMD_DO_SET_MODE, params, timeout, retries
        )

    def request_arm(self) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(1) without waiting: the answer arrives through `poll`
        (see `ack`), so a caller can keep streaming RC overrides to every vehicle meanwhile."""
        self._last_ack.pop(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, None)
        self._texts_before_command = self._texts_received
        self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def ack(self, command: int) -> int | None:
        """The MAV_RESULT of the last COMMAND_ACK for `command` since it was requested, or
        None (not answered yet)."""
        return self._last_ack.get(command)

    def recent_texts(self) -> list[str]:
        """The vehicle's STATUSTEXT lines since the last command (at most 8), oldest first.
        The command only marks where they start: `status_texts` (the console's and the log's
        events) keeps every line, the ones before the command too."""
        new = min(self._texts_received - self._texts_before_command, len(self._texts))
        return self._texts[len(self._texts) - new :] if new > 0 else []

    # --- parameters (MAVLink parameter protocol) -------------------------------------------
    def request_param(self, name: str) -> None:
        """PARAM_REQUEST_READ by name (index -1); the PARAM_VALUE arrives through `poll`."""
        self._send(self._mav.param_request_read_send, self.target_sysid, 1, name.encode()[:16], -1)

    def request_param_index(self, index: int) -> None:
        """PARAM_REQUEST_READ by index (a gap left by PARAM_REQUEST_LIST)."""
        self._send(self._mav.param_request_read_send, self.target_sysid, 1, b"", index)

    def request_param_list(self) -> None:
        """PARAM_REQUEST_LIST: the vehicle streams every PARAM_VALUE (see `params`)."""
        self._send(self._mav.param_request_list_send, self.target_sysid, 1)

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET of `name` to `value`, sent as REAL32 as every ground station sends it
        (ArduPilot stores it as the parameter's own type and answers with a PARAM_VALUE of
        what it stored, GCS_Param.cpp ``handle_param_set``). The name's value received so
        far is forgotten, so `params` shows the answer once it arrives through `poll`."""
        self._params.pop(name, None)
        self._send(
            self._mav.param_set_send,
            self.target_sysid,
            1,
            name.encode()[:16],
            float(value),
            mavlink2.MAV_PARAM_TYPE_REAL32,
        )

    def params(self) -> dict[str, float]:
        """Every parameter value received so far, by name."""
        return dict(self._params)

    def param_progress(self) -> tuple[int, int | None]:
        """(distinct parameter indices received, the vehicle's param_count or None)."""
        return len(self._param_indices), self._param_count

    def missing_param_indices(self) -> list[int]:
        """Indices below param_count not received yet (empty before the first PARAM_VALUE)."""
        if self._param_count is None:
            return []
        return [i for i in range(self._param_count) if i not in self._param_indices]

    # --- forwarding to a second station ----------------------------------------------------
    def attach_forwarder(self, forwarder: Forwarder) -> None:
        """Relay every message accepted from the vehicle through `forwarder`; `poll` drains
        its stations (and `close` closes it). Build it with `pass_on` as its `to_vehicle`."""
        self._forwarder = forwarder
        self._relay = forwarder.relay

    def forwarder(self) -> Forwarder | None:
        """The attached `Forwarder`, or None."""
        return self._forwarder

    def forward_counters(self) -> dict[str, Any] | None:
        """The forwards' counts (`Forwarder.counters`), None without forwards."""
        return None if self._forwarder is None else self._forwarder.counters()

    def pass_on(self, m: mavlink2.MAVLink_message) -> None:
        """A second station's message to the vehicle: its bytes as received, or re-packed
        on this link's sequence and signed when the link signs (the vehicle drops unsigned
        messages then)."""
        if self._signed:
            self._send(self._mav.send, m)
        else:
            self._send(self._write, bytes(m.get_msgbuf()))

    # --- state ------------------------------------------------------------------------------
    def prearm_checks_passed(self) -> bool | None:
        """Whether the vehicle's own pre-arm checks pass, from SYS_STATUS's
        MAV_SYS_STATUS_PREARM_CHECK health bit (ArduPilot runs them once a second while
        disarmed, GCS_Common.cpp ``update_sensor_status_flags``); None before it said."""
        return self._prearm

    def status_texts(self) -> tuple[int, tuple[str, ...]]:
        """(STATUSTEXT messages received so far, the newest few: arming refusals, failsafe
        reasons such as "Radio Failsafe - Landing") for the console's events."""
        return self._texts_received, tuple(self._texts[-8:])

    def health(self) -> LinkHealth:
        """The link's health now (ages on our clock).

        Read every tick (the supervisor), so the frozen LinkHealth is filled in one dict
        update instead of its generated ``__init__`` (15 ``object.__setattr__``, 4x dearer);
        tests/groundstation/flight/test_links_fast.py checks it equals ``LinkHealth(...)``.
        """
        now = self._clock()
        lost = self._lost
        total = self._received + lost
        h = _new_health(LinkHealth)
        vars(h).update(
            heartbeat_age=now - self._last_heartbeat,
            last_message_age=now - self._last_message,
            packets_received=self._received,
            packets_lost=lost,
            loss_ratio=lost / total if total else 0.0,
            armed=self._armed,
            mode=self._mode,
            battery_voltage=self._voltage,
            attitude=self._attitude,
            signature_rejects=self._sig_rejects,
            bad_data=self._bad_data,
            io_errors=self._io_errors,
            foreign_datagrams=self._foreign,
            other_sysid=self._other_sysid,
        )
        return h

    def close(self) -> None:
        """Close the transport and the forwards (does not release the RC channels: call
        `release_rc` first)."""
        if self._forwarder is not None:
            self._forwarder.close()
        self._conn.close()
