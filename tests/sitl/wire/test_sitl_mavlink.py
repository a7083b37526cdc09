"""The simulated ArduCopter endpoint (sitl/wire/mavlink_vehicle.py) over loopback UDP, driven by
a plain pymavlink GCS; the vehicle runs on a manual clock so every timeout is exact."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as m2

from mocap.geometry import ned_euler, quat_from_axes_xz, rotation_zyx
from sitl.model.arducopter import thrust_direction
from sitl.wire.mavlink_vehicle import SimArduCopter
from tests.support import REPO

KEY = bytes(range(32))


class ManualClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class Gcs:
    """A bare pymavlink GCS (MAVLink 2, ardupilotmega) on udpout, read without blocking."""

    def __init__(
        self, port: int, sysid: int = 255, key: bytes | None = None, link_id: int = 1
    ) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid)
        self.mav = m2.MAVLink(self.conn, srcSystem=sysid, srcComponent=190)
        self.mav.robust_parsing = True
        self.conn.mav = self.mav
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, link_id=link_id)
        self.got: list = []

    def read(self) -> list:
        out = []
        while True:
            data = self.conn.recv()
            if not data:
                break
            out += [m for m in self.mav.parse_buffer(data) or () if m.get_type() != "BAD_DATA"]
        self.got += out
        return out

    def of(self, mtype: str) -> list:
        return [m for m in self.got if m.get_type() == mtype]

    def rc(self, *ch: int) -> None:
        self.mav.rc_channels_override_send(1, 1, *ch)

    def command(self, cmd: int, *p: float) -> None:
        params = [float(v) for v in p] + [0.0] * (7 - len(p))
        self.mav.command_long_send(1, 1, cmd, 0, *params)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def rig():
    clock = ManualClock()
    made = []

    def make(**kw):
        sim = SimArduCopter(1, ("127.0.0.1", 0), clock=clock, **kw)
        gcs = Gcs(sim.address[1], key=kw.get("signing_key"))
        gcs.mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        sim.service()  # learns its peer
        made.append((sim, gcs))
        return sim, gcs

    yield clock, make
    for sim, gcs in made:
        sim.close()
        gcs.close()


def ack_of(gcs: Gcs, sim: SimArduCopter, cmd: int) -> int:
    sim.service()
    gcs.read()
    acks = [a for a in gcs.of("COMMAND_ACK") if a.command == cmd]
    assert acks, f"no COMMAND_ACK for {cmd}"
    return acks[-1].result


def test_heartbeat_identifies_an_arducopter_quadrotor(rig):
    clock, make = rig
    sim, gcs = make()
    clock.t += 1.0
    sim.service()
    gcs.read()
    hb = gcs.of("HEARTBEAT")[-1]
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == m2.MAV_TYPE_QUADROTOR
    assert hb.autopilot == m2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 0  # STABILIZE
    assert not hb.base_mode & m2.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_header().mlen == 9 and len(hb.get_msgbuf()) == 21  # MAVLink 2, 21 B


def texts(gcs: Gcs) -> list[str]:
    gcs.read()
    return [t.text for t in gcs.of("STATUSTEXT")]


NEUTRAL = (1500, 1500, 1100, 1500, 0, 0, 0, 0)  # sticks centred, throttle at RC3_MIN


def stream(sim: SimArduCopter, gcs: Gcs, clock: ManualClock, seconds: float, ch=NEUTRAL) -> None:
    """Overrides at 50 Hz for `seconds`, the vehicle serviced after each."""
    for _ in range(round(seconds / 0.02)):
        gcs.rc(*ch)
        sim.service()
        clock.t += 0.02


def arm(sim: SimArduCopter, gcs: Gcs) -> int:
    gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    return ack_of(gcs, sim, m2.MAV_CMD_COMPONENT_ARM_DISARM)


def test_override_semantics_of_zero_and_uint16_max(rig):
    _clock, make = rig
    sim, gcs = make()
    gcs.rc(1600, 1400, 1300, 1550, 65535, 1200, 65535, 65535, 1700, *([0] * 9))
    sim.service()
    ch = sim.status().channels
    assert ch[:6] == (1600, 1400, 1300, 1550, 0, 1200)
    assert ch[8] == 1700 and ch[9] == 0
    # ch1 released (0), ch2 left alone (65535), ch9 released (65534), ch10 ignored (0)
    gcs.rc(0, 65535, 1300, 1550, 65535, 65535, 65535, 65535, 65534, 0, *([0] * 8))
    sim.service()
    ch = sim.status().channels
    # no receiver: RC_Channel::update leaves radio_in as it was on released channels
    assert ch[0] == 1600 and ch[8] == 1700
    assert ch[1] == 1400 and ch[5] == 1200
    assert not sim.firmware.has_override(0, sim.status().t)
    assert sim.counters().rc_overrides == 2


def test_override_from_another_sysid_is_ignored_and_counted(rig):
    _clock, make = rig
    sim, _ = make()
    intruder = Gcs(sim.address[1], sysid=254)
    try:
        intruder.rc(1900, 1900, 1900, 1900, 0, 0, 0, 0)
        sim.service()
        assert sim.status().channels[:4] == (0, 0, 0, 0)
        c = sim.counters()
        assert (c.rc_wrong_sysid, c.rc_overrides) == (1, 0)
    finally:
        intruder.close()


def test_without_a_receiver_the_last_sticks_are_held_after_rc_override_time(rig):
    clock, make = rig
    sim, gcs = make(rc_override_time=3.0)
    gcs.rc(1600, 1400, 1300, 1550, 65535, 65535, 65535, 65535)
    sim.service()
    clock.t += 2.0
    gcs.rc(1610, 65535, 65535, 65535, 65535, 65535, 65535, 65535)  # refresh ch1 only
    sim.service()
    clock.t += 1.001  # ch2-4 expired; nothing else to read: radio_in stays
    sim.service()
    assert not sim.firmware.has_override(1, clock.t) and sim.firmware.has_override(0, clock.t)
    assert sim.status().channels[:4] == (1610, 1400, 1300, 1550)


def test_with_a_receiver_each_channel_falls_back_to_the_transmitter_after_rc_override_time(rig):
    clock, make = rig
    sticks = {"roll": 1500, "pitch": 1500, "throttle": 1000, "yaw": 1500}
    sim, gcs = make(rc_override_time=3.0, receiver=sticks)
    sim.service()
    assert sim.status().channels[:4] == (1500, 1500, 1000, 1500)
    gcs.rc(1600, 1400, 1300, 1550, 65535, 65535, 65535, 65535)
    sim.service()
    clock.t += 2.0
    gcs.rc(1610, 65535, 65535, 65535, 65535, 65535, 65535, 65535)  # refresh ch1 only
    sim.service()
    clock.t += 0.999  # 2.999 s after the first frame
    sim.service()
    assert sim.status().channels[:4] == (1610, 1400, 1300, 1550)
    clock.t += 0.002  # 3.001 s: ch2-4 back to the transmitter, ch1 (1.001 s old) still held
    sim.service()
    assert sim.status().channels[:4] == (1610, 1500, 1000, 1500)
    clock.t += 2.0
    sim.service()
    assert sim.status().channels[:4] == (1500, 1500, 1000, 1500)


def test_arming_without_rc_is_refused_with_the_firmware_reasons(rig):
    """AP_Arming_Copter: no RC ever seen, throttle below FS_THR_VALUE, throttle above
    RC3_MIN + RC3_DZ, a stick outside its dead zone -- each refused with its text."""
    clock, make = rig
    sim, gcs = make()
    assert arm(sim, gcs) == m2.MAV_RESULT_FAILED
    assert texts(gcs)[-1] == "Arm: RC not found"
    stream(sim, gcs, clock, 0.1, (1500, 1500, 900, 1500, 0, 0, 0, 0))
    assert arm(sim, gcs) == m2.MAV_RESULT_FAILED
    assert texts(gcs)[-1] == "Arm: Throttle below failsafe"
    stream(sim, gcs, clock, 0.1, (1500, 1500, 1131, 1500, 0, 0, 0, 0))
    assert arm(sim, gcs) == m2.MAV_RESULT_FAILED
    assert texts(gcs)[-1] == "Arm: Throttle too high"
    stream(sim, gcs, clock, 0.1, (1500, 1521, 1130, 1479, 0, 0, 0, 0))
    assert arm(sim, gcs) == m2.MAV_RESULT_FAILED
    assert texts(gcs)[-2:] == ["Arm: Pitch (RC2) is not neutral", "Arm: Yaw (RC4) is not neutral"]
    stream(sim, gcs, clock, 0.1, (1520, 1480, 1130, 1500, 0, 0, 0, 0))  # inside RCn_DZ 20
    assert arm(sim, gcs) == m2.MAV_RESULT_ACCEPTED
    assert texts(gcs)[-1] == "Arming motors"
    clock.t += 0.9  # the last override 0.92 s ago
    sim.service()
    gcs.read()
    assert gcs.of("HEARTBEAT")[-1].base_mode & m2.MAV_MODE_FLAG_SAFETY_ARMED
    clock.t += 0.1
    sim.service()
    # a radio failsafe inside the arming delay disarms (should_disarm_on_failsafe)
    assert not sim.armed and sim.failsafe
    assert texts(gcs)[-2:] == ["Radio Failsafe - Disarming", "Disarming motors"]


def test_every_failing_pre_arm_check_is_reported(rig):
    """AP_Arming_Copter::parameter_checks: RC3_MIN must exceed FS_THR_VALUE + 10; the pre-arm
    checks all run, so a vehicle without RC and with RC3_MIN 980 reports both."""
    _clock, make = rig
    sim, gcs = make(params={"RC3_MIN": 980})
    assert arm(sim, gcs) == m2.MAV_RESULT_FAILED
    assert texts(gcs)[-2:] == ["Arm: Check FS_THR_VALUE", "Arm: RC not found"]


def test_forced_arm_skips_the_checks(rig):
    _clock, make = rig
    sim, gcs = make()
    gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989)
    assert ack_of(gcs, sim, m2.MAV_CMD_COMPONENT_ARM_DISARM) == m2.MAV_RESULT_ACCEPTED
    assert sim.armed


def test_no_thrust_until_the_arming_delay_and_the_spool_up_end(rig):
    """ARMING_DELAY_SEC 2 s with the interlock off (SHUT_DOWN), then GROUND_IDLE ->
    SPOOLING_UP over MOT_SPOOL_TIME 0.5 s, then the throttle ramps up at 1/MOT_SPOOL_TIME."""
    clock, make = rig
    sim, gcs = make()
    stream(sim, gcs, clock, 0.5)
    assert arm(sim, gcs) == m2.MAV_RESULT_ACCEPTED
    t_arm = clock.t
    seen = []
    while clock.t < t_arm + 4.0:
        stream(sim, gcs, clock, 0.02, (1500, 1500, 1500, 1500, 0, 0, 0, 0))  # mid-stick
        out = sim.status().output
        seen.append((clock.t - t_arm, out.spool, out.throttle))
    before = [thr for t, _, thr in seen if t < 2.5 - 0.03]
    assert before and max(before) == 0.0
    assert {sp for t, sp, _ in seen if t < 2.0 - 0.03} == {"SHUT_DOWN"}
    first = next(t for t, _, thr in seen if thr > 0.0)
    assert first == pytest.approx(2.5, abs=0.1)  # 50 Hz here, 400 Hz on the vehicle
    # mid-stick gives MOT_THST_HOVER (0.35 default), reached 0.35 * MOT_SPOOL_TIME later
    full = next(t for t, sp, _ in seen if sp == "THROTTLE_UNLIMITED")
    assert full == pytest.approx(2.5 + 0.35 * 0.5, abs=0.1)
    assert seen[-1][2] == pytest.approx(0.35)


def test_no_gcs_disarm_in_flight_unless_forced(rig):
    clock, make = rig
    sim, gcs = make()
    stream(sim, gcs, clock, 0.5)
    assert arm(sim, gcs) == m2.MAV_RESULT_ACCEPTED
    sim.set_state((0.0, 0.0, 0.0), on_ground=False, battery_voltage=12.0)
    stream(sim, gcs, clock, 3.0, (1500, 1500, 1600, 1500, 0, 0, 0, 0))  # took off
    assert not sim.firmware.land_complete
    gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack_of(gcs, sim, m2.MAV_CMD_COMPONENT_ARM_DISARM) == m2.MAV_RESULT_FAILED
    assert sim.armed
    gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert ack_of(gcs, sim, m2.MAV_CMD_COMPONENT_ARM_DISARM) == m2.MAV_RESULT_ACCEPTED
    assert not sim.armed


def fly(sim: SimArduCopter, gcs: Gcs, clock: ManualClock) -> None:
    """Arm on the ground with neutral sticks, take off on throttle up, 3 s airborne."""
    stream(sim, gcs, clock, 0.5)
    assert arm(sim, gcs) == m2.MAV_RESULT_ACCEPTED
    sim.set_state((0.0, 0.0, 0.0), on_ground=False, battery_voltage=12.0, position_ned=(0, 0, -1))
    stream(sim, gcs, clock, 3.0, (1500, 1600, 1600, 1500, 0, 0, 0, 0))  # pitch 100 us back


def test_no_receiver_radio_failsafe_after_rc_fs_timeout_then_land_after_its_pause(rig):
    """radio.cpp read_radio: RC_FS_TIMEOUT (1 s) after the last frame; events.cpp: FS_THR_ENABLE
    1 (RTL) needs a position, so LAND with the 4 s pause; until then the last sticks hold."""
    clock, make = rig
    sim, gcs = make()
    fly(sim, gcs, clock)
    last = clock.t - 0.02
    held = sim.status().output
    assert held.pitch > 0.0 and held.throttle > 0.35  # the last lean and throttle
    clock.t = last + 0.999
    sim.service()
    out = sim.status().output
    assert (sim.mode, sim.failsafe) == ("STABILIZE", False)
    assert (out.pitch, out.throttle) == (held.pitch, held.throttle)  # sticks held
    clock.t = last + 1.0
    sim.service()
    assert (sim.mode, sim.failsafe, sim.armed) == ("LAND", True, True)
    assert texts(gcs)[-2:] == ["Radio Failsafe", "Mode change to RTL failed: requires position"]
    out = sim.status().output
    # ModeLand::nogps_run: no pilot lean in radio failsafe; the pause holds altitude
    assert (out.roll, out.pitch, out.climb_rate) == (0.0, 0.0, 0.0)
    clock.t = last + 1.0 + 3.99
    sim.service()
    assert sim.status().output.climb_rate == 0.0
    clock.t = last + 1.0 + 4.01
    sim.service()
    # the descent starts from rest, shaped as AC_PosControl does (PSC_JERK_Z 5 m/s^3, then
    # WPNAV_ACCEL_Z 1 m/s^2): LAND_SPEED 50 cm/s after 0.6 s
    assert sim.status().output.climb_rate == 0.0
    clock.t += 0.1
    sim.service()
    assert sim.status().output.climb_rate == pytest.approx(-0.025)  # 5 * 0.1^2 / 2
    clock.t += 0.5
    sim.service()
    assert sim.status().output.climb_rate == pytest.approx(-0.5)
    # new overrides clear the failsafe (set_throttle_and_failsafe) but LAND stays
    gcs.rc(*NEUTRAL)
    sim.service()
    assert (sim.mode, sim.failsafe) == ("LAND", False)
    assert texts(gcs)[-1] == "Radio Failsafe Cleared"
    # on the ground: the land detector (1 s at the lower limit), spool down, disarm
    sim.set_state((0.0, 0.0, 0.0), on_ground=True, battery_voltage=12.0)
    for _ in range(60):
        clock.t += 0.02
        sim.service()
    assert sim.armed
    for _ in range(60):
        clock.t += 0.02
        sim.service()
    assert not sim.armed
    assert texts(gcs)[-1] == "Disarming motors"


def test_gcs_land_descends_at_once_and_takes_the_pilots_lean(rig):
    """A LAND the GCS asks for has no pause (only set_mode_land_with_pause sets it) and, with
    the overrides streaming, LAND_REPOSITION lets the sticks lean the vehicle
    (ModeLand::nogps_run): a ground station must stream level sticks while landing."""
    clock, make = rig
    sim, gcs = make()
    fly(sim, gcs, clock)
    gcs.command(m2.MAV_CMD_DO_SET_MODE, m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
    assert ack_of(gcs, sim, m2.MAV_CMD_DO_SET_MODE) == m2.MAV_RESULT_ACCEPTED
    stream(sim, gcs, clock, 0.7, (1500, 1600, 1500, 1500, 0, 0, 0, 0))
    out = sim.status().output
    assert (out.mode, out.climb_rate) == ("LAND", pytest.approx(-0.5))  # shaped: 0.6 s
    assert out.pitch > 0.05  # the stick's lean
    stream(sim, gcs, clock, 0.1, NEUTRAL)
    out = sim.status().output
    assert (out.roll, out.pitch) == (0.0, 0.0)


def test_with_a_receiver_the_sticks_take_over_and_no_failsafe_fires(rig):
    clock, make = rig
    sticks = {"roll": 1500, "pitch": 1500, "throttle": 1000, "yaw": 1500}
    sim, gcs = make(receiver=sticks)
    fly(sim, gcs, clock)
    last = clock.t - 0.02
    clock.t = last + 2.99
    sim.service()
    assert sim.status().output.throttle > 0.35  # the override still holds
    clock.t = last + 3.01  # RC_OVERRIDE_TIME 3 s: the transmitter's throttle-low sticks
    sim.service()
    out = sim.status().output
    assert (sim.mode, sim.failsafe, sim.armed) == ("STABILIZE", False, True)
    assert sim.status().channels[:4] == (1500, 1500, 1000, 1500)
    assert (out.pitch, out.throttle) == (0.0, 0.0)  # falls
    clock.t += 20.0
    sim.service()
    assert not sim.failsafe


def test_fs_thr_enable_zero_never_fails_safe(rig):
    clock, make = rig
    sim, gcs = make(params={"FS_THR_ENABLE": 0})
    assert arm(sim, gcs) == m2.MAV_RESULT_ACCEPTED  # the RC checks are off with it
    fly(sim, gcs, clock)
    clock.t += 10.0
    sim.service()
    assert (sim.mode, sim.failsafe, sim.armed) == ("STABILIZE", False, True)


def test_disarm_delay_disarms_a_landed_vehicle_with_the_throttle_down(rig):
    clock, make = rig
    sim, gcs = make()
    stream(sim, gcs, clock, 0.5)
    assert arm(sim, gcs) == m2.MAV_RESULT_ACCEPTED
    t_arm = clock.t
    while sim.armed and clock.t < t_arm + 15.0:
        stream(sim, gcs, clock, 0.1)
    assert clock.t - t_arm == pytest.approx(10.0, abs=0.15)  # DISARM_DELAY 10 s
    assert texts(gcs)[-1] == "Disarming motors"


def test_parameter_protocol_lists_reads_and_sets(rig):
    """GCS_Param.cpp: PARAM_REQUEST_LIST streams every PARAM_VALUE (count, index), READ by
    name or index, SET stores (integers truncated) and answers with the stored value."""
    from sitl.model.arducopter_params import FIRMWARE_DEFAULTS

    clock, make = rig
    sim, gcs = make(params={"MOT_THST_HOVER": 0.5})
    gcs.mav.param_request_list_send(1, 1)
    for _ in range(10):
        clock.t += 0.01
        sim.service()
    gcs.read()
    values = {p.param_id: p for p in gcs.of("PARAM_VALUE")}
    assert len(values) == len(FIRMWARE_DEFAULTS) == values["ANGLE_MAX"].param_count
    assert sorted(p.param_index for p in values.values()) == list(range(len(values)))
    assert values["MOT_THST_HOVER"].param_value == pytest.approx(0.5)
    assert values["MOT_THST_HOVER"].param_type == m2.MAV_PARAM_TYPE_REAL32
    assert values["ANGLE_MAX"].param_value == 3000.0
    assert values["ANGLE_MAX"].param_type == m2.MAV_PARAM_TYPE_INT16
    assert values["RC3_DZ"].param_value == 30.0 and values["RC1_DZ"].param_value == 20.0
    assert values["FS_THR_ENABLE"].param_value == 1.0
    assert values["SYSID_THISMAV"].param_value == 1.0
    gcs.got.clear()
    gcs.mav.param_request_read_send(1, 1, b"RC_OVERRIDE_TIME", -1)
    gcs.mav.param_request_read_send(1, 1, b"", values["DISARM_DELAY"].param_index)
    gcs.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    gcs.mav.param_set_send(1, 1, b"ANGLE_MAX", 4500.7, m2.MAV_PARAM_TYPE_INT16)
    gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, m2.MAV_PARAM_TYPE_REAL32)
    sim.service()
    gcs.read()
    got = [(p.param_id, p.param_value) for p in gcs.of("PARAM_VALUE")]
    assert got == [("RC_OVERRIDE_TIME", 3.0), ("DISARM_DELAY", 10.0), ("ANGLE_MAX", 4500.0)]
    assert sim.firmware.output().compensation == 1.0
    assert math.degrees(sim.firmware.model.angle_max) == pytest.approx(45.0)


def test_modes_by_command_and_by_set_mode(rig):
    _clock, make = rig
    sim, gcs = make()
    gcs.command(m2.MAV_CMD_DO_SET_MODE, m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
    assert ack_of(gcs, sim, m2.MAV_CMD_DO_SET_MODE) == m2.MAV_RESULT_ACCEPTED
    assert sim.mode == "LAND"
    gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack_of(gcs, sim, m2.MAV_CMD_COMPONENT_ARM_DISARM) == m2.MAV_RESULT_FAILED
    assert gcs.of("STATUSTEXT")[-1].text == "Arm: LAND mode not armable"
    gcs.mav.set_mode_send(1, m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)
    sim.service()
    assert sim.mode == "STABILIZE"
    gcs.command(m2.MAV_CMD_DO_SET_MODE, m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)  # LOITER
    assert ack_of(gcs, sim, m2.MAV_CMD_DO_SET_MODE) == m2.MAV_RESULT_FAILED


def test_streams_follow_set_message_interval_and_request_data_stream(rig):
    clock, make = rig
    sim, gcs = make()
    gcs.mav.request_data_stream_send(1, 1, m2.MAV_DATA_STREAM_ALL, 0, 0)
    gcs.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, m2.MAVLINK_MSG_ID_ATTITUDE, 100_000)
    assert ack_of(gcs, sim, m2.MAV_CMD_SET_MESSAGE_INTERVAL) == m2.MAV_RESULT_ACCEPTED
    gcs.mav.request_data_stream_send(1, 1, m2.MAV_DATA_STREAM_EXTENDED_STATUS, 2, 1)
    sim.set_state((0.1, -0.2, 0.3), on_ground=True, battery_voltage=11.734)
    sim.service()
    assert sim.stream_intervals == {
        "SYS_STATUS": 0.5,
        "ATTITUDE": pytest.approx(0.1),
        "RC_CHANNELS": 0.0,
        "LOCAL_POSITION_NED": 0.0,
    }
    gcs.read()
    gcs.got.clear()
    for _ in range(500):  # 5 s in 10 ms service ticks
        clock.t += 0.01
        sim.service()
    gcs.read()
    counts = {k: len(gcs.of(k)) for k in ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "RC_CHANNELS")}
    assert counts == {"HEARTBEAT": 5, "SYS_STATUS": 10, "ATTITUDE": 50, "RC_CHANNELS": 0}
    assert gcs.of("SYS_STATUS")[-1].voltage_battery == 11734
    att = gcs.of("ATTITUDE")[-1]
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.2, 0.3), abs=1e-6)


def test_signing_rejects_unsigned_and_wrong_keys_and_accepts_the_right_one(rig):
    clock, make = rig
    sim, signed = make(signing_key=KEY)
    unsigned = Gcs(sim.address[1])
    # another link id: pymavlink's check_signature records a stream's timestamp before it
    # verifies the signature, so a forged frame on the same stream would lock it out
    wrong = Gcs(sim.address[1], key=bytes(32), link_id=2)
    try:
        unsigned.rc(1600, 1600, 1000, 1600, 0, 0, 0, 0)
        wrong.rc(1700, 1700, 1000, 1700, 0, 0, 0, 0)
        sim.service()
        assert sim.status().channels[:4] == (0, 0, 0, 0)
        c = sim.counters()
        assert (c.unsigned_rejected, c.bad_signature_rejected, c.rc_overrides) == (1, 1, 0)
        signed.rc(1450, 1550, 1000, 1500, 0, 0, 0, 0)
        sim.service()
        assert sim.status().channels[:4] == (1450, 1550, 1000, 1500)
        assert sim.counters().rc_overrides == 1
        clock.t += 1.0
        sim.service()
        signed.read()
        hb = signed.of("HEARTBEAT")[-1]
        assert hb.get_signed() and len(hb.get_msgbuf()) == 34  # 21 B + 13 B signature
    finally:
        unsigned.close()
        wrong.close()


@pytest.mark.parametrize(("roll", "pitch", "heading"), [(0.2, 0.0, 0.0), (0.1, 0.25, 1.0)])
def test_attitude_is_reported_in_arducopter_ned(roll, pitch, heading):
    # thrust_direction's NED roll/pitch targets at an ENU heading must come back out
    R = rotation_zyx(roll, -pitch, heading)  # FLU body to ENU world
    assert R[:, 2] == pytest.approx(thrust_direction(roll, pitch, heading))
    r, p, y = ned_euler(quat_from_axes_xz(tuple(R[:, 0]), tuple(R[:, 2])))
    assert (r, p, y) == pytest.approx((roll, pitch, math.pi / 2 - heading))


def test_python_m_sitl_fits_the_receiver_the_config_gives():
    """`sim.vehicles.0.receiver` fits uav1 with a transmitter (throttle low): it arms with no
    override at all; uav2 has none and refuses ("Arm: RC not found")."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    args = [sys.executable, "-m", "sitl", "--qtm-port", "0", "--duration", "20"]
    args += ["--set", "vehicles.0.link=udpout:127.0.0.1:0"]
    args += ["--set", "vehicles.1.link=udpout:127.0.0.1:0"]
    args += ["--set", "sim.vehicles.0.receiver={throttle: 1000}"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True, env=env, cwd=REPO)
    gcs: list[Gcs] = []
    try:
        proc.stdout.readline()  # the endpoints as JSON, then in words
        lines = [proc.stdout.readline() for _ in range(2)]
        assert "), receiver" in lines[0] and "), no receiver" in lines[1], lines
        ports = [int(re.search(r"udp 127\.0\.0\.1:(\d+)", line).group(1)) for line in lines]
        gcs = [Gcs(p) for p in ports]
        for k, g in enumerate(gcs, start=1):
            g.mav.command_long_send(k, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not all(g.of("COMMAND_ACK") for g in gcs):
            for g in gcs:
                g.read()
            time.sleep(0.01)
        results = [[a.result for a in g.of("COMMAND_ACK")] for g in gcs]
        assert results == [[m2.MAV_RESULT_ACCEPTED], [m2.MAV_RESULT_FAILED]]
        assert "Arm: RC not found" in [t.text for t in gcs[1].of("STATUSTEXT")]
    finally:
        for g in gcs:
            g.close()
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.slow
def test_python_m_sitl_serves_two_vehicles_that_fly_with_overrides():
    """`python -m sitl` (paper config, elastic world on the floor): a plain pymavlink script
    is refused an arm without RC ("Arm: RC not found"), streams throttle-low overrides, arms
    both vehicles and, once the arming delay and the spool-up are over, climbs with the
    throttle up; LOCAL_POSITION_NED shows them on the floor (rest height 0.1 m) for the
    first 2.3 s of full-up throttle and more than 0.4 m up 4 s later."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    args = [sys.executable, "-m", "sitl", "--qtm-port", "0"]
    args += ["--set", "vehicles.0.link=udpout:127.0.0.1:0"]
    args += ["--set", "vehicles.1.link=udpout:127.0.0.1:0"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True, env=env, cwd=REPO)
    try:
        endpoints = json.loads(proc.stdout.readline())  # the first line: the endpoints
        ports = [endpoints["vehicles"][name]["port"] for name in ("uav1", "uav2")]
        assert endpoints["qtm"]["port"] > 0 and endpoints["signing"] is False
        assert proc.stdout.readline().startswith("uav1: sysid 1 MAVLink2 udp 127.0.0.1:")
        gcs = [Gcs(p) for p in ports]

        def acks(g: Gcs) -> list[int]:
            return [a.result for a in g.of("COMMAND_ACK") if a.command == 400]

        def wait_acks(n: int, throttle: int | None) -> None:
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline and not all(len(acks(g)) >= n for g in gcs):
                for k, g in enumerate(gcs, start=1):
                    if throttle is not None:
                        g.mav.rc_channels_override_send(
                            k, 1, 1500, 1500, throttle, 1500, 0, 0, 0, 0
                        )
                    g.read()
                time.sleep(0.02)

        def fly(seconds: float, throttle: int) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                for k, g in enumerate(gcs, start=1):
                    g.mav.rc_channels_override_send(k, 1, 1500, 1500, throttle, 1500, 0, 0, 0, 0)
                    g.read()
                time.sleep(0.02)

        for k, g in enumerate(gcs, start=1):
            g.mav.srcSystem = 255
            g.mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            g.mav.command_long_send(
                k, 1, m2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000, 0, 0, 0, 0, 0,
            )  # fmt: skip
            g.mav.command_long_send(k, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        wait_acks(1, None)
        for g in gcs:
            assert acks(g) == [m2.MAV_RESULT_FAILED]
            assert "Arm: RC not found" in [t.text for t in g.of("STATUSTEXT")]
        fly(0.5, 1100)
        for k, g in enumerate(gcs, start=1):
            g.mav.command_long_send(k, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        wait_acks(2, 1100)
        for g in gcs:
            assert acks(g) == [m2.MAV_RESULT_FAILED, m2.MAV_RESULT_ACCEPTED]
        for g in gcs:
            g.got.clear()
        fly(2.3, 1750)  # throttle up at once: ARMING_DELAY_SEC 2 s, then the spool-up
        still = [-min(p.z for p in g.of("LOCAL_POSITION_NED")) for g in gcs]
        assert all(h < 0.11 for h in still), still  # not a millimetre of lift
        fly(4.0, 1750)
        heights = [-min(p.z for p in g.of("LOCAL_POSITION_NED")) for g in gcs]
        assert all(h > 0.4 for h in heights), heights
        for g in gcs:
            g.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.slow
def test_realtime_world_climbs_then_lands_and_disarms_when_the_stream_stops():
    """The runner of `python -m sitl`, stepped without pacing on the vehicles' clock: neutral
    throttle-low overrides, arm, throttle up lifts both vehicles and the bar, the last second
    leans them forward; RC_FS_TIMEOUT 1 s after the last override the radio failsafe switches
    to LAND, which holds the altitude for its 4 s pause with level attitude and no
    horizontal damping (the drift goes on), then descends at LAND_SPEED 0.5 m/s, and the
    vehicles disarm on the floor."""
    from sitl.config import load_world_config
    from sitl.world.realtime import RealtimeWorld

    cfg = load_world_config(None)
    holder: list[RealtimeWorld] = []
    clock = lambda: holder[0].t if holder else 0.0  # noqa: E731
    sims = [SimArduCopter(k, ("127.0.0.1", 0), clock=clock, params=cfg.sim.vehicles[k - 1].params)
            for k in (1, 2)]  # fmt: skip
    world = RealtimeWorld(cfg, sims)
    holder.append(world)
    gcs = [Gcs(s.address[1]) for s in sims]

    def step() -> None:
        for s in sims:
            s.service()
        world.advance()

    def rc(pitch: int, throttle: int) -> None:
        for k, g in enumerate(gcs, start=1):
            g.mav.rc_channels_override_send(k, 1, 1500, pitch, throttle, 1500, 0, 0, 0, 0)

    try:
        assert world.state.p_robots[:, 2] == pytest.approx([0.1, 0.1], abs=1e-3)
        n = 0
        while world.t < 0.5:
            if n % 10 == 0:
                rc(1500, 1100)
            step()
            n += 1
        for k, g in enumerate(gcs, start=1):
            g.mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            g.mav.command_long_send(k, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        step()
        assert all(s.armed for s in sims)
        t_arm, last = world.t, 0.0
        while world.t < 7.0:  # 50 Hz: climb, then near hover, the last second pitched forward
            if n % 10 == 0:
                rc(1500 if world.t < 6.0 else 1450, 1560 if world.t < t_arm + 2.9 else 1490)
                last = world.t
            if world.t < t_arm + 2.5:  # ARMING_DELAY_SEC + MOT_SPOOL_TIME: no thrust at all
                assert world.state.p_robots[:, 2] == pytest.approx([0.1, 0.1], abs=2e-3)
            step()
            n += 1
        while world.t < last + 1.0 - 0.003:
            step()
        assert all(s.mode == "STABILIZE" and not s.failsafe for s in sims)
        while world.t < last + 1.0 + 0.003:
            step()
        assert all(s.mode == "LAND" and s.failsafe for s in sims)
        z0 = world.state.p_robots[:, 2].copy()
        v0 = float(np.linalg.norm(world.state.v_robots[:, :2], axis=1).min())
        while world.t < last + 1.0 + 3.9:  # the pause: altitude held, the drift goes on
            step()
        assert world.state.p_robots[:, 2] == pytest.approx(z0, abs=0.15)
        assert v0 > 0.3
        assert float(np.linalg.norm(world.state.v_robots[:, :2], axis=1).min()) > 0.3 * v0
        top, t_top, touchdown = float(world.state.p_robots[:, 2].min()), world.t, None
        while world.t < 40.0 and any(s.armed for s in sims):
            step()
            if touchdown is None and float(world.state.p_robots[:, 2].min()) < 0.12:
                touchdown = world.t
        assert top > 1.0
        # mean descent from the pause's end to touchdown: LAND_SPEED 0.5 m/s (the bar's
        # touchdown and the slack cables perturb it on the way)
        assert (top - 0.1) / (touchdown - t_top) == pytest.approx(0.5, abs=0.08)
        assert not any(s.armed for s in sims)
        assert world.state.p_robots[:, 2] == pytest.approx([0.1, 0.1], abs=0.02)
    finally:
        for g in gcs:
            g.close()
        for s in sims:
            s.close()


def test_the_heartbeat_interval_is_set_like_a_streams(rig):
    """GCS_MAVLINK::set_ap_message_interval keeps HEARTBEAT among its deferred messages: a
    SET_MESSAGE_INTERVAL sets its rate (the ground station asks 4 Hz), 0 the default 1 s."""
    clock, make = rig
    sim, gcs = make()
    gcs.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, m2.MAVLINK_MSG_ID_HEARTBEAT, 250_000)
    assert ack_of(gcs, sim, m2.MAV_CMD_SET_MESSAGE_INTERVAL) == m2.MAV_RESULT_ACCEPTED
    gcs.got.clear()
    for _ in range(500):  # 5 s
        clock.t += 0.01
        sim.service()
    gcs.read()
    assert len(gcs.of("HEARTBEAT")) == 20
    gcs.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, m2.MAVLINK_MSG_ID_HEARTBEAT, 0)
    ack_of(gcs, sim, m2.MAV_CMD_SET_MESSAGE_INTERVAL)
    gcs.got.clear()
    for _ in range(500):
        clock.t += 0.01
        sim.service()
    gcs.read()
    assert len(gcs.of("HEARTBEAT")) == 5


def test_the_gcs_is_seen_by_its_heartbeats_from_sysid_mygcs_only(rig):
    """GCS_Common.cpp handle_heartbeat: only SYSID_MYGCS's HEARTBEAT counts as the GCS seen.
    FS_GCS_ENABLE 5 with a receiver (the overrides stopping are no radio failsafe): our 1 Hz
    heartbeat keeps the GCS failsafe off; another sysid's does not."""
    clock, make = rig
    sim, gcs = make(params={"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 2}, receiver={
        "roll": 1500, "pitch": 1500, "throttle": 1500, "yaw": 1500})  # fmt: skip
    fly(sim, gcs, clock)
    other = Gcs(sim.address[1], sysid=254)
    try:
        for _ in range(400):  # 8 s of our heartbeat at 1 Hz, no overrides
            if round(clock.t * 100) % 100 == 0:
                gcs.mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            clock.t += 0.02
            sim.service()
        assert not sim.firmware.failsafe_gcs and sim.mode == "STABILIZE"
        for _ in range(150):  # 3 s of someone else's
            other.mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            clock.t += 0.02
            sim.service()
        assert sim.firmware.failsafe_gcs and sim.mode == "LAND"
        # (the vehicle answers the last peer that spoke: the other one now)
        assert "GCS Failsafe" in texts(other)
        assert other.of("HEARTBEAT")[-1].system_status == m2.MAV_STATE_CRITICAL
    finally:
        other.close()


def test_faults_uplink_cut_pilot_mode_switch_and_battery_sag(rig):
    """The fault controls a test drives (sitl.__main__.FaultControl): an uplink cut (the
    vehicle hears nothing, its telemetry still goes out: the radio failsafe after
    RC_FS_TIMEOUT), a safety pilot's mode switch, a battery sag in SYS_STATUS (the
    firmware's 10 Hz reading)."""
    from sitl.__main__ import FaultControl

    clock, make = rig
    sim, gcs = make()
    control = FaultControl([sim], clock=clock)
    fly(sim, gcs, clock)
    assert control.handle("link uav1 uplink down") == "link uav1 uplink down"
    gcs.got.clear()
    stream(sim, gcs, clock, 1.1, (1500, 1500, 1600, 1500, 0, 0, 0, 0))
    assert (sim.mode, sim.failsafe) == ("LAND", True)  # the overrides were not heard
    assert "Radio Failsafe" in texts(gcs) and gcs.of("HEARTBEAT") and gcs.of("ATTITUDE")
    assert control.handle("link uav1 uplink up") == "link uav1 uplink up"
    assert control.handle("mode uav1 STABILIZE") == "uav1 mode switch to STABILIZE"
    stream(sim, gcs, clock, 0.1, (1500, 1500, 1600, 1500, 0, 0, 0, 0))
    assert sim.mode == "STABILIZE" and not sim.failsafe
    assert control.handle("mode uav1 LOITER").startswith("mode 'LOITER': the simulated vehicle")
    assert control.handle("battery uav1 9.6 0.5") == "battery uav1 reads 9.6 V for 0.5 s"
    assert control.handle("battery uav1 nan 1").startswith("battery NAME VOLTS SECONDS")
    gcs.got.clear()
    for _ in range(100):  # 2 s, SYS_STATUS at 1 Hz
        sim.set_state((0.0, 0.0, 0.0), on_ground=False, battery_voltage=12.0)
        gcs.rc(1500, 1500, 1600, 1500, 0, 0, 0, 0)
        clock.t += 0.02
        sim.service()
    gcs.read()
    volts = [m.voltage_battery for m in gcs.of("SYS_STATUS")]
    assert volts and min(volts) >= 9600 and volts[-1] == 12000
    assert sim.firmware.battery_voltage == pytest.approx(12.0)
