"""Forwarding to a second station (groundstation/flight/forward.py) on loopback sockets: the
vehicle's bytes relayed as received, the station's reads passed, its commands refused and
counted by name, malformed datagrams counted and dropped, the options' checks."""

from __future__ import annotations

import argparse
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from groundstation.config import load_config
from groundstation.flight.command import ForwardOptionError, forward_options
from groundstation.flight.forward import Forwarder, ForwardSpec, check_allow, parse_forward
from groundstation.flight.links import MavlinkVehicleLink
from sitl.wire.mavlink_vehicle import SimArduCopter


def _station(sysid: int = 254) -> tuple[socket.socket, mavlink2.MAVLink]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    return sock, mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)


def _wait(cond, timeout: float = 2.0) -> None:
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.005)


def test_parse_forward_accepts_udpout_and_udpin_and_says_why_not() -> None:
    assert parse_forward("uav1=udpout:127.0.0.1:14550") == ForwardSpec(
        "uav1", "udpout", "127.0.0.1", 14550
    )
    assert parse_forward("uav2=udpin:0.0.0.0:14551").url == "udpin:0.0.0.0:14551"
    cases = {
        "udpout:127.0.0.1:14550": "expected VEHICLE=",
        "uav1=tcp:127.0.0.1:5760": "only udpout and udpin",
        "uav1=udpout:127.0.0.1:x": "not a number",
        "uav1=udpout:127.0.0.1:70000": "outside 1..65535",
        "uav1=udpout::14550": "expected udpout:HOST:PORT",
    }
    for text, reason in cases.items():
        with pytest.raises(ValueError, match=reason):
            parse_forward(text)


def test_allow_names_are_messages_or_commands() -> None:
    assert check_allow("PARAM_SET") == "PARAM_SET"
    assert check_allow("MAV_CMD_COMPONENT_ARM_DISARM") == "MAV_CMD_COMPONENT_ARM_DISARM"
    for bad in ("PARAM_SETT", "MAV_CMD_FLY_AWAY"):
        with pytest.raises(ValueError, match="no MAV"):
            check_allow(bad)


def test_forward_options_name_the_option_and_the_reason() -> None:
    config = load_config()

    def opts(forward=(), allow=()):
        return forward_options(
            argparse.Namespace(forward=list(forward), forward_allow=list(allow)), config
        )

    specs, allow = opts(["uav1=udpout:127.0.0.1:14550", "uav1=udpout:127.0.0.1:14560"])
    assert [s.port for s in specs] == [14550, 14560] and allow == []
    with pytest.raises(ForwardOptionError) as err:
        opts(["uav3=udpout:127.0.0.1:14550"])
    assert str(err.value) == (
        "--forward uav3=udpout:127.0.0.1:14550: no vehicle 'uav3' in the config (uav1, uav2)"
    )
    with pytest.raises(ForwardOptionError, match=r"^--forward-allow ARM: .ARM. is no MAVLink"):
        opts(["uav1=udpout:127.0.0.1:14550"], ["ARM"])
    with pytest.raises(ForwardOptionError, match="no --forward to allow it on"):
        opts((), ["PARAM_SET"])


def test_relay_and_filter_over_loopback() -> None:
    """The vehicle's bytes reach the station unchanged (its sysid); the station's heartbeat and
    parameter reads pass; its overrides, arming, mode changes and parameter writes are refused
    and counted by name; a malformed or truncated datagram is counted and dropped."""
    station, smav = _station()
    passed: list[mavlink2.MAVLink_message] = []
    fwd = Forwarder(
        [ForwardSpec("uav1", "udpout", "127.0.0.1", station.getsockname()[1])], passed.append
    )
    try:
        vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = vehicle.heartbeat_encode(2, 3, 81, 0, 4).pack(vehicle)
        fwd.relay(bytearray(hb))
        data, ours = station.recvfrom(4096)
        assert data == hb
        out = [
            smav.heartbeat_encode(6, 8, 0, 0, 4),
            smav.param_request_list_encode(1, 1),
            smav.param_request_read_encode(1, 1, b"ATC_ANG_RLL_P", -1),
            smav.command_long_encode(1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 1, *[0] * 6),
            smav.request_data_stream_encode(1, 1, 0, 4, 1),
            smav.rc_channels_override_encode(1, 1, *([1000] * 8)),
            smav.command_long_encode(
                1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            ),
            smav.command_int_encode(
                1, 1, 0, mavlink2.MAV_CMD_DO_SET_MODE, 0, 0, 1, 9, 0, 0, 0, 0, 0
            ),
            smav.set_mode_encode(1, 1, 9),
            smav.param_set_encode(1, 1, b"ARMING_CHECK", 0.0, 9),
            smav.request_data_stream_encode(1, 1, 0, 0, 0),
        ]
        for m in out:
            station.sendto(m.pack(smav), ours)
        station.sendto(b"\xfd\x09garbage", ours)  # truncated MAVLink 2 frame
        station.sendto(b"\x00" * 40, ours)  # no frame at all
        _wait(lambda: (fwd.poll(), fwd.received + fwd.malformed)[1] >= len(out) + 2)
        assert [m.get_type() for m in passed] == [
            "HEARTBEAT",
            "PARAM_REQUEST_LIST",
            "PARAM_REQUEST_READ",
            "COMMAND_LONG",
            "REQUEST_DATA_STREAM",
        ]
        assert all(m.get_srcSystem() == 254 for m in passed)
        c = fwd.counters()
        assert c["refused"] == {
            "RC_CHANNELS_OVERRIDE": 1,
            "MAV_CMD_COMPONENT_ARM_DISARM": 1,
            "MAV_CMD_DO_SET_MODE": 1,
            "SET_MODE": 1,
            "PARAM_SET": 1,
            "REQUEST_DATA_STREAM": 1,
        }
        assert (c["sent"], c["received"], c["passed"], c["malformed"]) == (1, 11, 5, 2)
        # a datagram from another address than the station's: counted, never parsed
        other, _ = _station()
        other.sendto(out[5].pack(smav), ours)
        _wait(lambda: (fwd.poll(), fwd.foreign)[1] >= 1)
        assert fwd.foreign == 1 and fwd.received == 11
        other.close()
    finally:
        fwd.close()
        station.close()


def test_an_allowed_name_passes() -> None:
    station, smav = _station()
    passed: list[mavlink2.MAVLink_message] = []
    port = station.getsockname()[1]
    fwd = Forwarder(
        [ForwardSpec("uav1", "udpout", "127.0.0.1", port)],
        passed.append,
        allow=["PARAM_SET", "MAV_CMD_COMPONENT_ARM_DISARM"],
    )
    try:
        fwd.relay(b"\xfe")  # the station learns our port from any datagram
        _, ours = station.recvfrom(16)
        arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
        for m in (
            smav.param_set_encode(1, 1, b"ARMING_CHECK", 0.0, 9),
            smav.command_long_encode(1, 1, arm, 0, 1, 0, 0, 0, 0, 0, 0),
            smav.rc_channels_override_encode(1, 1, *([1000] * 8)),
        ):
            station.sendto(m.pack(smav), ours)
        _wait(lambda: (fwd.poll(), fwd.received)[1] >= 3)
        assert [m.get_type() for m in passed] == ["PARAM_SET", "COMMAND_LONG"]
        assert fwd.refused == {"RC_CHANNELS_OVERRIDE": 1}
    finally:
        fwd.close()
        station.close()


def test_udpin_answers_the_station_that_spoke() -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    fwd = Forwarder([ForwardSpec("uav1", "udpin", "127.0.0.1", port)], lambda m: None)
    station, smav = _station()
    try:
        fwd.relay(b"\xfe")  # nobody spoke yet: nothing sent
        assert fwd.sent == 0
        station.sendto(smav.heartbeat_encode(6, 8, 0, 0, 4).pack(smav), ("127.0.0.1", port))
        _wait(lambda: (fwd.poll(), fwd.received)[1] >= 1)
        fwd.relay(b"\xfe\x01")
        assert station.recvfrom(16)[0] == b"\xfe\x01"
    finally:
        fwd.close()
        station.close()


def test_a_port_that_cannot_open_names_the_forward() -> None:
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    port = taken.getsockname()[1]
    try:
        with pytest.raises(OSError, match=rf"^--forward uav1=udpin:127.0.0.1:{port}: "):
            Forwarder([ForwardSpec("uav1", "udpin", "127.0.0.1", port)], lambda m: None)
    finally:
        taken.close()


@pytest.mark.parametrize("signed", [False, True])
def test_a_link_relays_its_vehicle_and_passes_on_reads(signed, tmp_path) -> None:
    """On a real link to a simulated vehicle: the vehicle's heartbeat reaches the station with
    the vehicle's sysid, the station's PARAM_REQUEST_READ reaches the vehicle (as received, or
    re-packed and signed when the link signs: the vehicle drops unsigned messages then) and
    its answer comes back; the station's arm command never reaches it."""
    key = bytes(range(32))
    sim = SimArduCopter(1, ("127.0.0.1", 0), signing_key=key if signed else None)
    key_file = tmp_path / "key"
    key_file.write_bytes(key)
    link = MavlinkVehicleLink(
        f"udpout:127.0.0.1:{sim.address[1]}", 1, signing_key_file=key_file if signed else None
    )
    station, smav = _station()
    link.attach_forwarder(
        Forwarder(
            [ForwardSpec("uav1", "udpout", "127.0.0.1", station.getsockname()[1])], link.pass_on
        )
    )
    station.settimeout(0.01)
    got: list[mavlink2.MAVLink_message] = []
    request, attitude = mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_ATTITUDE

    def step() -> None:
        sim.service()
        link.send_heartbeat_if_due()
        link.poll()
        try:
            data, ours = station.recvfrom(4096)
        except TimeoutError:
            return
        got.extend(smav.parse_buffer(data) or [])
        if not any(m.get_type() == "PARAM_VALUE" for m in got):
            arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
            station.sendto(smav.command_long_encode(1, 1, arm, 0, 1, *[0] * 6).pack(smav), ours)
            read = smav.param_request_read_encode(1, 1, b"SYSID_MYGCS", -1)
            station.sendto(read.pack(smav), ours)
            ask = smav.command_long_encode(1, 1, request, 0, attitude, *[0] * 6)
            station.sendto(ask.pack(smav), ours)

    try:
        wanted = {"HEARTBEAT", "PARAM_VALUE", "COMMAND_ACK"}
        _wait(lambda: (step(), wanted <= {m.get_type() for m in got})[1], 5)
        types = {m.get_type() for m in got}
        assert wanted <= types, types
        assert {m.get_srcSystem() for m in got} == {1}
        acks = {m.command for m in got if m.get_type() == "COMMAND_ACK"}
        assert acks == {request} and not sim.armed  # the request passed, the arm did not
        # the station's ack is the station's: the link's own command waits never see it
        assert (link.ack(request) is None) is not signed
        c = link.forward_counters()
        assert c is not None and c["refused"]["MAV_CMD_COMPONENT_ARM_DISARM"] >= 1
        counters = sim.counters()
        assert counters.other_sysid_commands == 0
        # as received: the vehicle saw the station's sysid; signed: ours (re-packed)
        assert (counters.other_sysid > 0) is not signed
    finally:
        link.close()
        sim.close()
        station.close()
