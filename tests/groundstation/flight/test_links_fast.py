"""The link's fast paths over real loopback sockets: `send_rc` through its
RC_CHANNELS_OVERRIDE frames (sitl.protocol.frames) sends the bytes pymavlink's own encoder
makes (plain and signed), refuses what it refused before, `health()` is the LinkHealth
dataclass, and `LinkSink` drains exactly the links with telemetry queued."""

from __future__ import annotations

import dataclasses
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from groundstation.flight.ends import LinkSink
from groundstation.flight.links import LinkHealth, MavlinkVehicleLink
from groundstation.signals import RcCommand

KEY = bytes(range(3, 35))
LEVEL = (1500, 1500, 1400, 1500) + (65535,) * 4 + (0,) * 10


class _Peer:
    """The vehicle's end: a UDP socket the link sends to."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.addr: tuple[str, int] | None = None

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.sock.getsockname()[1]}"

    def recv(self) -> bytes:
        data, self.addr = self.sock.recvfrom(1024)
        return data

    def close(self) -> None:
        self.sock.close()


def _reference(frame: bytes, channels: tuple[int, ...], signed: bool) -> bytes:
    """pymavlink's own encode + pack of the override, at the frame's sequence number and (when
    signed) signing timestamp."""
    ref = m2.MAVLink(None, srcSystem=255, srcComponent=m2.MAV_COMP_ID_MISSIONPLANNER)
    ref.seq = frame[4]
    if signed:
        ref.signing.secret_key = KEY
        ref.signing.sign_outgoing = True
        ref.signing.link_id = frame[-13]
        ref.signing.timestamp = int.from_bytes(frame[-12:-6], "little")
    ch = list(channels) + [65535] * max(8 - len(channels), 0)
    return bytes(ref.rc_channels_override_encode(1, 1, *ch).pack(ref))


def _override(peer: _Peer) -> m2.MAVLink_rc_channels_override_message:
    """The next RC_CHANNELS_OVERRIDE the peer receives (heartbeats in between skipped)."""
    for _ in range(5):
        got = m2.MAVLink(None).decode(bytearray(peer.recv()))
        if got.get_type() == "RC_CHANNELS_OVERRIDE":
            return got
    raise AssertionError("no RC_CHANNELS_OVERRIDE")


@pytest.mark.parametrize("signed", [False, True])
def test_send_rc_sends_what_pymavlink_encodes(tmp_path: Path, signed: bool) -> None:
    key_file = None
    if signed:
        key_file = tmp_path / "key"
        key_file.write_bytes(KEY)
    peer = _Peer()
    link = MavlinkVehicleLink(peer.url, 1, signing_key_file=key_file)
    overrides = [
        LEVEL,
        LEVEL,  # the same again (the message is not set again)
        (1600, 1400, 1200, 1500) + (65535,) * 4 + (0,) * 10,
        (1500, 1500, 1100, 1500),  # fewer than 8: 5-8 leave alone
        (1000,) * 8 + (1500, 0, 65535, 2000) + (0,) * 6,  # aux channels set
        (1500,) * 12,  # 13-18 absent: ignored
        LEVEL,  # back to 18 with aux 0: the earlier aux values are gone
        tuple(float(v) for v in LEVEL[:8]),  # numbers that are not ints
    ]
    try:
        for ch in overrides * 40:  # every sequence number, wrapping at 256
            link.send_rc(ch)
            frame = peer.recv()
            assert frame == _reference(frame, tuple(int(v) for v in ch), signed)
            assert (frame[2] & m2.MAVLINK_IFLAG_SIGNED != 0) is signed
        link.release_rc()  # pymavlink's own path, in the same sequence
        release = peer.recv()
        assert release == _reference(release, (0,) * 8 + (65534,) * 10, signed)
    finally:
        link.close()
        peer.close()


def test_send_rc_refuses_release_values_and_keeps_the_last_override() -> None:
    peer = _Peer()
    link = MavlinkVehicleLink(peer.url, 1, name="uav2")
    try:
        link.send_rc(LEVEL)
        peer.recv()
        bad = {
            (1500,) * 19: "uav2: 19 RC channels, at most 18",
            (1500, 0, 1500): "uav2: RC channel 2 value 0 (use release_rc)",
            (1500,) * 8 + (0, 65534): "uav2: RC channel 10 value 65534 (use release_rc)",
            (1500, 1500, 65536): "uav2: RC channel 3 value 65536 (use release_rc)",
            (1500,) * 9 + (-1,): "uav2: RC channel 10 value -1 (use release_rc)",
        }
        for ch, message in bad.items():
            with pytest.raises(ValueError) as e:
                link.send_rc(ch)
            assert str(e.value) == message
        peer.sock.settimeout(0.05)
        with pytest.raises(TimeoutError):  # nothing was sent for a refused override
            peer.recv()
        peer.sock.settimeout(2.0)
        link.send_rc(LEVEL)
        frame = peer.recv()
        assert frame == _reference(frame, LEVEL, False)
    finally:
        link.close()
        peer.close()


def test_health_is_the_frozen_dataclass() -> None:
    peer = _Peer()
    t = [100.0]
    link = MavlinkVehicleLink(peer.url, 1, clock=lambda: t[0])
    try:
        link.send_heartbeat_if_due()
        peer.recv()
        mav = m2.MAVLink(None, srcSystem=1, srcComponent=1)
        for seq in (0, 3):  # two lost between
            mav.seq = seq
            hb = mav.heartbeat_encode(
                m2.MAV_TYPE_QUADROTOR,
                m2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m2.MAV_MODE_FLAG_SAFETY_ARMED,
                9,
                4,
            )
            assert peer.addr is not None
            peer.sock.sendto(hb.pack(mav), peer.addr)
        time.sleep(0.05)
        link.poll()
        t[0] = 100.25
        h = link.health()
        fields = {f.name: getattr(h, f.name) for f in dataclasses.fields(LinkHealth)}
        assert fields == {
            "heartbeat_age": 0.25,
            "last_message_age": 0.25,
            "packets_received": 2,
            "packets_lost": 2,
            "loss_ratio": 0.5,
            "armed": True,
            "mode": "LAND",
            "battery_voltage": None,
            "attitude": None,
            "signature_rejects": 0,
            "bad_data": 0,
            "io_errors": 0,
            "foreign_datagrams": 0,
            "other_sysid": 0,
        }
        assert h == LinkHealth(**fields) and hash(h) == hash(LinkHealth(**fields))
        assert repr(h) == repr(LinkHealth(**fields))
        with pytest.raises(dataclasses.FrozenInstanceError):
            h.armed = False  # type: ignore[misc]
        assert link.health() is not h
    finally:
        link.close()
        peer.close()


def test_link_sink_drains_only_the_links_with_telemetry() -> None:
    peers = [_Peer(), _Peer()]
    links = [MavlinkVehicleLink(p.url, k + 1, name=f"uav{k + 1}") for k, p in enumerate(peers)]
    sink = LinkSink(links)
    try:
        sink.send([RcCommand(0.0, link.name, LEVEL) for link in links])  # + first heartbeats
        for p in peers:
            assert _override(p) is not None
        mav = m2.MAVLink(None, srcSystem=2, srcComponent=1)
        text = mav.statustext_encode(m2.MAV_SEVERITY_INFO, b"only uav2 speaks")
        assert peers[1].addr is not None
        for _ in range(3):
            peers[1].sock.sendto(text.pack(mav), peers[1].addr)
        time.sleep(0.05)
        sink.service()
        assert [link.health().packets_received for link in links] == [0, 3]
        assert links[1].status_texts() == (3, ("only uav2 speaks",) * 3)
        sink.service()  # nothing queued: nothing changes
        assert [link.health().packets_received for link in links] == [0, 3]
        release = (0,) * 8 + (65534,) * 10
        sink.send([RcCommand(0.0, link.name, release) for link in links])
        for link, p in zip(links, peers, strict=True):
            got = _override(p)
            assert got.chan1_raw == 0 and got.chan18_raw == 65534, link.name
    finally:
        for link in links:
            link.close()
        for p in peers:
            p.close()


def test_an_arm_command_keeps_the_vehicles_earlier_words_for_the_log() -> None:
    """`request_arm` marks where its answer's STATUSTEXTs begin (`recent_texts`, the refusal's
    reason) and loses nothing the console and the log have not taken yet (`status_texts`):
    the pre-arm line before the command, the refusal after it."""
    peer = _Peer()
    link = MavlinkVehicleLink(peer.url, 1, name="uav1")
    mav = m2.MAVLink(None, srcSystem=1, srcComponent=1)

    def say(text: bytes) -> None:
        assert peer.addr is not None
        peer.sock.sendto(mav.statustext_encode(m2.MAV_SEVERITY_CRITICAL, text).pack(mav), peer.addr)
        time.sleep(0.05)
        link.poll()

    try:
        link.send_rc(LEVEL)
        assert _override(peer) is not None
        say(b"PreArm: Battery 1 below minimum arming voltage")
        link.request_arm()
        assert link.recent_texts() == []
        say(b"Arm: Battery 1 below minimum arming voltage")
        assert link.recent_texts() == ["Arm: Battery 1 below minimum arming voltage"]
        assert link.status_texts() == (
            2,
            (
                "PreArm: Battery 1 below minimum arming voltage",
                "Arm: Battery 1 below minimum arming voltage",
            ),
        )
    finally:
        link.close()
        peer.close()
