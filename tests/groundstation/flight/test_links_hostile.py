"""The ground station's links against hostile datagrams over loopback:
only the link's peer is heard, and one wrongly signed frame does not take a signed link down."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as m2

from groundstation.flight.links import MavlinkVehicleLink
from sitl.wire.mavlink_vehicle import signing_timestamp_now

KEY = bytes(range(32))


class _Vehicle:
    """A pymavlink vehicle (sysid 1) on its own UDP socket, optionally signing."""

    def __init__(self, key: bytes | None = None, sysid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.peer: tuple[str, int] | None = None
        self.mav = m2.MAVLink(self, srcSystem=sysid, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_timestamp_now()

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def write(self, buf: bytes) -> None:
        assert self.peer is not None
        self.sock.sendto(buf, self.peer)

    def heartbeat(self, mode: int = 0, armed: bool = True) -> None:
        base = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            m2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        )
        self.mav.heartbeat_send(
            m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, 4
        )

    def close(self) -> None:
        self.sock.close()


def _poll_until(link: MavlinkVehicleLink, done: Callable[[], bool], timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        link.poll()
        time.sleep(0.005)
    assert done(), link.health()


def test_a_udpout_link_hears_only_its_vehicle() -> None:
    """Forged heartbeats with the vehicle's sysid from other ports (modes it never flew,
    disarmed) are counted as foreign and change nothing."""
    vehicle = _Vehicle()
    link = MavlinkVehicleLink(f"udpout:127.0.0.1:{vehicle.port}", 1, name="uav1")
    forgers = [_Vehicle() for _ in range(3)]
    try:
        link.send_heartbeat_if_due()
        _, vehicle.peer = vehicle.sock.recvfrom(512)
        vehicle.heartbeat(mode=0)  # STABILIZE, armed
        _poll_until(link, lambda: link.health().packets_received == 1)
        for f in forgers:
            f.peer = vehicle.peer
            for mode in (2, 3, 6):  # ALT_HOLD, AUTO, RTL
                f.heartbeat(mode=mode, armed=False)
            f.sock.sendto(b"\xfd garbage", vehicle.peer)
        _poll_until(link, lambda: link.health().foreign_datagrams == 12)
        vehicle.heartbeat(mode=0)
        _poll_until(link, lambda: link.health().packets_received == 2)
        h = link.health()
        assert (h.mode, h.armed, h.packets_lost, h.loss_ratio) == ("STABILIZE", True, 0, 0.0)
        assert h.bad_data == 0
    finally:
        link.close()
        vehicle.close()
        for f in forgers:
            f.close()


def test_a_listening_link_keeps_its_first_peer() -> None:
    """udpin: the first sender is the peer; another sender is counted, gets no replies."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = MavlinkVehicleLink(f"udpin:127.0.0.1:{port}", 1, name="uav1")
    vehicle, intruder = _Vehicle(), _Vehicle()
    try:
        vehicle.peer = intruder.peer = ("127.0.0.1", port)
        vehicle.heartbeat()
        _poll_until(link, lambda: link.health().packets_received == 1)
        for _ in range(5):
            intruder.heartbeat(mode=6, armed=False)
        _poll_until(link, lambda: link.health().foreign_datagrams == 5)
        link.send_heartbeat_if_due()
        data, _ = vehicle.sock.recvfrom(512)
        assert data[0] == 0xFD  # our heartbeat went to the first peer
        intruder.sock.settimeout(0.3)
        try:
            intruder.sock.recvfrom(512)
            raise AssertionError("the intruder heard the ground station")
        except TimeoutError:
            pass
        assert link.health().mode == "STABILIZE" and link.health().armed
    finally:
        link.close()
        vehicle.close()
        intruder.close()


def test_one_wrongly_signed_frame_does_not_take_a_signed_link_down(tmp_path: Path) -> None:
    """Issue 12 item 5 at the ground station: a HEARTBEAT from the vehicle's address signed
    with a random key, link id 0, the vehicle's sysid and a timestamp ahead: counted as a
    signature reject; the genuine heartbeats after it keep the link up."""
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    vehicle = _Vehicle(key=KEY)
    link = MavlinkVehicleLink(
        f"udpout:127.0.0.1:{vehicle.port}", 1, name="uav1", signing_key_file=key_file
    )
    try:
        link.send_heartbeat_if_due()
        _, vehicle.peer = vehicle.sock.recvfrom(512)
        vehicle.heartbeat()
        _poll_until(link, lambda: link.health().packets_received == 1)
        forged = m2.MAVLink(vehicle, srcSystem=1, srcComponent=1)
        forged.signing.secret_key = bytes(range(50, 82))
        forged.signing.sign_outgoing = True
        forged.signing.link_id = 0
        forged.signing.timestamp = vehicle.mav.signing.timestamp + 100_000
        forged.heartbeat_send(m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 6, 4)
        _poll_until(link, lambda: link.health().signature_rejects == 1)
        for _ in range(20):
            vehicle.heartbeat()
        _poll_until(link, lambda: link.health().packets_received == 21)
        h = link.health()
        assert h.signature_rejects == 1 and h.armed and h.mode == "STABILIZE"
        assert h.heartbeat_age < 1.0
    finally:
        link.close()
        vehicle.close()
