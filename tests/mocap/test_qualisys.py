"""The emulated QTM (sitl.wire.qtm_server) against the official qtm_rt SDK and QualisysSource,
over real loopback TCP."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import threading
import time

import numpy as np
import pytest
import qtm_rt

from mocap.geometry import quat_to_matrix
from mocap.qualisys import QualisysSource, parse_6d_body_names, rotation_from_qtm
from sitl.wire.qtm_server import MocapFaults, QtmServer

QTM_BODIES = ("cf2", "Bar-QTM", "cf1", "spare")
MAPPING = {"bar": "Bar-QTM", "uav1": "cf1", "uav2": "cf2"}
F32_EPS = float(np.finfo(np.float32).eps)


def _axis_angle(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.append(a * math.sin(angle / 2), math.cos(angle / 2))


class Truth:
    """Moving bodies; records every time it was sampled (thread-safe)."""

    def __init__(self, lost=()):
        self.times = set()
        self.lost = set(lost)
        self._lock = threading.Lock()

    def pose(self, name, t):
        k = QTM_BODIES.index(name)
        p = np.array([1.2 * math.sin(0.7 * t + k), -0.8 + 0.3 * k, 1.0 + 0.1 * math.cos(t)])
        q = _axis_angle([1.0, 2.0 + k, 3.0], 0.3 + 0.5 * math.sin(0.9 * t + k))
        return p, q

    def __call__(self, t):
        with self._lock:
            self.times.add(t)
        return {n: self.pose(n, t) for n in QTM_BODIES if n not in self.lost}


def _same_rotation(q, q_ref, atol):
    q, q_ref = np.asarray(q), np.asarray(q_ref)
    return min(np.max(np.abs(q - q_ref)), np.max(np.abs(q + q_ref))) <= atol


def _take(src, n, timeout=10.0):
    """The next n frames of `src` in order (fewer if `timeout` s pass)."""
    out = []
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        f = src.next_frame(0.05)
        if f is not None:
            out.append(f)
    return out


@pytest.fixture
def truth():
    return Truth()


@pytest.fixture
def server(truth):
    srv = QtmServer(QTM_BODIES, truth, port=0, rate_hz=100.0).start()
    yield srv
    srv.stop()


def test_official_sdk_reads_body_names_and_streams_at_rate(server):
    async def session():
        conn = await qtm_rt.connect("127.0.0.1", server.port, version="1.25")
        assert conn is not None
        names = parse_6d_body_names(await conn.get_parameters(["6d"]))
        general = await conn.get_parameters(["general"])
        assert b"<Frequency>100</Frequency>" in general
        assert (await conn.byte_order()) == b"Byte order is little endian"
        packets = []
        assert await conn.stream_frames(components=["6d", "6dres"], on_packet=packets.append) == (
            b"Ok"
        )
        while len(packets) < 30:
            await asyncio.sleep(0.02)
        await conn.stream_frames_stop()
        await asyncio.sleep(0.05)
        n = len(packets)
        await asyncio.sleep(0.1)
        assert len(packets) == n  # "streamframes stop" stops the stream
        conn.disconnect()
        return names, packets

    names, packets = asyncio.run(asyncio.wait_for(session(), 15.0))
    assert names == QTM_BODIES
    numbers = [p.framenumber for p in packets]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    # 100 Hz: consecutive timestamps 10 000 us apart (+-1 us of rounding)
    steps = np.diff([p.timestamp for p in packets])
    assert np.all(np.abs(steps - 10_000) <= 1)
    info, bodies = packets[0].get_6d()
    assert info.body_count == 4 and len(bodies) == 4
    _, res = packets[0].get_6d_residual()
    assert [b[2].residual for b in res] == [0.0] * 4


def test_source_poses_equal_truth_to_float32(server, truth):
    src = QualisysSource("127.0.0.1", server.port, body_names=MAPPING, clock_offset=0.0)
    try:
        frames = _take(src, 40)
    finally:
        src.close()
    assert len(frames) == 40
    assert src.stats.qtm_bodies == QTM_BODIES
    for f in frames:
        assert [b.name for b in f.bodies] == ["bar", "uav1", "uav2"]
        # capture time is QTM's timestamp (us) on the shared clock: the truth's sample time
        assert f.capture_time in truth.times
        assert f.receive_time >= f.capture_time
        for b in f.bodies:
            p_true, q_true = truth.pose(MAPPING[b.name], f.capture_time)
            assert b.valid
            np.testing.assert_allclose(b.position, p_true, rtol=F32_EPS, atol=0.0)
            assert _same_rotation(b.orientation, q_true, 4 * F32_EPS)
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + 40))
    np.testing.assert_allclose(np.diff([f.capture_time for f in frames]), 0.01, atol=1.5e-6)


def test_known_rotation_gives_the_right_quaternion():
    """90 deg about world z: body x -> world y.  Read row-major instead of column-major,
    the same nine floats would give -90 deg, quaternion (0, 0, -0.707, 0.707)."""
    s = math.sqrt(0.5)
    q = (0.0, 0.0, s, s)
    srv = QtmServer(["bar"], lambda t: {"bar": ((0.0, 0.0, 1.0), q)}, port=0).start()
    try:

        async def raw():
            conn = await qtm_rt.connect("127.0.0.1", srv.port)
            packet = await conn.get_current_frame(components=["6d"])
            conn.disconnect()
            return packet

        packet = asyncio.run(raw())
        matrix = packet.get_6d()[1][0][1].matrix
        # the wire carries column-major: first three floats are R's first column R e_x = e_y
        np.testing.assert_allclose(matrix[:3], (0.0, 1.0, 0.0), atol=1e-7)
        np.testing.assert_allclose(rotation_from_qtm(matrix), quat_to_matrix(q), atol=1e-7)
        src = QualisysSource("127.0.0.1", srv.port, body_names={"bar": "bar"})
        try:
            frame = _take(src, 1)[0]
        finally:
            src.close()
        np.testing.assert_allclose(frame.body("bar").orientation, q, atol=1e-7)
    finally:
        srv.stop()


def test_euler_components_follow_qtm_default_convention(server, truth):
    async def once():
        conn = await qtm_rt.connect("127.0.0.1", server.port)
        packet = await conn.get_current_frame(components=["6deuler"])
        conn.disconnect()
        return packet

    packet = asyncio.run(once())
    _, bodies = packet.get_6d_euler()
    t = packet.timestamp * 1e-6
    for name, (_, e) in zip(QTM_BODIES, bodies, strict=True):
        a1, a2, a3 = (math.radians(v) for v in (e.a1, e.a2, e.a3))
        rx = np.array(
            [[1, 0, 0], [0, math.cos(a1), -math.sin(a1)], [0, math.sin(a1), math.cos(a1)]]
        )
        ry = np.array(
            [[math.cos(a2), 0, math.sin(a2)], [0, 1, 0], [-math.sin(a2), 0, math.cos(a2)]]
        )
        rz = np.array(
            [[math.cos(a3), -math.sin(a3), 0], [math.sin(a3), math.cos(a3), 0], [0, 0, 1]]
        )
        np.testing.assert_allclose(rx @ ry @ rz, quat_to_matrix(truth.pose(name, t)[1]), atol=1e-5)


def test_nan_body_is_lost_and_missing_body_is_lost():
    truth = Truth(lost={"cf1"})
    srv = QtmServer(QTM_BODIES, truth, port=0).start()
    try:
        src = QualisysSource(
            "127.0.0.1", srv.port, body_names={"bar": "Bar-QTM", "uav1": "cf1", "uav2": "nope"}
        )
        try:
            frames = _take(src, 5)
        finally:
            src.close()
    finally:
        srv.stop()
    assert len(frames) == 5
    for f in frames:
        assert f.body("bar").valid
        for name in ("uav1", "uav2"):
            b = f.body(name)
            assert not b.valid
            assert np.all(np.isnan(b.position)) and np.all(np.isnan(b.orientation))


def test_source_reconnects_after_dropped_connection_and_restart(truth):
    srv = QtmServer(QTM_BODIES, truth, port=0).start()
    port = srv.port
    src = QualisysSource("127.0.0.1", port, body_names=MAPPING, reconnect_delay=0.05)
    # one consumer, in order, across every reconnection
    try:
        before = _take(src, 10)
        srv.drop_clients()  # QTM hung up
        middle = _take(src, 10)
        srv.stop()  # QTM gone: the source keeps retrying
        time.sleep(0.2)
        assert not src.stats.connected
        srv2 = QtmServer(QTM_BODIES, truth, port=port).start()
        try:
            after = _take(src, 10)
        finally:
            srv2.stop()
    finally:
        src.close()
    assert len(before) == len(middle) == len(after) == 10
    assert src.stats.connects == 3 and src.stats.reconnects == 2
    assert before[-1].frame_number < middle[-1].frame_number
    assert all(b.valid for f in after for b in f.bodies)


def test_injected_latency_drops_noise_and_body_loss(truth):
    faults = MocapFaults(
        position_noise=0.002,
        rotation_noise=0.01,
        latency=0.02,
        frame_drop=0.3,
        body_loss=0.02,
        body_loss_duration=0.05,
    )
    srv = QtmServer(QTM_BODIES, truth, port=0, faults=faults, rng=np.random.default_rng(3))
    srv.start()
    try:
        src = QualisysSource("127.0.0.1", srv.port, body_names=MAPPING, clock_offset=0.0)
        try:
            frames = _take(src, 250, timeout=20.0)
            stats = src.stats
        finally:
            src.close()
    finally:
        srv.stop()
    assert len(frames) == 250
    # latency: nothing arrives sooner than 20 ms after capture (one clock for both ends)
    assert min(f.receive_time - f.capture_time for f in frames) >= 0.02
    # frame drops: 30 % of the frame numbers missing (+-4 sigma of a binomial)
    span = frames[-1].frame_number - frames[0].frame_number + 1
    assert stats.missed_frames == span - 250
    assert abs(stats.missed_frames / span - 0.3) < 4 * math.sqrt(0.21 / span)
    # noise: per-axis position error std 2 mm (+-15 %), rotation error about 0.01 rad/axis
    err, ang, lost = [], [], []
    for f in frames:
        for b in f.bodies:
            if not b.valid:
                continue
            p, q = truth.pose(MAPPING[b.name], f.capture_time)
            err.append(b.position - p)
            c = abs(float(np.dot(b.orientation, q)))
            ang.append(2 * math.acos(min(1.0, c)))
        lost.append(not f.body("bar").valid)
    assert abs(np.std(err) - 0.002) < 0.0003
    # |angle| of a 3-D Gaussian rotation vector: mean = sigma * sqrt(8 / pi)
    assert abs(np.mean(ang) / (0.01 * math.sqrt(8 / math.pi)) - 1) < 0.15
    # body loss: occlusions happen, each lasting 50 ms = 5 captures (fewer seen: drops)
    assert 0 < sum(lost) < len(lost)


def _raw_packet(ptype, text):
    raw = text.encode() + b"\0"
    return struct.pack("<II", 8 + len(raw), ptype) + raw


def _read_packet(sock):
    head = b""
    while len(head) < 8:
        head += sock.recv(8 - len(head))
    size, ptype = struct.unpack("<II", head)
    body = b""
    while len(body) < size - 8:
        body += sock.recv(size - 8 - len(body))
    return ptype, body


def test_wire_protocol_handshake_case_and_errors(server):
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
        assert _read_packet(s) == (1, b"QTM RT Interface connected\0")
        s.sendall(_raw_packet(1, "VeRsIoN 1.25"))
        assert _read_packet(s) == (1, b"Version set to 1.25\0")
        s.sendall(_raw_packet(1, "streamframes stop"))  # no reply
        s.sendall(_raw_packet(1, "fly me to the moon"))
        assert _read_packet(s) == (0, b"Parse error\0")
        s.sendall(_raw_packet(1, "StreamFrames AllFrames 3D"))
        assert _read_packet(s)[0] == 0  # unsupported component: Error, no stream
        s.sendall(_raw_packet(1, "GETPARAMETERS 6D"))
        ptype, xml = _read_packet(s)
        assert ptype == 2 and parse_6d_body_names(xml) == QTM_BODIES


def test_old_parameter_layout_for_old_protocol_versions(server):
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
        _read_packet(s)
        s.sendall(_raw_packet(1, "Version 1.7"))
        assert _read_packet(s) == (1, b"Version set to 1.7\0")
        s.sendall(_raw_packet(1, "GetParameters 6D"))
        _, xml = _read_packet(s)
    assert b"<Bodies>4</Bodies>" in xml and b"<RGBColor>" in xml
    assert parse_6d_body_names(xml) == QTM_BODIES
