"""MAVProxy (the `interop` extra; skipped when it is not installed) as the second station on
a vehicle link's forward: it detects the vehicle and fetches its parameters through the
ground station, and its RC override and arm command are refused there: the vehicle stays
disarmed and never hears a command from it."""

from __future__ import annotations

import threading
import time

import pytest

from groundstation.flight.forward import Forwarder, ForwardSpec
from groundstation.flight.links import MavlinkVehicleLink
from sitl.wire.mavlink_vehicle import SimArduCopter
from tests.support.mavproxy import start_mavproxy

pytestmark = pytest.mark.interop


def test_mavproxy_on_the_forward_sees_the_vehicle_and_cannot_arm_it(tmp_path) -> None:
    pytest.importorskip("MAVProxy")
    sim = SimArduCopter(1, ("127.0.0.1", 0))
    link = MavlinkVehicleLink(f"udpout:127.0.0.1:{sim.address[1]}", 1)
    # udpin on a free port: MAVProxy speaks first (its --master udpout), we answer it
    fwd = Forwarder([ForwardSpec("uav1", "udpin", "127.0.0.1", 0)], link.pass_on)
    link.attach_forwarder(fwd)
    port = fwd.ports[0].sock.getsockname()[1]
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            sim.service()
            link.send_heartbeat_if_due()
            link.poll()
            stop.wait(0.002)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    proc = start_mavproxy(
        f"udpout:127.0.0.1:{port}",
        254,
        "arm,mode,cmdlong,rc,param",
        "rc 3 1000; arm throttle",
        tmp_path,
    )
    try:
        end = time.monotonic() + 30.0
        while time.monotonic() < end and proc.poll() is None:
            c = fwd.counters()
            got, total = link.param_progress()
            if c["refused"].get("MAV_CMD_COMPONENT_ARM_DISARM") and total and got == total:
                break
            time.sleep(0.1)
        time.sleep(2.0)  # time for an ack or an arming to show, had the command passed
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=15)
        stop.set()
        thread.join()
        counters, vehicle = fwd.counters(), sim.counters()
        armed = sim.armed
        param_count = link.param_progress()[1]
        link.close()
        sim.close()
    lines = out.splitlines()
    assert "Detected vehicle 1:1 on link 0" in lines, out
    assert counters["refused"].get("MAV_CMD_COMPONENT_ARM_DISARM", 0) >= 1, (counters, out)
    assert counters["refused"].get("RC_CHANNELS_OVERRIDE", 0) >= 1, (counters, out)
    assert not armed and "ARMED" not in lines
    assert "Got COMMAND_ACK: COMPONENT_ARM_DISARM" not in out
    # its fetch (PARAM_REQUEST_LIST) passed and was answered in full, as our link saw it
    assert f"Received {param_count} parameters" in lines, out
    assert vehicle.other_sysid == counters["passed"]  # heartbeats, the fetch, stream requests
    assert vehicle.other_sysid_commands == 0
