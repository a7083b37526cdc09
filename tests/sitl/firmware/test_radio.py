"""The firmware's radio (sitl/firmware/radio.py) over real loopback sockets: it passes the
firmware's datagrams to the ground station's port and the answers back, unchanged; with its
uplink cut the vehicle hears nothing while its telemetry still arrives; with the link down
nothing passes either way; the fault controls switch it (`FaultControl.radios`)."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from sitl.__main__ import FaultControl
from sitl.firmware.radio import Radio


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    return s


def _heard(s: socket.socket, timeout: float = 0.3) -> bytes | None:
    s.settimeout(timeout)
    try:
        return s.recvfrom(65535)[0]
    except TimeoutError:
        return None


@pytest.fixture
def ends() -> Iterator[tuple[socket.socket, socket.socket, Radio]]:
    gcs, firmware = _socket(), _socket()
    radio = Radio("uav1", gcs.getsockname()[1]).start()
    try:
        yield gcs, firmware, radio
    finally:
        radio.close()
        gcs.close()
        firmware.close()


def test_the_radio_passes_both_ways_and_its_faults_cut_what_they_say(ends) -> None:
    gcs, firmware, radio = ends
    control = FaultControl([], radios=[radio])
    firmware.sendto(b"heartbeat", ("127.0.0.1", radio.port))
    data, radio_side = gcs.recvfrom(65535)
    assert data == b"heartbeat"
    gcs.sendto(b"override", radio_side)
    assert _heard(firmware, 1.0) == b"override"
    # the uplink cut: the vehicle hears nothing, its telemetry still arrives
    assert control.handle("link uav1 uplink down") == "link uav1 uplink down"
    gcs.sendto(b"override", radio_side)
    assert _heard(firmware) is None
    firmware.sendto(b"telemetry", ("127.0.0.1", radio.port))
    assert _heard(gcs, 1.0) == b"telemetry"
    # the whole radio down: nothing either way
    assert control.handle("link uav1 uplink up") == "link uav1 uplink up"
    assert control.handle("link uav1 down") == "link uav1 down"
    firmware.sendto(b"telemetry", ("127.0.0.1", radio.port))
    gcs.sendto(b"override", radio_side)
    assert _heard(gcs) is None and _heard(firmware) is None
    assert control.handle("link uav1 up") == "link uav1 up"
    gcs.sendto(b"override", radio_side)
    assert _heard(firmware, 1.0) == b"override"
    assert radio.passed == {"up": 2, "down": 2} and radio.dropped == {"up": 2, "down": 1}
    assert radio.counts() == "uav1 radio: 2 datagrams down, 2 up; dropped 1 down, 2 up"
    # a vehicle without a radio, or a command the firmware's vehicles do not take
    assert control.handle("link uav2 down").startswith("unknown command")
    assert control.handle("mode uav1 LAND").startswith("unknown command")


def test_a_datagram_from_elsewhere_does_not_reach_the_vehicle(ends) -> None:
    gcs, firmware, radio = ends
    firmware.sendto(b"heartbeat", ("127.0.0.1", radio.port))
    _, radio_side = gcs.recvfrom(65535)
    stranger = _socket()
    try:
        stranger.sendto(b"forged", radio_side)
        assert _heard(firmware) is None
    finally:
        stranger.close()
