"""`groundstation bench`: the mocap decode cost per frame, QTM (no socket) and the UDP pose
stream (on a loopback socket), for three bodies."""

from __future__ import annotations

import math
import socket
import time
from typing import Any

import numpy as np

from groundstation.bench.table import Aim, Row

__all__ = ["mocap_rows", "qtm_decode_cost", "udp_receive_cost"]

_BODIES = ("bar", "uav1", "uav2")
_Q = (0.1, 0.2, 0.3, math.sqrt(1 - 0.14))


def _mocap_truth(t: float) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
    return {b: ((math.sin(t + k), math.cos(t), 1.0 + k), _Q) for k, b in enumerate(_BODIES)}


def qtm_decode_cost(n: int = 20_000) -> float:
    """us per frame: qtm_rt's framing and 6D packet parse + our `frame_from_6d` assembly
    (three bodies), on one prebuilt data packet of the emulator's encoder."""
    from qtm_rt import Receiver
    from qtm_rt.packet import QRTPacketType

    from mocap.geometry import quat_to_matrix
    from mocap.qualisys import frame_from_6d
    from sitl.wire.qtm_server import encode_data_packet

    poses = [
        (np.array(p), np.array(q), quat_to_matrix(np.array(q)))
        for p, q in _mocap_truth(0.3).values()
    ]
    data = encode_data_packet(123, 1, poses, ("6d",))
    index = {b: i for i, b in enumerate(_BODIES)}
    out: list[Any] = []
    rx = Receiver({QRTPacketType.PacketData: lambda pk: out.append(frame_from_6d(pk, index, 0, 0))})
    t0 = time.perf_counter()
    for _ in range(n):
        rx.data_received(data)
    dt = time.perf_counter() - t0
    if len(out) != n:
        raise RuntimeError(f"qtm_rt decoded {len(out)} of {n} frames")
    return dt / n * 1e6


def udp_receive_cost(n: int = 20_000, batch: int = 100) -> float:
    """us per frame: recvfrom + decode + checks + PoseFrame assembly of `UdpPoseSource` on a
    real loopback socket (frames sent in batches of `batch`, the send not counted)."""
    from mocap.frames import BodyPose
    from mocap.udp import UdpPoseSource, encode_frame

    src = UdpPoseSource(body_names={b: b for b in _BODIES}, clock_offset=0.0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bodies = [BodyPose(b, np.array(p), np.array(q)) for b, (p, q) in _mocap_truth(0.3).items()]
    spent, got, k = 0.0, 0, 0
    try:
        while got < n:
            for _ in range(batch):
                k += 1
                tx.sendto(encode_frame(k, 0.01 * k, bodies), src.address)
            t0 = time.perf_counter()
            end = t0 + 5.0
            while src.stats.received < k and time.perf_counter() < end:
                got += len(src.receive())
            spent += time.perf_counter() - t0
            if src.stats.received < k:
                raise RuntimeError("UDP frames lost on loopback")
    finally:
        tx.close()
        src.close()
    return spent / got * 1e6


def mocap_rows(frames: int, aims: list[Aim]) -> list[Row]:
    """Both decode costs over `frames` frames (the QTM one's aim appended to `aims`)."""
    qtm_us = qtm_decode_cost(frames)
    aims.append(Aim("QTM frame decode", qtm_us, "us", "<", 30.0))
    return [
        (
            "mocap decode per frame, QTM",
            f"{qtm_us:.1f}",
            "us",
            "qtm_rt packet parse + PoseFrame of 3 bodies (no socket) (aim: < 30 us)",
        ),
        (
            "mocap receive+decode per frame, UDP",
            f"{udp_receive_cost(frames):.1f}",
            "us",
            "recvfrom + decode + checks + PoseFrame on a loopback socket",
        ),
    ]
