"""The shipped wheel's dependencies alone (no extras) open every link kind a vehicle's
`link` may name: udpout, udpin, tcp and a serial device (pyserial is a core
dependency; before, only the interop extra brought it in, through MAVProxy).

Builds the wheel, installs it into a fresh venv (pip, from the local index / cache), and runs
a script there, outside the source tree, that opens each kind with `MavlinkVehicleLink` and
moves a HEARTBEAT each way over it.
"""

from __future__ import annotations

import subprocess
import sys
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import os, socket, sys, threading, time, tty
import groundstation
from groundstation.flight.links import MavlinkVehicleLink
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

assert not groundstation.__file__.startswith(sys.argv[1]), groundstation.__file__
import importlib.util
assert importlib.util.find_spec("MAVProxy") is None  # no extras here


class Sink:
    def __init__(self, write):
        self.write = write


def vehicle_heartbeat(write):
    mav = mavlink2.MAVLink(Sink(write), srcSystem=1, srcComponent=1)
    mav.heartbeat_send(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3)


def parse(data):
    m = mavlink2.MAVLink(None)
    m.robust_parsing = True
    return [x.get_type() for x in m.parse_buffer(data) or []]


def check(link, read_gcs, write_vehicle, kind):
    link.send_heartbeat_if_due()
    got = b""
    end = time.monotonic() + 5
    while b"" == got and time.monotonic() < end:
        got = read_gcs()
    assert "HEARTBEAT" in parse(got), (kind, got)
    for _ in range(50):
        vehicle_heartbeat(write_vehicle)
        link.poll()
        if link.health().heartbeat_age < 5:
            break
        time.sleep(0.05)
    assert link.health().heartbeat_age < 5, kind
    link.close()
    print("ok", kind)


# udpout: the link sends to a vehicle's port; the vehicle answers the last peer
v = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); v.bind(("127.0.0.1", 0)); v.settimeout(5)
peer = []
def read_udp():
    data, addr = v.recvfrom(4096); peer[:] = [addr]; return data
link = MavlinkVehicleLink(f"udpout:127.0.0.1:{v.getsockname()[1]}", 1)
check(link, read_udp, lambda b: v.sendto(b, peer[0]), "udpout")

# udpin: the link listens; the vehicle speaks first
probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); probe.bind(("127.0.0.1", 0))
port = probe.getsockname()[1]; probe.close()
link = MavlinkVehicleLink(f"udpin:127.0.0.1:{port}", 1)
v2 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); v2.settimeout(5)
vehicle_heartbeat(lambda b: v2.sendto(b, ("127.0.0.1", port)))
link.poll()
check(link, lambda: v2.recvfrom(4096)[0], lambda b: v2.sendto(b, ("127.0.0.1", port)), "udpin")

# tcp: the link connects to a vehicle (e.g. a telemetry bridge) listening on TCP
srv = socket.socket(); srv.bind(("127.0.0.1", 0)); srv.listen(1)
conns = []
t = threading.Thread(target=lambda: conns.append(srv.accept()[0])); t.start()
link = MavlinkVehicleLink(f"tcp:127.0.0.1:{srv.getsockname()[1]}", 1)
t.join(5); c = conns[0]; c.settimeout(5)
check(link, lambda: c.recv(4096), c.sendall, "tcp")

# serial: a pty pair stands in for /dev/ttyUSB0 (pyserial opens it at the baud)
master, slave = os.openpty(); tty.setraw(slave)
link = MavlinkVehicleLink(os.ttyname(slave), 1, baud=57600)
def read_pty():
    import select
    r, _, _ = select.select([master], [], [], 5)
    return os.read(master, 4096) if r else b""
check(link, read_pty, lambda b: os.write(master, b), "serial")
"""


def test_the_wheel_alone_opens_every_link_kind(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(dist), str(ROOT)], check=True)
    wheel = next(dist.glob("*.whl"))
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    subprocess.run([*pip, "--python", str(python), "install", str(wheel)], check=True)
    out = subprocess.run(
        [str(python), "-c", SCRIPT, str(ROOT)],
        cwd=tmp_path,
        env={"PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.split("\n")[:4] == ["ok udpout", "ok udpin", "ok tcp", "ok serial"]
