"""`frame_from_6d` (the 6D component read on floats) against the decode it replaced:
qtm_rt's `get_6d` + `rotation_from_qtm` + `matrix_to_quat` in numpy, bit for bit, on real
qtm_rt packets of random, half-turn, lost and missing bodies."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from qtm_rt.packet import QRTPacket

from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import matrix_to_quat, quat_from_rotvec, quat_to_matrix
from mocap.qualisys import frame_from_6d, rotation_from_qtm
from sitl.wire.qtm_server import encode_data_packet

_HEADER = struct.Struct("<II")  # the RT packet header the SDK's receiver strips


def reference_frame_from_6d(packet, index, receive_time, capture_time):
    """The earlier numpy decode, kept as the reference."""
    got = packet.get_6d()
    if got is None:
        return None
    _, bodies = got
    poses = []
    for name, i in index.items():
        if i is None or i >= len(bodies):
            poses.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), False))
            continue
        pos, rot = bodies[i]
        p = np.array(pos, dtype=float) / 1000.0
        m = rot.matrix
        if not (np.all(np.isfinite(p)) and all(math.isfinite(v) for v in m)):
            poses.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), False))
            continue
        poses.append(BodyPose(name, p, matrix_to_quat(rotation_from_qtm(m)), True))
    return PoseFrame(packet.framenumber, capture_time, receive_time, tuple(poses))


def _packet(raw_bodies: list[tuple[float, ...]], frame: int = 7) -> QRTPacket:
    """A qtm_rt packet whose 6D component carries `raw_bodies` (12 floats each: mm, then the
    column-major matrix), through the emulator's encoder."""
    poses = []
    for b in raw_bodies:
        r = np.array(b[3:], dtype=float).reshape(3, 3).T  # the encoder writes r column-major
        poses.append((np.array(b[:3]) / 1000.0, np.zeros(4), r))
    data = encode_data_packet(123_456, frame, poses)
    return QRTPacket(data[_HEADER.size :])


def _raw(position_m, q) -> tuple[float, ...]:
    r = quat_to_matrix(np.asarray(q, dtype=float))
    return (*(np.asarray(position_m) * 1000.0), *r.T.reshape(9))


def _same(a: PoseFrame | None, b: PoseFrame | None) -> None:
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    assert (a.frame_number, a.capture_time, a.receive_time) == (
        b.frame_number,
        b.capture_time,
        b.receive_time,
    )
    assert len(a.bodies) == len(b.bodies)
    for x, y in zip(a.bodies, b.bodies, strict=True):
        assert (x.name, x.valid) == (y.name, y.valid)
        for u, v in ((x.position, y.position), (x.orientation, y.orientation)):
            assert u.dtype == v.dtype == np.float64 and u.shape == v.shape
            assert u.tobytes() == v.tobytes(), (x.name, u, v)


def test_random_and_half_turn_rotations_decode_bit_for_bit() -> None:
    rng = np.random.default_rng(14)
    index = {"bar": 1, "uav1": 2, "uav2": 0}
    half_turns = [quat_from_rotvec(*(a * math.pi * 0.999)) for a in np.eye(3)]
    half_turns += [quat_from_rotvec(*(a * math.pi)) for a in np.eye(3)]
    checked = 0
    branches = set()
    for k in range(3000):
        bodies = []
        for _ in range(3):
            if k < len(half_turns):
                q = np.asarray(half_turns[k], dtype=float)
            else:
                q = rng.normal(size=4)
                q /= np.linalg.norm(q)
            m = quat_to_matrix(q)
            tr = m[0, 0] + m[1, 1] + m[2, 2]
            branches.add(
                "tr" if tr > 0 else int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))  # Shepperd's
            )
            bodies.append(_raw(rng.uniform(-3.0, 3.0, 3), q))
        pk = _packet(bodies, frame=k)
        _same(frame_from_6d(pk, index, 1.5, 1.25), reference_frame_from_6d(pk, index, 1.5, 1.25))
        checked += 1
    assert checked == 3000 and branches == {"tr", 0, 1, 2}


def test_lost_missing_and_absent_bodies_decode_as_before() -> None:
    good = _raw((0.5, -0.25, 1.0), (0.1, 0.2, 0.3, math.sqrt(1 - 0.14)))
    bodies = [good]
    for k in range(12):  # a NaN or an inf in each of the 12 floats
        for bad in (math.nan, math.inf, -math.inf):
            b = list(good)
            b[k] = bad
            bodies.append(tuple(b))
    bodies.append((math.inf, -math.inf, *good[2:]))  # inf - inf
    index: dict[str, int | None] = {f"b{i}": i for i in range(len(bodies))}
    index["absent"] = None
    index["beyond"] = len(bodies) + 3
    pk = _packet(bodies)
    got = frame_from_6d(pk, index, 2.0, 1.0)
    _same(got, reference_frame_from_6d(pk, index, 2.0, 1.0))
    assert got is not None
    assert [b.valid for b in got.bodies] == [True] + [False] * (len(bodies) + 1)


def test_no_6d_component_and_a_truncated_component() -> None:
    empty = encode_data_packet(1, 2, [], components=())
    pk = QRTPacket(empty[_HEADER.size :])
    assert frame_from_6d(pk, {"bar": 0}, 0.0, 0.0) is None
    assert reference_frame_from_6d(pk, {"bar": 0}, 0.0, 0.0) is None
    whole = encode_data_packet(1, 2, [(np.zeros(3), np.zeros(4), np.eye(3))] * 3)
    cut = QRTPacket(whole[_HEADER.size : -10])  # the last body is 10 bytes short
    with pytest.raises(struct.error):
        reference_frame_from_6d(cut, {"bar": 0}, 0.0, 0.0)
    with pytest.raises(struct.error):  # as before, even when only the first body is wanted
        frame_from_6d(cut, {"bar": 0}, 0.0, 0.0)
