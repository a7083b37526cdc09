"""A third-party ground station, MAVProxy, connects to a simulated ArduCopter, sees its
heartbeat and arms it (the `interop` extra; skipped when MAVProxy is not installed). The
vehicle has no RC receiver, so as on the real firmware MAVProxy's rc module must send a
throttle-low override first ("Arm: RC not found" otherwise)."""

from __future__ import annotations

import threading
import time

import pytest

from sitl.wire.mavlink_vehicle import SimArduCopter
from tests.support.mavproxy import start_mavproxy

pytestmark = pytest.mark.interop


def test_mavproxy_sees_the_heartbeat_and_arms_the_vehicle(tmp_path):
    pytest.importorskip("MAVProxy")
    sim = SimArduCopter(1, ("127.0.0.1", 0))
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            sim.service()
            stop.wait(0.002)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    proc = start_mavproxy(
        f"udpout:127.0.0.1:{sim.address[1]}",
        255,
        "arm,mode,cmdlong,rc",
        "rc 3 1000; arm throttle",
        tmp_path,
    )
    try:
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not sim.armed and proc.poll() is None:
            time.sleep(0.05)
        armed = sim.armed
        time.sleep(1.5)  # let MAVProxy see the armed heartbeat
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=15)
        stop.set()
        thread.join()
        sim.close()
    assert armed, out
    lines = out.splitlines()
    assert "Detected vehicle 1:1 on link 0" in lines
    assert "Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED" in lines
    assert "ARMED" in lines
    assert "Mode STABILIZE" in out
