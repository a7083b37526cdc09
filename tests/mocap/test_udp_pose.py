"""The UDP pose stream (mocap.udp) and its emulated sender (sitl.wire.udp_server), over real
loopback sockets."""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest

from mocap.frames import BodyPose
from mocap.udp import (
    BODY,
    DROP_REASONS,
    HEADER,
    MAX_BODIES,
    MAX_DATAGRAM,
    DatagramError,
    UdpPoseSource,
    decode_frame,
    encode_frame,
    send_pose_frame,
)
from sitl.wire.qtm_server import MocapFaults
from sitl.wire.udp_server import UdpPoseServer

MAPPING = {"bar": "Bar", "uav1": "cf1", "uav2": "cf2"}
Q90Z = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))


def _bodies(k=0):
    return [
        BodyPose("Bar", np.array([0.1 * k, 0.2, 0.3]), np.array(Q90Z)),
        BodyPose("cf1", np.array([1.0, -0.5, 1.5 + k]), np.array([0.0, 0.0, 0.0, 1.0])),
        BodyPose("cf2", np.full(3, np.nan), np.full(4, np.nan), valid=False),
    ]


def _hand_packed(frame_number, t, rows):
    """The documented layout, written independently of encode_frame."""
    out = struct.pack("<4sBBHQd", b"GSPF", 1, 0, len(rows), frame_number, t)
    for name, valid, bt, p, q in rows:
        out += struct.pack("<16sB3xd3d4d", name.encode(), valid, bt, *p, *q)
    return out


@pytest.fixture
def source():
    src = UdpPoseSource(body_names=MAPPING, clock_offset=0.0)
    yield src
    src.close()


@pytest.fixture
def sender():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def _drain_all(src, expected_received, timeout=5.0):
    frames = []
    deadline = time.monotonic() + timeout
    while src.stats.received < expected_received and time.monotonic() < deadline:
        frames.extend(src.receive())
    return frames


def test_format_is_the_documented_layout():
    assert HEADER.size == 24 and BODY.size == 84
    assert MAX_BODIES == 14 and HEADER.size + MAX_BODIES * BODY.size == MAX_DATAGRAM == 1200
    data = encode_frame(7, 12.5, _bodies(), body_capture_times=[12.5, 12.49, 12.5])
    nan3, nan4 = (math.nan,) * 3, (math.nan,) * 4
    expected = _hand_packed(
        7,
        12.5,
        [
            ("Bar", 1, 12.5, (0.0, 0.2, 0.3), Q90Z),
            ("cf1", 1, 12.49, (1.0, -0.5, 1.5), (0.0, 0.0, 0.0, 1.0)),
            ("cf2", 0, 12.5, nan3, nan4),
        ],
    )
    assert data == expected
    assert len(data) == 24 + 3 * 84


def test_round_trip_encode_decode():
    data = encode_frame(123456789012, 1.25, _bodies(3))
    frame = decode_frame(data)
    assert frame.frame_number == 123456789012 and frame.capture_time == 1.25
    assert [b.name for b in frame.bodies] == ["Bar", "cf1", "cf2"]
    np.testing.assert_array_equal(frame.bodies[0].position, _bodies(3)[0].position)
    np.testing.assert_allclose(frame.bodies[0].orientation, Q90Z, rtol=1e-15)
    assert not frame.bodies[2].valid and np.all(np.isnan(frame.bodies[2].position))
    with pytest.raises(ValueError):
        encode_frame(1, 0.0, [BodyPose("x" * 17, np.zeros(3), np.array([0, 0, 0, 1.0]))])
    with pytest.raises(ValueError):
        encode_frame(1, 0.0, [BodyPose("a", np.full(3, np.nan), np.array([0, 0, 0, 1.0]))])


def test_send_pose_frame_reaches_the_source(source, sender):
    n = send_pose_frame(sender, source.address, 1, 5.0, _bodies(), [5.0, 5.0, 5.0])
    assert n == 24 + 3 * 84
    frames = _drain_all(source, 1)
    assert len(frames) == 1
    f = frames[0]
    assert f.frame_number == 1 and f.capture_time == 5.0
    assert [b.name for b in f.bodies] == ["bar", "uav1", "uav2"]
    np.testing.assert_array_equal(f.body("uav1").position, [1.0, -0.5, 1.5])
    assert f.body("bar").valid and not f.body("uav2").valid


def _bad_datagrams():
    """(reason, datagram) pairs, one or more per drop reason (sent after frame 10)."""
    good = encode_frame(11, 1.0, _bodies())

    def body(name=b"Bar", valid=1, t=1.0, p=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)):
        return BODY.pack(name, valid, t, *p, *q)

    one = lambda b, n=12: HEADER.pack(b"GSPF", 1, 0, 1, n, 1.0) + b  # noqa: E731
    return [
        ("oversized", good + bytes(MAX_DATAGRAM - len(good) + 1)),
        ("oversized", bytes(4000)),
        ("truncated", b""),
        ("truncated", good[:10]),
        ("truncated", good[:-1]),
        ("malformed", b"XXXX" + good[4:]),
        ("malformed", good[:4] + b"\x02" + good[5:]),
        ("malformed", good + b"\0"),
        ("malformed", HEADER.pack(b"GSPF", 1, 0, MAX_BODIES + 1, 12, 1.0)),
        ("malformed", one(body(name=b""))),
        ("malformed", one(body(name=b"B\0r"))),
        ("malformed", one(body(name=b"\xff\xfe"))),
        ("malformed", one(body(valid=2))),
        ("malformed", one(body(q=(0.0, 0.0, 0.0, 2.0)))),
        ("malformed", HEADER.pack(b"GSPF", 1, 0, 2, 12, 1.0) + body() + body()),
        ("nan", HEADER.pack(b"GSPF", 1, 0, 0, 12, math.nan)),
        ("nan", one(body(p=(0.0, math.nan, 0.0)))),
        ("nan", one(body(q=(0.0, 0.0, math.inf, 1.0)))),
        ("nan", one(body(t=math.nan))),
        ("unknown_body", one(body(name=b"intruder"))),
        ("duplicate", encode_frame(10, 1.0, _bodies())),
        ("out_of_order", encode_frame(9, 1.0, _bodies())),
        ("out_of_order", encode_frame(0, 1.0, _bodies())),
    ]


def test_every_drop_reason_is_counted(source, sender):
    send_pose_frame(sender, source.address, 10, 1.0, _bodies())
    assert len(_drain_all(source, 1)) == 1
    bad = _bad_datagrams()
    for reason, data in bad:
        assert reason in DROP_REASONS
        if reason in ("oversized", "truncated", "malformed", "nan"):
            with pytest.raises(DatagramError) as e:
                decode_frame(data)
            assert e.value.reason == reason
        sender.sendto(data, source.address)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.bind(("127.0.0.2", 0))  # a host not in allowed_sources
        other.sendto(encode_frame(11, 1.0, _bodies()), source.address)
    assert _drain_all(source, 1 + len(bad) + 1) == []
    stats = source.stats
    expected = dict.fromkeys(DROP_REASONS, 0)
    for reason, _ in bad:
        expected[reason] += 1
    expected["source"] = 1
    assert stats.dropped == expected
    assert stats.accepted == 1 and stats.received == 2 + len(bad)
    # the stream goes on
    send_pose_frame(sender, source.address, 11, 1.01, _bodies())
    assert [f.frame_number for f in _drain_all(source, stats.received + 1)] == [11]


def test_restarted_sender_is_accepted_after_the_sequence_timeout(sender):
    now = [0.0]
    src = UdpPoseSource(body_names=MAPPING, clock=lambda: now[0], sequence_timeout=1.0)
    try:
        send_pose_frame(sender, src.address, 500, 10.0, _bodies())
        send_pose_frame(sender, src.address, 3, 0.1, _bodies())
        _drain_all(src, 2)
        assert src.stats.dropped["out_of_order"] == 1
        now[0] = 1.5  # 1.5 s of silence: the sender restarted
        send_pose_frame(sender, src.address, 4, 0.2, _bodies())
        frames = _drain_all(src, 3)
        assert [f.frame_number for f in frames] == [4]
        # offset re-estimated after the restart: receive 1.5 at sender time 0.2
        assert frames[0].capture_time == pytest.approx(1.5)
    finally:
        src.close()


def test_fuzz_ten_thousand_hostile_datagrams_with_valid_stream(source, sender):
    """500 valid frames, each followed by 21 hostile datagrams (10 500 in all): every valid
    frame arrives in order and the counters account for every bad datagram."""
    rng = np.random.default_rng(42)
    expected = dict.fromkeys(DROP_REASONS, 0)
    received_frames = []
    sent = 0
    for k in range(1, 501):
        valid = encode_frame(k, 0.01 * k, _bodies(k))
        sender.sendto(valid, source.address)
        batch = []
        for _ in range(7):  # random bytes: reason follows from the length
            n = int(rng.integers(0, 1400))
            data = rng.bytes(n)
            reason = "oversized" if n > 1200 else "truncated" if n < 24 else "malformed"
            batch.append((reason, data))
        for _ in range(7):  # the valid datagram with bytes flipped (never its frame number)
            data = bytearray(valid)
            for _ in range(int(rng.integers(1, 4))):
                i = int(rng.choice([j for j in range(len(data)) if not 8 <= j < 16]))
                data[i] ^= int(rng.integers(1, 256))
            batch.append((None, bytes(data)))
        for _ in range(4):  # replays of old frames
            old = int(rng.integers(1, k + 1))
            batch.append(("duplicate" if old == k else "out_of_order", encode_frame(old, 0, [])))
        ghost = BodyPose("ghost", np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        batch.append(("unknown_body", encode_frame(k, 0.0, [ghost])))
        batch.append(("nan", HEADER.pack(b"GSPF", 1, 0, 0, k, math.inf)))
        batch.append(("truncated", valid[: int(rng.integers(0, len(valid)))]))
        for reason, data in batch:
            if reason is not None:
                expected[reason] += 1
            sender.sendto(data, source.address)
        sent += 1 + len(batch)
        received_frames.extend(_drain_all(source, sent))
    stats = source.stats
    assert sent - 500 >= 10_000
    assert stats.received == sent
    assert [f.frame_number for f in received_frames] == list(range(1, 501))
    assert stats.accepted == 500
    assert stats.dropped_total == sent - 500
    # flipped copies land under some reason; every other bad datagram under its own
    flipped = 7 * 500
    for reason, n in expected.items():
        assert n <= stats.dropped[reason] <= n + flipped, reason
    assert stats.dropped["source"] == 0


def test_emulated_udp_server_sends_truth_with_faults():
    def truth(t):
        return {
            "Bar": ((math.sin(t), 0.5, 1.0), Q90Z),
            "cf1": ((0.0, math.cos(t), 2.0), (0.0, 0.0, 0.0, 1.0)),
        }

    src = UdpPoseSource(body_names=MAPPING, clock_offset=0.0)
    faults = MocapFaults(latency=0.015, frame_drop=0.2)
    srv = UdpPoseServer(
        src.address, ["Bar", "cf1", "cf2"], truth, rate_hz=200.0, faults=faults
    ).start()
    try:
        frames = []
        deadline = time.monotonic() + 10.0
        while len(frames) < 150 and time.monotonic() < deadline:
            frames.extend(src.receive())
            time.sleep(0.002)
        frames = frames[:150]
    finally:
        srv.stop()
        src.close()
    assert len(frames) == 150
    for f in frames:
        p, q = truth(f.capture_time)["Bar"]
        np.testing.assert_allclose(f.body("bar").position, p, rtol=0, atol=1e-15)
        np.testing.assert_allclose(f.body("bar").orientation, q, atol=1e-15)
        assert not f.body("uav2").valid
        assert f.receive_time - f.capture_time >= 0.015
    numbers = [f.frame_number for f in frames]
    assert numbers == sorted(numbers)
    span = numbers[-1] - numbers[0] + 1
    assert abs((span - len(frames)) / span - 0.2) < 4 * math.sqrt(0.16 / span)


def test_poll_returns_the_newest_frame(source, sender):
    for k in (1, 2, 3):
        send_pose_frame(sender, source.address, k, 0.1 * k, _bodies(k))
    deadline = time.monotonic() + 5.0
    frame = None
    while frame is None and time.monotonic() < deadline:
        frame = source.poll(0.05)
    assert frame is not None and frame.frame_number == 3 and source.stats.accepted == 3
    assert source.poll(0.0) is None
