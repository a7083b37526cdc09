"""The flight's mocap end against hostile datagrams over loopback UDP:
a UdpPoseSource behind FlightSource with the config's plausibility gate, fed by a sender
thread at 100 Hz and an attacker on the same allowed address."""

from __future__ import annotations

import itertools
import math
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from groundstation.config import load_config
from groundstation.flight.ends import FlightSource, flight_source, plausibility_gate
from mocap.frames import BodyPose, PoseFrame
from mocap.udp import HEADER, MAGIC, UdpPoseSource, encode_frame

_Q = np.array([0.0, 0.0, 0.0, 1.0])
_POSES = {"bar": (0.0, 0.0, 0.4), "uav1": (1.0, 0.0, 1.7), "uav2": (-1.0, 0.0, 1.7)}


def _bodies(**moved: tuple[float, float, float]) -> list[BodyPose]:
    return [BodyPose(n, np.array(moved.get(n, p)), _Q) for n, p in _POSES.items()]


class _Stream:
    """The genuine sender: frames numbered from 1 at 100 Hz, stamped with time.monotonic."""

    def __init__(self, addr: tuple[str, int]) -> None:
        self.addr = addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.frame = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self.stop.is_set():
            self.frame += 1
            self.sock.sendto(encode_frame(self.frame, time.monotonic(), _bodies()), self.addr)
            next_t += 0.01
            time.sleep(max(0.0, next_t - time.monotonic()))

    def __enter__(self) -> _Stream:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        self.sock.close()


def _collect(source: FlightSource, seconds: float) -> list[PoseFrame]:
    out: list[PoseFrame] = []
    frames: Iterator[PoseFrame] = source.frames()
    end = time.monotonic() + seconds
    for f in frames:
        out.append(f)
        if time.monotonic() >= end:
            break
    return out


@pytest.fixture
def flight_end():
    config = load_config()
    raw = UdpPoseSource(("127.0.0.1", 0), clock=time.monotonic)
    source = flight_source(config, raw, time.monotonic)
    yield source, raw
    raw.close()


def test_absurd_frame_number_and_capture_time_change_nothing(flight_end) -> None:
    """Item 1: frame 10^12 with capture time 1e300, then 10^12 with a plausible time, then
    a capture time 10 s ahead: each dropped and counted; capture times stay increasing."""
    source, raw = flight_end
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with _Stream(raw.address) as stream:
        first = _collect(source, 0.3)
        attacker.sendto(encode_frame(10**12, 1e300, _bodies()), raw.address)
        attacker.sendto(encode_frame(10**12, time.monotonic(), _bodies()), raw.address)
        attacker.sendto(
            encode_frame(stream.frame + 1, time.monotonic() + 10, _bodies()), raw.address
        )
        rest = _collect(source, 0.7)
    attacker.close()
    frames = [f for f in first + rest if f.frame_number > 0]
    captures = [f.capture_time for f in frames if any(b.valid for b in f.bodies)]
    assert all(b > a for a, b in itertools.pairwise(captures))
    assert max(f.frame_number for f in frames) < 10**6
    dropped = raw.stats.dropped
    assert dropped["time_jump"] == 2 and dropped["frame_jump"] == 1
    late = [f for f in rest[10:] if all(b.valid for b in f.bodies)]
    assert len(late) > 40  # the genuine stream goes on


def _receive(raw: UdpPoseSource, seconds: float) -> list[PoseFrame]:
    out: list[PoseFrame] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out += raw.receive()
        time.sleep(0.002)
    return out


def test_unreachable_poses_are_lost_bodies_never_poses() -> None:
    """Item 2, on the flight's UDP path (the gate inside the source, every accepted frame
    read): a body at x = 1e6 m (outside the arena) and one 0.5 m from its last pose in one
    frame period are marked lost in their frame (counted); the others stay valid; a frame
    of nothing but forgeries is dropped and does not displace the genuine one."""
    gate = plausibility_gate(load_config())
    raw = UdpPoseSource(("127.0.0.1", 0), clock=time.monotonic, gate=gate.check)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    seen: list[PoseFrame] = []
    try:
        with _Stream(raw.address) as stream:
            seen += _receive(raw, 0.3)
            far = _bodies(bar=(1e6, 0.0, 0.4))
            attacker.sendto(encode_frame(stream.frame + 3, time.monotonic(), far), raw.address)
            seen += _receive(raw, 0.2)
            jump = _bodies(uav1=(1.5, 0.0, 1.7))
            attacker.sendto(encode_frame(stream.frame + 3, time.monotonic(), jump), raw.address)
            seen += _receive(raw, 0.2)
            forged = _bodies(bar=(0.5, 0.0, 0.4), uav1=(1.5, 0.0, 1.7), uav2=(-0.5, 0.0, 1.7))
            n = stream.frame + 3
            attacker.sendto(encode_frame(n, time.monotonic(), forged), raw.address)
            seen += _receive(raw, 0.3)
    finally:
        attacker.close()
        raw.close()
    for f in seen:
        for b in f.bodies:
            if b.valid:
                assert np.linalg.norm(b.position - np.array(_POSES[b.name])) < 1e-9
    assert gate.counts["arena"] == 1 and gate.counts["jump"] == 4
    assert any(not f.body("bar").valid and f.body("uav1").valid for f in seen)
    assert any(not f.body("uav1").valid and f.body("bar").valid for f in seen)
    # the forged frame, and the first two of the stream (a body is believed once three
    # consecutive poses agree: mocap.plausibility.confirm_frames)
    assert raw.stats.dropped["implausible"] == 3 and gate.counts["unconfirmed"] == 6
    numbers = [f.frame_number for f in seen]
    assert n in numbers and all(f.body("bar").valid for f in seen if f.frame_number == n)


def test_dropped_datagrams_drive_no_ticks(flight_end) -> None:
    """Item 3: 1000 bad datagrams/s for 1 s. Alone they drive only the timer's ticks
    (1 / timeout = 40 Hz); with the genuine stream at 100 Hz the ticks stay at its rate."""
    source, raw = flight_end
    junk = [b"x" * 10, MAGIC + b"\x00" * 40, HEADER.pack(MAGIC, 1, 0, 0, 1, math.nan)]
    stop = threading.Event()

    def flood() -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        k = 0
        while not stop.is_set():
            s.sendto(junk[k % len(junk)], raw.address)
            k += 1
            time.sleep(0.001)
        s.close()

    attacker = threading.Thread(target=flood, daemon=True)
    attacker.start()
    try:
        alone = _collect(source, 1.0)
        with _Stream(raw.address):
            _collect(source, 0.2)
            before = source.frames_received + source.empty_ticks
            t0 = time.monotonic()
            _collect(source, 1.0)
            ticks = source.frames_received + source.empty_ticks - before
            rate = ticks / (time.monotonic() - t0)
    finally:
        stop.set()
        attacker.join()
    assert raw.stats.dropped_total > 500
    assert len(alone) <= 45  # the timer (40 Hz) only
    assert rate <= 103.0  # the configured 100 Hz, never the flood's


def test_ticks_never_exceed_the_configured_rate() -> None:
    """A sender twice as fast as `mocap.rate` (plausible frames): ticks capped at the rate."""
    config = load_config(None, ["mocap.rate=50"])
    raw = UdpPoseSource(("127.0.0.1", 0), clock=time.monotonic)
    source = flight_source(config, raw, time.monotonic)
    try:
        with _Stream(raw.address):
            _collect(source, 0.2)
            before, t0 = source.frames_received, time.monotonic()
            _collect(source, 1.0)
            rate = (source.frames_received - before) / (time.monotonic() - t0)
        assert 25.0 < rate <= 53.0 and source.rate_limited > 10
    finally:
        raw.close()
