"""One simulated ArduCopter as a MAVLink 2 endpoint on UDP (real pymavlink encoding).

`SimArduCopter` serves one `sitl.model.arducopter_firmware.CopterFirmware` (arming checks,
arming delay, spool-up, RC overrides, radio failsafe, LAND, auto-disarm as ArduCopter 4.5
has them) on MAVLink: HEARTBEAT at 1 Hz (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA,
the armed flag in base_mode, custom_mode STABILIZE 0 / LAND 9, system status as
GCS_MAVLINK_Copter::vehicle_system_status), SYS_STATUS, ATTITUDE and RC_CHANNELS (radio_in)
streamed at the rates a GCS asks for (SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM);
MAV_CMD_COMPONENT_ARM_DISARM with COMMAND_ACK and the firmware's refusal in a STATUSTEXT
(GCS_MAVLINK::handle_command_component_arm_disarm); SET_MODE / MAV_CMD_DO_SET_MODE;
RC_CHANNELS_OVERRIDE accepted only from SYSID_MYGCS (GCS_Common.cpp
handle_rc_channels_override); the GCS counted as seen (for the firmware's GCS failsafe) on
each HEARTBEAT and accepted override from SYSID_MYGCS (GCS_Common.cpp handle_heartbeat,
handle_rc_channels_override: sysid_mygcs_seen); the HEARTBEAT interval set by
SET_MESSAGE_INTERVAL like any stream (GCS_MAVLINK::set_ap_message_interval keeps it among its
deferred messages); the parameter protocol (PARAM_REQUEST_LIST / PARAM_REQUEST_READ
/ PARAM_SET answered with PARAM_VALUE, values cast to float as ArduPilot sends them, GCS_Param.cpp);
optional MAVLink 2 signing (unsigned and wrongly signed messages rejected and counted).

It owns no physics: a runner (sitl/world/realtime.py) reads `status()` (the firmware's
motor targets, radio_in, mode, armed) and feeds back `set_state(...)` (attitude, on-ground
flag, battery voltage, position). SYS_STATUS reports the firmware's 10 Hz battery reading.
Faults for tests and dry runs: `link_up` False (the radio is dead both ways), `uplink_up` False
(the vehicle hears nothing, its telemetry still goes out), `pilot_mode` (a safety pilot's
mode switch on the transmitter), `battery_sag` (the pack reads a voltage for a while).
Like pymavlink's ``udpin:`` it binds a UDP port and replies to the last peer it heard from.

ArduPilot's attitude is reported in its NED convention: the world frame (z up) is mapped to
NED by a half turn about world x (world x = north, world y = west), the body frame FLU to
FRD likewise, so roll is unchanged and pitch and yaw change sign (see `ned_euler`).
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.model.arducopter_firmware import MODES, CopterFirmware, FirmwareOutput
from sitl.model.arducopter_params import PARAM_TYPES, params_with
from sitl.model.arducopter_vehicle import receiver_channels
from sitl.protocol.signing import SignedMAVLink

__all__ = [
    "ARM_MAGIC_FORCE",
    "DISARM_MAGIC_FORCE",
    "MODE_NUMBERS",
    "RC_CHANNEL_COUNT",
    "SimArduCopter",
    "VehicleCounters",
    "VehicleStatus",
    "signing_timestamp_now",
]

RC_CHANNEL_COUNT = 18
MODE_NUMBERS = {"STABILIZE": 0, "LAND": 9}
_MODE_BY_NUMBER = {v: k for k, v in MODES.items()}
ARM_MAGIC_FORCE = 2989  # param2 of MAV_CMD_COMPONENT_ARM_DISARM: arm without pre-arm checks
DISARM_MAGIC_FORCE = 21196  # param2: disarm even when flying
_PARAM_TYPE_IDS = {
    "INT8": mavlink2.MAV_PARAM_TYPE_INT8,
    "INT16": mavlink2.MAV_PARAM_TYPE_INT16,
    "INT32": mavlink2.MAV_PARAM_TYPE_INT32,
    "REAL32": mavlink2.MAV_PARAM_TYPE_REAL32,
}
# Messages that command the vehicle (counted when they come from another system than the GCS).
_COMMANDING = frozenset(
    {"RC_CHANNELS_OVERRIDE", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_SET"}
)
_PARAMS_PER_SERVICE = 32  # PARAM_REQUEST_LIST answers go out this many per service() call
_SIGNING_EPOCH = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing epoch
# REQUEST_DATA_STREAM stream ids -> the streamed messages this vehicle has (ArduPilot groups).
_DATA_STREAMS = {
    mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink2.MAVLINK_MSG_ID_SYS_STATUS,),
    mavlink2.MAV_DATA_STREAM_RC_CHANNELS: (mavlink2.MAVLINK_MSG_ID_RC_CHANNELS,),
    mavlink2.MAV_DATA_STREAM_EXTRA1: (mavlink2.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink2.MAV_DATA_STREAM_POSITION: (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,),
}
_STREAMED = (
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE,
    mavlink2.MAVLINK_MSG_ID_RC_CHANNELS,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
)
# ArduCopter SITL-like defaults before any GCS asks (s); 0 = off.
_DEFAULT_INTERVALS = {
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: 0.25,
    mavlink2.MAVLINK_MSG_ID_RC_CHANNELS: 0.5,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.0,
}


def signing_timestamp_now() -> int:
    """MAVLink signing timestamp: 10 us units since 2015-01-01 UTC.

    The signing spec defines it on wall time (replay protection across reboots), so this is
    the one place that reads `time.time()` rather than the injected clock.
    """
    return int(max(time.time() - _SIGNING_EPOCH, 0.0) * 100_000)


@dataclass(frozen=True)
class VehicleStatus:
    """What the physics runner reads from a simulated vehicle.

    t: s, the vehicle's clock.  armed, mode ("STABILIZE" | "LAND").  channels: the 18
    radio_in values in us PWM (the firmware's RC inputs: the override where active, else the
    receiver, else the last value held; 0 = never had one).  override_active: a flight
    stick's channel is currently overridden.  failsafe: the radio failsafe is on.
    output: the firmware's motor targets (`FirmwareOutput`).
    """

    t: float
    armed: bool
    mode: str
    channels: tuple[int, ...]
    override_active: bool
    failsafe: bool
    output: FirmwareOutput


@dataclass(frozen=True)
class VehicleCounters:
    """Message counts on one endpoint (since construction).

    received: messages decoded and accepted.  rc_overrides: overrides applied.
    rc_wrong_sysid: overrides ignored because the sender was not SYSID_MYGCS.
    unsigned_rejected / bad_signature_rejected: with signing on, messages dropped.
    bad_data: undecodable bytes (bad CRC, bad prefix).
    other_sysid: accepted messages from a system other than SYSID_MYGCS (a second station).
    other_sysid_commands: of those, the ones that command (RC_CHANNELS_OVERRIDE,
    COMMAND_LONG / COMMAND_INT but MAV_CMD_REQUEST_MESSAGE, SET_MODE, PARAM_SET), whether the
    firmware acts on them or not.
    """

    received: int
    rc_overrides: int
    rc_wrong_sysid: int
    unsigned_rejected: int
    bad_signature_rejected: int
    bad_data: int
    other_sysid: int = 0
    other_sysid_commands: int = 0


class _LastPeer:
    """File-like writer for pymavlink: datagrams go to the last address heard from."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.peer: tuple[str, int] | None = None

    def write(self, buf: bytes) -> None:
        if self.peer is not None:
            with contextlib.suppress(OSError):
                self.sock.sendto(buf, self.peer)


class SimArduCopter:
    """A simulated ArduCopter serving MAVLink 2 on one UDP port.

    Parameters
    ----------
    sysid: the vehicle's MAVLink system id (component 1, the autopilot).
    bind: (host, port) to listen on; port 0 picks a free one (see `address`).
    params: ArduCopter parameters (firmware names and units) the vehicle has; unset ones
        are the firmware defaults (sitl/model/arducopter_params.py). SYSID_THISMAV = sysid.
    gcs_sysid, rc_override_time: shorthands for SYSID_MYGCS and RC_OVERRIDE_TIME (s) when
        given (they win over `params`).
    receiver: a fitted RC receiver: the transmitter's sticks {roll, pitch, throttle, yaw}
        (PWM) or all 18 channel values; None (default) = no receiver.
    thrust_max: N, the true full-throttle thrust (for the firmware's parameter checks).
    field_elevation: m AMSL (the barometer's air density, the motors' compensation).
    signing_key: 32-byte MAVLink 2 secret key; when set every outgoing message is signed and
        unsigned or wrongly signed incoming messages are rejected (RADIO_STATUS excepted).
    clock: monotonic time source, s.
    """

    def __init__(
        self,
        sysid: int,
        bind: tuple[str, int] = ("127.0.0.1", 14561),
        *,
        params: Mapping[str, float] | None = None,
        gcs_sysid: int | None = None,
        rc_override_time: float | None = None,
        receiver: Mapping[str, int] | Sequence[int] | None = None,
        thrust_max: float = 32.0,
        field_elevation: float = 0.0,
        signing_key: bytes | None = None,
        clock: Callable[[], float] = time.monotonic,
        name: str = "",
    ) -> None:
        self.sysid = sysid
        self.name = name or f"uav{sysid}"
        self._clock = clock
        self._boot = clock()
        table = dict(params or {})
        table["SYSID_THISMAV"] = sysid
        if gcs_sysid is not None:
            table["SYSID_MYGCS"] = gcs_sysid
        if rc_override_time is not None:
            table["RC_OVERRIDE_TIME"] = rc_override_time
        table = params_with(table)
        if isinstance(receiver, Mapping):
            receiver = receiver_channels(table, receiver)
        self.firmware = CopterFirmware(
            table, receiver, thrust_max=thrust_max, field_elevation=field_elevation, now=self._boot
        )
        self._param_names = list(self.firmware.params)
        self._param_queue: list[int] = []
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(bind)
        self._sock.setblocking(False)
        self._out = _LastPeer(self._sock)
        self._mav = SignedMAVLink(self._out, srcSystem=sysid, srcComponent=1)  # verify first
        self._mav.robust_parsing = True
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("signing_key: expected 32 bytes")
            s = self._mav.signing
            s.secret_key = bytes(signing_key)
            s.sign_outgoing = True
            s.link_id = 0
            s.timestamp = signing_timestamp_now()
            s.allow_unsigned_callback = _accept_unsigned
        self._signing = signing_key is not None
        self._attitude: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._pos: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._vel: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._on_ground = True
        self._voltage = 12.6
        self._intervals = dict(_DEFAULT_INTERVALS)
        self._next_due = dict.fromkeys(_STREAMED, self._boot)
        self._next_heartbeat = self._boot
        self._n_received = 0
        self._n_rc = 0
        self._n_wrong_sysid = 0
        self._n_bad_data = 0
        self._n_other = 0
        self._n_other_commands = 0
        self._heartbeat_interval = 1.0
        self._pilot_mode: str | None = None  # a mode switch to apply in the next service()
        self._sag: tuple[float, float] = (0.0, -math.inf)  # (V, until s): the pack reads V
        self.firmware.battery_sample(self._voltage)
        self.link_up = True  # False: the radio is dead (fault injection), the vehicle flies on
        self.uplink_up = True  # False: it hears nothing, its telemetry still goes out

    # --- runner side ------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        """The motors are armed."""
        return self.firmware.armed

    @property
    def mode(self) -> str:
        """The flight mode's name."""
        return self.firmware.mode

    @property
    def failsafe(self) -> bool:
        """The radio failsafe is on."""
        return self.firmware.failsafe_radio

    @property
    def gcs_sysid(self) -> int:
        """SYSID_MYGCS."""
        return int(self.firmware.params["SYSID_MYGCS"])

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        return self._sock.getsockname()

    @property
    def stream_intervals(self) -> dict[str, float]:
        """Current stream intervals by message name, s (0 = off)."""
        return {mavlink2.mavlink_map[k].msgname: v for k, v in self._intervals.items()}

    def status(self) -> VehicleStatus:
        """Effective RC channels (after override/timeout), mode and armed flag, now."""
        now = self._clock()
        fw = self.firmware
        return VehicleStatus(
            t=now,
            armed=fw.armed,
            mode=fw.mode,
            channels=fw.channels(now),
            override_active=fw.override_active(now),
            failsafe=fw.failsafe_radio,
            output=fw.output(),
        )

    def counters(self) -> VehicleCounters:
        """Message counts since construction."""
        s = self._mav.signing
        return VehicleCounters(
            received=self._n_received,
            rc_overrides=self._n_rc,
            rc_wrong_sysid=self._n_wrong_sysid,
            unsigned_rejected=s.reject_count - s.badsig_count,
            bad_signature_rejected=s.badsig_count,
            bad_data=self._n_bad_data,
            other_sysid=self._n_other,
            other_sysid_commands=self._n_other_commands,
        )

    def set_state(
        self,
        attitude_ned: tuple[float, float, float],
        on_ground: bool,
        battery_voltage: float,
        position_ned: Sequence[float] = (0.0, 0.0, 0.0),
        velocity_ned: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Feed back the physics: roll, pitch, yaw (rad, NED, see `ned_euler`), whether the
        vehicle rests on the ground, the battery voltage (V), and position (m) and velocity
        (m/s) in NED (north, east, down) for LOCAL_POSITION_NED."""
        self._pos = tuple(float(a) for a in position_ned)
        self._vel = tuple(float(a) for a in velocity_ned)
        self._attitude = tuple(float(a) for a in attitude_ned)
        self._on_ground = bool(on_ground)
        volts, until = self._sag
        self._voltage = volts if self._clock() < until else float(battery_voltage)
        self.firmware.battery_sample(self._voltage)

    def pilot_mode(self, mode: str) -> None:
        """A safety pilot flips the transmitter's mode switch to `mode` (applied in the next
        `service`, as the firmware's Copter::set_mode from RC; thread-safe)."""
        self._pilot_mode = mode

    def battery_sag(self, volts: float, seconds: float) -> None:
        """The pack reads `volts` for `seconds` from now (a sag under load, a failing cell),
        then its model's voltage again (thread-safe)."""
        self._sag = (float(volts), self._clock() + float(seconds))

    def service(self, max_datagrams: int = 64) -> None:
        """Receive (non-blocking, bounded), apply timeouts and failsafes, send due streams."""
        for _ in range(max_datagrams):
            try:
                data, peer = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not (self.link_up and self.uplink_up):
                continue  # a dead radio or uplink: nothing heard
            for msg in self._mav.parse_buffer(data) or ():
                if msg.get_type() != "BAD_DATA":
                    self._out.peer = peer  # reply to the last peer that spoke valid MAVLink
                self._handle(msg)
        now = self._clock()
        mode, self._pilot_mode = self._pilot_mode, None
        if mode is not None:
            self.firmware.set_mode(mode, now)
        self.firmware.update(now, self._on_ground, -self._pos[2])
        texts = self.firmware.drain_texts()
        if self.link_up:
            for severity, text in texts:
                self._statustext(severity, text)
            self._send_params()
            self._send_streams(now)

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    # --- RC overrides ---------------------------------------------------------------------
    def _handle_rc_override(self, msg: mavlink2.MAVLink_rc_channels_override_message) -> None:
        if msg.get_srcSystem() != self.gcs_sysid:
            self._n_wrong_sysid += 1
            return
        values = [getattr(msg, f"chan{i + 1}_raw") for i in range(RC_CHANNEL_COUNT)]
        now = self._clock()
        self.firmware.rc_override(values, now)
        self.firmware.gcs_seen(now)
        self._n_rc += 1

    # --- commands ---------------------------------------------------------------------------
    def _handle(self, msg: mavlink2.MAVLink_message) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if "signature" not in str(getattr(msg, "reason", "")):
                self._n_bad_data += 1
            return
        self._n_received += 1
        if msg.get_srcSystem() != self.gcs_sysid:
            self._n_other += 1
            self._n_other_commands += mtype in _COMMANDING and not (
                mtype == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE
            )
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.sysid):
            return  # addressed to another system
        if mtype == "HEARTBEAT":
            if msg.get_srcSystem() == self.gcs_sysid:
                self.firmware.gcs_seen(self._clock())
        elif mtype == "RC_CHANNELS_OVERRIDE":
            self._handle_rc_override(msg)
        elif mtype == "COMMAND_LONG":
            self._handle_command(msg)
        elif mtype == "SET_MODE":
            self._set_mode(msg.custom_mode)
        elif mtype == "REQUEST_DATA_STREAM":
            rate = msg.req_message_rate if msg.start_stop else 0
            ids = (
                _STREAMED
                if msg.req_stream_id == mavlink2.MAV_DATA_STREAM_ALL
                else _DATA_STREAMS.get(msg.req_stream_id, ())
            )
            for mid in ids:
                self._set_interval(mid, 1.0 / rate if rate > 0 else 0.0)
        elif mtype == "PARAM_REQUEST_LIST":
            self._param_queue = list(range(len(self._param_names)))
        elif mtype == "PARAM_REQUEST_READ":
            name = _param_name(msg.param_id)
            index = int(msg.param_index)
            if index < 0 or index >= len(self._param_names):
                index = self._param_names.index(name) if name in self._param_names else -1
            if index >= 0:
                self._send_param(index)
        elif mtype == "PARAM_SET":
            name = _param_name(msg.param_id)
            if self.firmware.set_param(name, float(msg.param_value)) is not None:
                self._send_param(self._param_names.index(name))

    def _handle_command(self, msg: mavlink2.MAVLink_command_long_message) -> None:
        cmd = msg.command
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(msg.param1, msg.param2)
        elif cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            custom = int(msg.param2)
            ok = int(msg.param1) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            result = self._set_mode(custom) if ok else mavlink2.MAV_RESULT_UNSUPPORTED
        elif cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._message_interval(int(msg.param1), msg.param2)
        elif cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) in _STREAMED:
            self._send_stream(int(msg.param1), self._clock())
            result = mavlink2.MAV_RESULT_ACCEPTED
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self._mav.command_ack_send(
            cmd, result, target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent()
        )

    def _arm_disarm(self, param1: float, param2: float) -> int:
        """GCS_MAVLINK::handle_command_component_arm_disarm: param2 2989 arms without the
        checks, 21196 disarms in flight; the firmware's reason goes out as STATUSTEXT."""
        fw = self.firmware
        now = self._clock()
        fw.update(now, self._on_ground, -self._pos[2])  # the checks see this instant's RC
        if param1 == 1.0:
            ok = fw.arm(now, checks=int(param2) != ARM_MAGIC_FORCE)
        elif param1 == 0.0:
            ok = fw.disarm(forced=int(param2) == DISARM_MAGIC_FORCE)
        else:
            return mavlink2.MAV_RESULT_UNSUPPORTED
        for severity, text in fw.drain_texts():
            self._statustext(severity, text)
        return mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_FAILED

    def _set_mode(self, custom_mode: int) -> int:
        name = _MODE_BY_NUMBER.get(int(custom_mode))
        ok = name is not None and self.firmware.set_mode(name, self._clock())
        for severity, text in self.firmware.drain_texts():
            self._statustext(severity, text)
        return mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_FAILED

    # --- parameters -------------------------------------------------------------------------
    def _send_param(self, index: int) -> None:
        name = self._param_names[index]
        self._mav.param_value_send(
            name.encode(),
            float(self.firmware.params[name]),
            _PARAM_TYPE_IDS[PARAM_TYPES[name]],
            len(self._param_names),
            index,
        )

    def _send_params(self) -> None:
        batch, self._param_queue = (
            self._param_queue[:_PARAMS_PER_SERVICE],
            self._param_queue[_PARAMS_PER_SERVICE:],
        )
        for index in batch:
            self._send_param(index)

    def _message_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            # a deferred message with its own interval (-1 off, 0 the default 1 s)
            interval = {-1: 0.0, 0: 1.0}.get(int(interval_us), interval_us / 1e6)
            self._heartbeat_interval = max(interval, 0.0)
            self._next_heartbeat = self._clock()
            return mavlink2.MAV_RESULT_ACCEPTED
        if msg_id not in _STREAMED:
            return mavlink2.MAV_RESULT_DENIED
        if interval_us == -1:
            self._set_interval(msg_id, 0.0)
        elif interval_us == 0:
            self._set_interval(msg_id, _DEFAULT_INTERVALS[msg_id])
        else:
            self._set_interval(msg_id, interval_us / 1e6)
        return mavlink2.MAV_RESULT_ACCEPTED

    def _set_interval(self, msg_id: int, interval: float) -> None:
        self._intervals[msg_id] = max(interval, 0.0)
        self._next_due[msg_id] = self._clock()

    # --- streams ----------------------------------------------------------------------------
    def _statustext(self, severity: int, text: str) -> None:
        self._mav.statustext_send(severity, text.encode()[:50])

    def _send_streams(self, now: float) -> None:
        hb = self._heartbeat_interval
        if hb > 0.0 and now >= self._next_heartbeat:
            self._next_heartbeat = max(self._next_heartbeat + hb, now - hb / 2)
            self._send_heartbeat()
        for mid, interval in self._intervals.items():
            if interval > 0.0 and now >= self._next_due[mid]:
                self._next_due[mid] = max(self._next_due[mid] + interval, now - interval / 2)
                self._send_stream(mid, now)

    def _send_heartbeat(self) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        fw = self.firmware
        if fw.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        # GCS_MAVLINK_Copter::vehicle_system_status
        state = mavlink2.MAV_STATE_STANDBY if fw.land_complete else mavlink2.MAV_STATE_ACTIVE
        if fw.failsafe_radio or fw.failsafe_gcs or fw.failsafe_battery:  # any_failsafe_triggered
            state = mavlink2.MAV_STATE_CRITICAL
        self._mav.heartbeat_send(
            mavlink2.MAV_TYPE_QUADROTOR,
            mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            MODES[fw.mode],
            state,
        )

    def _send_stream(self, mid: int, now: float) -> None:
        boot_ms = int((now - self._boot) * 1000) & 0xFFFFFFFF
        if mid == mavlink2.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (
                mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
            )
            volts = self.firmware.battery_voltage if self.firmware.params["BATT_MONITOR"] else 0.0
            remaining = int(np.clip((volts - 10.5) / (12.6 - 10.5) * 100, 0, 100))
            self._mav.sys_status_send(
                sensors, sensors, sensors, 0, round(volts * 1000), -1, remaining,
                0, 0, 0, 0, 0, 0,
            )  # fmt: skip
        elif mid == mavlink2.MAVLINK_MSG_ID_ATTITUDE:
            r, p, y = self._attitude
            self._mav.attitude_send(boot_ms, r, p, y, 0.0, 0.0, 0.0)
        elif mid == mavlink2.MAVLINK_MSG_ID_RC_CHANNELS:
            ch = self.firmware.channels(now)
            self._mav.rc_channels_send(boot_ms, RC_CHANNEL_COUNT, *ch, 255)
        elif mid == mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            self._mav.local_position_ned_send(boot_ms, *self._pos, *self._vel)


def _param_name(raw: bytes | str) -> str:
    """A PARAM_* message's param_id as text (16 chars, NUL-padded when shorter)."""
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0]


def _accept_unsigned(mav: mavlink2.MAVLink, msg_id: int) -> bool:
    """ArduPilot's rule on a signed link: only RADIO_STATUS (from the radio) may be unsigned."""
    return msg_id == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS
