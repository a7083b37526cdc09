"""The ground station's links (groundstation/flight/links.py) against simulated ArduCopters
(sitl/wire/mavlink_vehicle.py) over loopback UDP, real pymavlink on both sides."""

from __future__ import annotations

import base64
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as m2

from groundstation.flight.links import (
    STREAM_RATES_HZ,
    LinkError,
    MavlinkVehicleLink,
    read_signing_key,
)
from sitl.wire.mavlink_vehicle import SimArduCopter

KEY = bytes(range(100, 132))


class Served:
    """Simulated vehicles serviced every millisecond in a background thread."""

    def __init__(self, sims: list[SimArduCopter]) -> None:
        self.sims = sims
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for s in self.sims:
                s.service()
            self._stop.wait(0.001)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        for s in self.sims:
            s.close()


def until(cond, timeout: float = 3.0, pump=None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pump is not None:
            pump()
        if cond():
            return True
        time.sleep(0.005)
    return cond()


@pytest.fixture
def fleet():
    made = []

    def make(n: int = 2, link_kw: dict | None = None, **sim_kw):
        sims = [SimArduCopter(k, ("127.0.0.1", 0), **sim_kw) for k in range(1, n + 1)]
        served = Served(sims)
        links = [
            MavlinkVehicleLink(
                f"udpout:127.0.0.1:{s.address[1]}", s.sysid, name=f"uav{s.sysid}", **(link_kw or {})
            )
            for s in sims
        ]
        made.append((served, links))
        return sims, links

    yield make
    for served, links in made:
        for link in links:
            link.close()
        served.close()


def stream(links, channels, seconds: float, rate: float = 50.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for link in links:
            link.send_heartbeat_if_due()
            link.send_rc(channels)
            link.poll()
        time.sleep(1.0 / rate)


LOW = (1500, 1500, 1100, 1500)  # level sticks, throttle at RC3_MIN: what arming needs


def arm(links) -> None:
    """Arm as a real ArduCopter without a receiver needs: RC first (throttle low), then the
    blocking arm calls (each acked within milliseconds on loopback)."""
    stream(links, LOW, 0.3)
    for link in links:
        link.arm()


def test_links_arm_both_vehicles_stream_overrides_read_telemetry_and_disarm(fleet):
    sims, links = fleet()
    for s, v in zip(sims, (12.3, 11.9), strict=True):
        s.set_state((0.05, -0.04, 1.2), on_ground=True, battery_voltage=v)
    for link in links:
        assert link.wait_heartbeat(3.0)
        link.request_streams()
    assert until(
        lambda: all(
            s.stream_intervals
            == {"SYS_STATUS": 1.0, "ATTITUDE": 0.2, "RC_CHANNELS": 0.5, "LOCAL_POSITION_NED": 0.0}
            for s in sims
        )
    )
    with pytest.raises(LinkError, match=r"arm refused: MAV_RESULT_FAILED \(Arm: RC not found\)"):
        links[0].arm()
    arm(links)
    assert all(s.armed for s in sims)
    sent = (1480, 1530, 1620, 1500, 65535, 65535, 65535, 65535)
    stream(links, sent, 1.3)
    for s in sims:
        st = s.status()
        assert st.channels[:4] == sent[:4] and st.armed and st.mode == "STABILIZE"
        assert s.counters().rc_overrides >= 20
    for link, v in zip(links, (12.3, 11.9), strict=True):
        h = link.health()
        assert (h.armed, h.mode) == (True, "STABILIZE")
        assert h.battery_voltage == pytest.approx(v, abs=1e-3)
        assert h.attitude == pytest.approx((0.05, -0.04, 1.2), abs=1e-6)
        assert h.packets_received >= 5 and h.packets_lost == 0 and h.loss_ratio == 0.0
        assert h.heartbeat_age < 2.5 and h.last_message_age < 1.0
    rc_echo = links[0]
    assert until(lambda: rc_echo.health().packets_received > 0)
    for link in links:
        link.disarm()
    assert not any(s.armed for s in sims)
    assert until(
        lambda: not any(link.health().armed for link in links),
        2.5,
        pump=lambda: [link.poll() for link in links],
    )


def test_override_from_a_wrong_gcs_sysid_is_ignored(fleet):
    sims, links = fleet(1, link_kw={"gcs_sysid": 254})
    link = links[0]
    assert link.wait_heartbeat(3.0)
    stream(links, (1900, 1900, 1900, 1900), 0.2)
    assert sims[0].status().channels[:4] == (0, 0, 0, 0)  # no RC input ever
    c = sims[0].counters()
    assert c.rc_wrong_sysid >= 5 and c.rc_overrides == 0


def test_stopping_the_override_stream_makes_the_vehicle_land(fleet):
    sims, links = fleet(1, rc_override_time=0.5)
    link, sim = links[0], sims[0]
    assert link.wait_heartbeat(3.0)
    arm(links)
    sim.set_state((0.0, 0.0, 0.0), on_ground=False, battery_voltage=12.0)
    stream(links, (1500, 1500, 1600, 1500), 3.0)  # through the arming delay, all refreshed
    assert sim.status().mode == "STABILIZE" and not sim.failsafe
    # no receiver: the radio failsafe 1 s after the last frame (radio.cpp read_radio), LAND
    assert until(lambda: sim.status().mode == "LAND", 2.5)
    assert sim.failsafe and sim.armed
    assert until(lambda: link.health().mode == "LAND", 2.5, pump=link.poll)
    # the vehicle's reason, for the console's events (VehicleEvents)
    assert until(lambda: "Radio Failsafe" in link.status_texts()[1], 2.5, link.poll)
    assert link.status_texts()[0] >= 2  # "Arming motors", then the failsafe


def test_signing_required_rejects_unsigned_and_accepts_signed(fleet, tmp_path):
    key_file = tmp_path / "uav.key"
    key_file.write_bytes(KEY)
    sims, links = fleet(1, signing_key=KEY)
    sim, unsigned = sims[0], links[0]
    # the vehicle drops everything unsigned, so it never learns where to answer
    assert not unsigned.wait_heartbeat(0.5)
    stream([unsigned], (1600, 1600, 1000, 1600), 0.2)
    assert sim.status().channels[:4] == (0, 0, 0, 0)
    assert sim.counters().unsigned_rejected >= 5
    with pytest.raises(LinkError, match=r"uav1 \(sysid 1\): arm: no COMMAND_ACK after 2 tries"):
        unsigned.arm(timeout=0.2, retries=2)
    signed = MavlinkVehicleLink(
        f"udpout:127.0.0.1:{sim.address[1]}", 1, signing_key_file=key_file, name="uav1"
    )
    try:
        assert signed.wait_heartbeat(3.0)
        arm([signed])
        stream([signed], (1450, 1550, 1100, 1500), 0.2)
        assert sim.status().channels[:4] == (1450, 1550, 1100, 1500)
        assert sim.armed and sim.counters().rc_overrides >= 5
        assert signed.health().signature_rejects == 0
    finally:
        signed.close()


def test_prearm_refusal_is_a_clear_error(fleet):
    sims, links = fleet(1)
    link = links[0]
    assert link.wait_heartbeat(3.0)
    stream(links, (1500, 1500, 1500, 1500), 0.1)
    with pytest.raises(LinkError) as err:
        link.arm()
    assert str(err.value) == (
        "uav1 (sysid 1): arm refused: MAV_RESULT_FAILED (Arm: Throttle too high)"
    )
    assert not sims[0].armed


def test_set_mode_and_forced_disarm(fleet):
    sims, links = fleet(1)
    link, sim = links[0], sims[0]
    assert link.wait_heartbeat(3.0)
    arm(links)
    sim.set_state((0.0, 0.0, 0.0), on_ground=False, battery_voltage=12.0)
    stream(links, (1500, 1500, 1600, 1500), 3.0)  # airborne: the land detector clears
    with pytest.raises(LinkError, match="disarm refused: MAV_RESULT_FAILED"):
        link.disarm()
    link.set_mode("LAND")
    assert sim.mode == "LAND"
    link.disarm(force=True)
    assert not sim.armed
    with pytest.raises(LinkError, match="set mode LOITER refused: MAV_RESULT_FAILED"):
        link.set_mode("LOITER")
    with pytest.raises(ValueError):
        link.set_mode("HOVER")


def test_channels_are_released_only_on_purpose(fleet):
    sims, links = fleet(1)
    link, sim = links[0], sims[0]
    with pytest.raises(ValueError, match="channel 3 value 0"):
        link.send_rc((1500, 1500, 0, 1500))
    with pytest.raises(ValueError, match="channel 10 value 65534"):
        link.send_rc((1500,) * 9 + (65534,))
    with pytest.raises(ValueError):
        link.send_rc((1500,) * 19)
    link.send_rc((1400, 1600, 1000, 1500, 1500, 1500, 1500, 1500, 1800))
    assert until(lambda: sim.status().channels[:9] == (1400, 1600, 1000) + (1500,) * 5 + (1800,))
    link.release_rc()
    assert until(lambda: not sim.status().override_active)
    # no receiver: the released channels hold their last values (RC_Channel::update)
    assert sim.status().channels[:9] == (1400, 1600, 1000) + (1500,) * 5 + (1800,)


def test_packet_loss_from_sequence_gaps():
    vehicle = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=7)
    port = vehicle.port.getsockname()[1]
    mav = m2.MAVLink(vehicle, srcSystem=7, srcComponent=1)
    t = [0.0]
    link = MavlinkVehicleLink(f"udpout:127.0.0.1:{port}", 7, clock=lambda: t[0])
    try:
        link.send_heartbeat_if_due()  # the vehicle learns where we are
        assert until(lambda: vehicle.recv() != "")
        for seq in (0, 1, 2, 5, 6, 7, 8, 9, 10, 11):  # 3 and 4 lost
            mav.seq = seq
            mav.heartbeat_send(m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 9, 3)
        t[0] = 2.0
        assert until(lambda: link.health().packets_received == 10, pump=link.poll)
        t[0] = 2.5
        h = link.health()
        assert (h.packets_received, h.packets_lost) == (10, 2)
        assert h.loss_ratio == pytest.approx(2 / 12)
        assert (h.mode, h.armed, h.heartbeat_age) == ("LAND", False, 0.5)
    finally:
        link.close()
        vehicle.close()


def test_no_vehicle_means_no_ack_error():
    link = MavlinkVehicleLink("udpout:127.0.0.1:9", 3, name="uav2")
    try:
        assert not link.wait_heartbeat(0.1)
        with pytest.raises(LinkError, match=r"^uav2 \(sysid 3\): arm: no COMMAND_ACK after 2"):
            link.arm(timeout=0.05, retries=2)
        h = link.health()
        assert h.heartbeat_age == float("inf") and h.battery_voltage is None
    finally:
        link.close()


def test_signing_key_file_formats(tmp_path: Path):
    raw, hexa, b64, bad = (tmp_path / n for n in ("raw", "hex", "b64", "bad"))
    raw.write_bytes(KEY)
    hexa.write_text(KEY.hex() + "\n")
    b64.write_text(base64.b64encode(KEY).decode() + "\n")
    bad.write_text("secret passphrase\n")
    assert read_signing_key(raw) == read_signing_key(hexa) == read_signing_key(b64) == KEY
    with pytest.raises(LinkError, match="not a signing key") as err:
        read_signing_key(bad)
    assert "passphrase" not in str(err.value)


def test_stream_plan_fits_the_radio_budget():
    """Downlink bytes/s of the requested streams (MAVLink 2 frame sizes from pymavlink's
    own packing) stay under 10 % of a 57600-baud SiK radio (~5760 B/s)."""
    mav = m2.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = {
        "HEARTBEAT": m2.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3),
        "SYS_STATUS": m2.MAVLink_sys_status_message(
            1, 1, 1, 0, 12000, -1, 90, 0, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        "ATTITUDE": m2.MAVLink_attitude_message(1000, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01),
        "RC_CHANNELS": m2.MAVLink_rc_channels_message(1000, 18, *([1500] * 18), 255),
    }
    size = {k: len(m.pack(mav)) for k, m in frames.items()}
    assert size == {"HEARTBEAT": 21, "SYS_STATUS": 43, "ATTITUDE": 40, "RC_CHANNELS": 54}
    rates = STREAM_RATES_HZ  # HEARTBEAT at 4 Hz: the vehicle's mode within 0.25 s
    downlink = sum(size[k] * rates[k] for k in rates)
    assert downlink == pytest.approx(84 + 43 + 200 + 108)
    assert downlink < 0.1 * 5760


def test_garbage_and_a_dead_transport_are_counted_not_raised() -> None:
    """Malformed bytes are counted as bad data; a transport error on send or receive is
    counted and the loop goes on (the heartbeat age then tells the supervisor)."""
    import socket
    import time

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    port = peer.getsockname()[1]
    link = MavlinkVehicleLink(f"udpout:127.0.0.1:{port}", 1, name="uav1")
    try:
        link.send_heartbeat_if_due()  # so the peer learns our address
        _, addr = peer.recvfrom(512)
        junk = (b"\xfd\x09garbage-not-mavlink", b"\xfe\x05\x00\x01\x01\x00abcdefgh", b"\x00" * 40)
        for j in junk:
            peer.sendto(j, addr)
        time.sleep(0.1)
        link.poll()
        h = link.health()
        assert h.bad_data >= 1 and h.packets_received == 0

        peer.sendto(b"x", addr)  # the transport dies while a byte is queued: poll reads
        time.sleep(0.05)
        link._conn.port.close()
        link.poll()
        link.send_rc([1500] * 8)
        assert link.health().io_errors == 2
    finally:
        peer.close()
