"""Arming two firmware-faithful simulated ArduCopters with the overrides streaming
(groundstation/flight/arming.py), and reading their parameters (flight/params.py), over
real UDP sockets on loopback."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from groundstation.config import load_config
from groundstation.control.actuation import level_channels
from groundstation.flight.arming import ArmTiming, RcStreamer, arm_all, disarm_all
from groundstation.flight.links import LinkError, MavlinkVehicleLink
from groundstation.flight.params import checked_names, read_all_params, read_params
from groundstation.pipeline import arducopter_params
from sitl.wire.mavlink_vehicle import SimArduCopter

CONFIG = load_config(None)
FAST = ArmTiming(rc_warmup=0.5, arming_delay=0.3, ack_timeout=2.0, retries=2)


@pytest.fixture
def pair() -> Iterator[tuple[list[SimArduCopter], list[MavlinkVehicleLink]]]:
    """Two vehicles with their firmware defaults but the config's hover throttle, served in
    a thread, and the ground station's links to them."""
    vehicles = [
        SimArduCopter(k, ("127.0.0.1", 0), params={"MOT_THST_HOVER": 0.5}, name=f"uav{k}")
        for k in (1, 2)
    ]
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            for v in vehicles:
                v.service()
            stop.wait(0.002)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    links = [
        MavlinkVehicleLink(f"udpout:127.0.0.1:{v.address[1]}", v.sysid, name=v.name)
        for v in vehicles
    ]
    try:
        for link in links:
            assert link.wait_heartbeat(5.0)
        yield vehicles, links
    finally:
        stop.set()
        thread.join()
        for link in links:
            link.close()
        for v in vehicles:
            v.close()


def _low() -> list[tuple[int, ...]]:
    return [level_channels(arducopter_params(v)) for v in CONFIG.vehicles]


def test_both_arm_with_the_overrides_streaming(pair) -> None:
    vehicles, links = pair
    # a plain arm with no RC ever seen is refused with the firmware's reason
    with pytest.raises(LinkError, match="RC not found"):
        links[0].arm(timeout=1.0, retries=1)
    streamer = RcStreamer(links, _low(), time.monotonic, rate=50.0)
    arm_all(streamer, FAST)
    assert all(v.armed for v in vehicles)
    # through the warm-up, the acks and the arming delay: 50 Hz, never a 0.1 s gap
    assert streamer.sent >= 50 * (FAST.rc_warmup + FAST.arming_delay) * 0.8
    assert not any(v.status().failsafe for v in vehicles)
    assert disarm_all(streamer)
    assert not any(v.armed for v in vehicles)


def test_a_refusal_names_the_vehicle_and_the_firmware_reason(pair) -> None:
    vehicles, links = pair
    high = [list(c) for c in _low()]
    high[1][2] = 1500  # uav2's throttle at mid stick
    streamer = RcStreamer(links, high, time.monotonic)
    with pytest.raises(LinkError) as err:
        arm_all(streamer, FAST)
    assert str(err.value).startswith("uav2 (sysid 2): arm refused: MAV_RESULT_FAILED (")
    assert "Throttle too high" in str(err.value)
    assert disarm_all(streamer)  # uav1 had armed: disarmed again
    assert not any(v.armed for v in vehicles)


def test_parameters_are_read_by_name_and_as_a_list(pair) -> None:
    vehicles, links = pair
    names = [checked_names(v) for v in CONFIG.vehicles]
    got = read_params(links, names, timeout=5.0)
    for values, wanted in zip(got, names, strict=True):
        assert set(wanted) <= set(values)
        assert values["MOT_THST_HOVER"] == pytest.approx(0.5)
        assert values["RC3_MIN"] == 1100
    full = read_all_params(links[:1], timeout=20.0)[0]
    assert len(full) == links[0].param_progress()[1] == len(vehicles[0].firmware.params)
    assert full["ANGLE_MAX"] == 3000


def test_an_unanswered_arm_is_reported_after_its_retries() -> None:
    import socket

    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    link = MavlinkVehicleLink(f"udpout:127.0.0.1:{silent.getsockname()[1]}", 1, name="uav1")
    try:
        streamer = RcStreamer([link], _low()[:1], time.monotonic)
        timing = ArmTiming(rc_warmup=0.1, arming_delay=0.0, ack_timeout=0.2, retries=2)
        with pytest.raises(LinkError, match=r"uav1: arm: no COMMAND_ACK after 2 tries of 0.2 s"):
            arm_all(streamer, timing)
        assert link.ack(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM) is None
    finally:
        link.close()
        silent.close()
