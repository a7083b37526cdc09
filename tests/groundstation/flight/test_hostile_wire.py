"""A wire flight under fire: `python -m sitl` and the real fly path on the UDP
pose stream with MAVLink signing, while a fuzzer on loopback sends 20,000+ hostile datagrams
of many kinds at the mocap port, the ground station's link ports and the vehicles.

The flight must complete (no failsafe), the bar stay within 5 cm of its set-point, the RC
overrides stay at the configured rate, and every datagram be accounted for in the counters
(the log's /mocap/health and /link/*, and `groundstation info`).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import random
import re
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from groundstation.logs.info import log_info
from groundstation.logs.read import read_messages
from mocap.frames import BodyPose
from mocap.udp import BODY, HEADER, MAGIC, encode_frame
from sitl.wire.mavlink_vehicle import signing_timestamp_now
from tests.support.wire import At, WireSim, fly_wire, log_events, stamp_seconds

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

KEY = bytes(range(7, 39))
FUZZ_FROM, FUZZ_UNTIL, DURATION = 4.0, 35.0, 40.0
ROUNDS = 1000  # x ~40 datagrams: 20,000 sent even when a loaded machine slows the fuzzer


def _own_udp_ports() -> set[int]:
    """Local ports of this process's UDP sockets (from /proc)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        m = re.match(r"socket:\[(\d+)\]", target)
        if m:
            inodes.add(m.group(1))
    ports = set()
    with open("/proc/net/udp") as f:
        for line in f.readlines()[1:]:
            cols = line.split()
            if cols[9] in inodes:
                ports.add(int(cols[1].split(":")[1], 16))
    return ports


class _Buffer:
    def __init__(self) -> None:
        self.data = b""

    def write(self, buf: bytes) -> None:
        self.data = bytes(buf)


def _mav(sysid: int, comp: int, key: bytes | None, link_id: int = 0, ahead: int = 0):
    mav = m2.MAVLink(_Buffer(), srcSystem=sysid, srcComponent=comp)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp_now() + ahead
    return mav


_NAMES = ("bar", "uav1", "uav2")
_SHARED = 1 + 3 * 7  # frame number, then per body position (3) and quaternion (4)


def share_frame(shared: Any, frame: Any) -> None:
    """What a sniffer on the mocap network sees: the newest frame, into shared memory."""
    values = [float(frame.frame_number)]
    for b in frame.bodies:
        values += [*map(float, b.position), *map(float, b.orientation)]
    shared[:] = values


class Fuzzer:
    """Sends the hostile datagrams (in its own process, like an attacker's machine: the
    ground station's interpreter is not slowed by it); `sent` counts them by kind."""

    def __init__(
        self, mocap_port: int, link_ports: list[int], vehicle_ports: list[int], shared: Any
    ):
        self.mocap = ("127.0.0.1", mocap_port)
        self.links = [("127.0.0.1", p) for p in link_ports]
        self.vehicles = [("127.0.0.1", p) for p in vehicle_ports]
        self.sent: Counter[str] = Counter()
        self.shared = shared
        self.rng = random.Random(12)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.foreign.bind(("127.0.0.2", 0))  # a host the allow-list does not name
        self.flood = [b"GSPX" + bytes([k % 256]) * (20 + k % 40) for k in range(150)]
        self.salvo = self._salvo()

    def _salvo(self) -> list[tuple[str, bytes, tuple[str, int], socket.socket]]:
        """Cheap datagrams made once, sent every round (so a slowed fuzzer still sends)."""
        rng, now, out = self.rng, time.monotonic(), []
        q = np.array([0.0, 0.0, 0.0, 1.0])
        for k in range(4):
            out.append(("truncated", os.urandom(rng.randint(0, HEADER.size - 1)), self.mocap))
            out.append(("oversized", os.urandom(rng.randint(1201, 1472)), self.mocap))
            out.append(("malformed", HEADER.pack(MAGIC, 3 + k, 0, 0, k, now), self.mocap))
            body = BODY.pack(b"uav1", 1, math.nan, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
            out.append(("nan", HEADER.pack(MAGIC, 1, 0, 1, k, now) + body, self.mocap))
            intruder = [BodyPose(f"intruder{k}", np.zeros(3), q)]
            out.append(("unknown_body", encode_frame(k + 1, now, intruder), self.mocap))
        items = [(kind, data, addr, self.sock) for kind, data, addr in out]
        bodies = [BodyPose(n, np.zeros(3), q) for n in _NAMES]
        for k in range(4):
            frame = encode_frame(10 + k, now, bodies)
            items.append(("source", frame, self.mocap, self.foreign))
        for i, addr in enumerate(self.links):
            for key in (None, os.urandom(32), KEY, None):
                mav = _mav(i + 1, 1, key)
                mav.heartbeat_send(m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 3, 4)
                items.append(("link_forged", mav.file.data, addr, self.sock))
        return items

    @property
    def latest(self) -> tuple[int, list[BodyPose]] | None:
        v = list(self.shared[:])
        if v[0] <= 0:
            return None
        bodies = [
            BodyPose(n, np.array(v[1 + 7 * k : 4 + 7 * k]), np.array(v[4 + 7 * k : 8 + 7 * k]))
            for k, n in enumerate(_NAMES)
        ]
        return int(v[0]), bodies

    def _to(self, kind: str, data: bytes, addr: tuple[str, int], sock=None) -> None:
        (sock or self.sock).sendto(data, addr)
        self.sent[kind] += 1

    def _mocap_round(self, r: int) -> None:
        rng, now = self.rng, time.monotonic()
        self._to("truncated", os.urandom(rng.randint(0, HEADER.size - 1)), self.mocap)
        self._to("oversized", os.urandom(rng.randint(1201, 1472)), self.mocap)
        bad = rng.choice(
            (
                b"XXXX" + os.urandom(20),
                HEADER.pack(MAGIC, 2, 0, 0, 1, now),
                HEADER.pack(MAGIC, 1, 0, 0, 1, now) + b"\x00" * 5,
                HEADER.pack(MAGIC, 1, 0, 15, 1, now) + b"\x00" * 84 * 13,
                HEADER.pack(MAGIC, 1, 0, 1, 1, now) + BODY.pack(b"bar", 2, now, *[0.0] * 7),
            )
        )
        self._to("malformed", bad, self.mocap)
        nan = rng.choice((math.nan, math.inf, -math.inf))
        body = BODY.pack(b"bar", 1, now, nan, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0)
        self._to("nan", HEADER.pack(MAGIC, 1, 0, 1, r + 1, now) + body, self.mocap)
        q = np.array([0.0, 0.0, 0.0, 1.0])
        intruder = [BodyPose("intruder", np.zeros(3), q)]
        self._to("unknown_body", encode_frame(r + 1, now, intruder), self.mocap)
        latest = self.latest
        if latest is None:
            return
        n, bodies = latest
        self._to("source", encode_frame(n + 1, now, bodies), self.mocap, self.foreign)
        kind = r % 6
        if kind == 0:
            self._to("absurd", encode_frame(10**12, 1e300, bodies), self.mocap)
        elif kind == 1:
            self._to("absurd", encode_frame(10**12 + r, now, bodies), self.mocap)
        elif kind == 2:
            self._to("absurd", encode_frame(n + 1, now + 10.0, bodies), self.mocap)
        elif kind == 3:
            self._to("absurd", encode_frame(max(n - 50, 1), now - 0.5, bodies), self.mocap)
        elif kind == 4:
            moved = [
                BodyPose(b.name, b.position + np.array([0.5, 0.0, 0.0]), b.orientation)
                for b in bodies
            ]
            self._to("jump", encode_frame(n + 1, now, moved), self.mocap)
        else:
            far = [
                BodyPose(b.name, b.position + np.array([1e6, 0.0, 0.0]), b.orientation)
                for b in bodies
            ]
            self._to("arena", encode_frame(n + 1, now, far), self.mocap)
        if r % 20 == 10:  # a flood
            for junk in self.flood:
                self._to("malformed", junk, self.mocap)

    def _mavlink_round(self, r: int) -> None:
        rng = self.rng
        for i, addr in enumerate(self.links):  # forged telemetry from other ports
            key = rng.choice((None, os.urandom(32), KEY))
            mav = _mav(i + 1, 1, key)
            mode = rng.choice((2, 3, 6, 9))  # ALT_HOLD, AUTO, RTL, LAND
            mav.heartbeat_send(m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, mode, 4)
            self._to("link_forged", mav.file.data, addr)
        if r % 4 == 0:
            for i, addr in enumerate(self.vehicles):  # wrongly signed "GCS" frames, ahead
                mav = _mav(255, 190, os.urandom(32), link_id=i + 1, ahead=1_000_000)
                mav.rc_channels_override_send(i + 1, 1, 1900, 1900, 1900, 1900, 0, 0, 0, 0)
                self._to("vehicle_forged", mav.file.data, addr)

    def run(self, stop: Any) -> None:
        period = (FUZZ_UNTIL - FUZZ_FROM - 2.0) / ROUNDS
        next_t = time.monotonic()
        for r in range(ROUNDS):
            if stop.is_set():
                break
            for kind, data, addr, sock in self.salvo:
                self._to(kind, data, addr, sock)
            self._mocap_round(r)
            self._mavlink_round(r)
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        self.sock.close()
        self.foreign.close()


def fuzz_main(ports: tuple[int, list[int], list[int]], shared: Any, stop: Any, out: Any) -> None:
    """The fuzzer process: send until done or `stop`, then put the counts on `out`."""
    fuzzer = Fuzzer(*ports, shared)
    try:
        fuzzer.run(stop)
    finally:
        out.put(dict(fuzzer.sent))


def test_a_wire_flight_survives_a_fuzzer(tmp_path: Path) -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    key_file = tmp_path / "signing.key"
    key_file.write_bytes(KEY)
    before = _own_udp_ports()
    errors: list[tuple[float, float]] = []
    ctx = mp.get_context("spawn")
    shared = ctx.Array("d", _SHARED, lock=False)
    stop_fuzz, counts = ctx.Event(), ctx.Queue()
    box: dict[str, Any] = {}

    def watch(tick) -> None:
        if all(b.valid for b in tick.frame.bodies):
            share_frame(shared, tick.frame)
        if tick.state.valid:
            errors.append((tick.t, float(np.linalg.norm(tick.state.p - tick.setpoint.p))))

    with WireSim(
        overrides=[f"gcs.signing_key_file={key_file}"],
        sitl_args=["--udp-target", f"127.0.0.1:{port}"],
    ) as wire:

        def start(tick) -> None:
            links = sorted(_own_udp_ports() - before - {port})
            assert len(links) == 2, links
            ports = (port, links, [wire.endpoints["uav1"], wire.endpoints["uav2"]])
            box["fuzzer"] = ctx.Process(target=fuzz_main, args=(ports, shared, stop_fuzz, counts))
            box["fuzzer"].start()

        def stop(tick) -> None:
            stop_fuzz.set()

        extra = ["mocap.source=udp", "mocap.udp.bind=127.0.0.1", f"mocap.udp.port={port}"]
        observers = (watch, At(FUZZ_FROM, start), At(FUZZ_UNTIL, stop))
        _, result, log = fly_wire(
            wire, tmp_path, observers=observers, duration=DURATION, extra=extra
        )
        wire.__exit__(None, None, None)  # python -m sitl prints its vehicles' counters
        sitl_out = wire.sitl.final_output
    stop_fuzz.set()
    sent = Counter(counts.get(timeout=30))
    box["fuzzer"].join(timeout=30)
    assert sum(sent.values()) >= 20_000, sent

    # the flight completed: no failsafe, landed at the end
    events = log_events(log)
    assert [e for e in events if e["level"] >= 4] == [], events  # no ERROR event
    supervisor = [e["name"] for e in events if e["name"] not in ("uav1", "uav2")]
    assert result.exit_code == 0 and supervisor[-1] == "land"  # (then the vehicles' news)
    t0 = errors[0][0]
    held = [e for t, e in errors if 30.0 <= t - t0 <= DURATION - 2.0]
    assert held and max(held) < 0.05, max(held)

    # overrides at the configured rate (100 Hz): per vehicle, in every second of the flight
    for name in ("uav1", "uav2"):
        times = np.array([stamp_seconds(m) for _, _, _, m in read_messages(log, [f"/rc/{name}"])])
        per_second = np.histogram(times, bins=np.arange(times[0], times[-1], 1.0))[0]
        assert per_second.max() <= 103, per_second.max()

    # every datagram accounted for
    health = [m for _, _, _, m in read_messages(log, ["/mocap/health"])][-1]
    src = health["source"]
    dropped = src["dropped"]
    assert src["received"] == src["accepted"] + sum(dropped.values())
    for kind in ("truncated", "oversized", "malformed", "nan", "unknown_body", "source"):
        assert dropped[kind] == sent[kind], (kind, dropped[kind], sent[kind])
    to_mocap = sum(sent[k] for k in sent if not k.endswith("_forged"))
    genuine = src["received"] - to_mocap
    assert 0.9 * 100 * DURATION < genuine < 1.1 * 100 * (DURATION + 20.0), genuine
    absurd = dropped["frame_jump"] + dropped["time_jump"] + dropped["out_of_order"]
    assert absurd >= sent["absurd"] * 0.9  # a genuine frame may be the one dropped instead
    assert health["gate"]["arena"] + health["gate"]["jump"] > 0
    links = {
        name: [m for _, _, _, m in read_messages(log, [f"/link/{name}"])][-1]
        for name in ("uav1", "uav2")
    }
    assert sum(h["foreign_datagrams"] for h in links.values()) == sent["link_forged"]
    for h in links.values():
        assert h["packets_lost"] == 0 and h["signature_rejects"] == 0 and h["bad_data"] == 0

    # the wrongly signed frames sent to the vehicles: each rejected there, none applied
    rejected = sum(int(m.group(1)) for m in re.finditer(r"bad_signature_rejected (\d+)", sitl_out))
    assert rejected == sent["vehicle_forged"], sitl_out[-500:]

    text = log_info(log)
    assert f"received {src['received']}" in text
    assert f"foreign_datagrams {links['uav1']['foreign_datagrams']}" in text


def test_a_dry_run_that_lands_on_a_failsafe_exits_non_zero(tmp_path: Path) -> None:
    """`sim --wire` whose battery drops below the 10.5 V limit 7 s after the simulator
    starts: BATT_LOW_TIMER (10 s) later the supervisor reacts on the battery failsafe, and the
    dry run exits 1 saying why in one line."""
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "groundstation",
            "sim",
            "--wire",
            "--yes",
            "--set",
            "sim.battery.capacity_minutes=0.15",
            "--set",
            "sim.battery.voltage_empty=10.0",
            "--duration",
            "30",
            "--log",
            str(tmp_path / "dry.mcap"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert r.returncode == 1, (r.stdout[-2000:], r.stderr[-2000:])
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("dry run failed")]
    assert len(lines) == 1 and "battery low" in lines[0], r.stderr[-2000:]
    assert "Traceback" not in r.stderr
