"""Mocap sources: per-frame cost (receive + decode + assemble) and loopback latency.

Reports numbers only. The decode costs are `groundstation.bench.mocap_cost.qtm_decode_cost` and
`udp_receive_cost` (what `groundstation bench` prints).
Run: ``pytest tests/benchmarks/bench_mocap.py -s -m benchmark``
(or ``python tests/benchmarks/bench_mocap.py``).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from groundstation.bench.mocap_cost import qtm_decode_cost, udp_receive_cost
from mocap.qualisys import QualisysSource
from mocap.udp import UdpPoseSource
from sitl.wire.qtm_server import QtmServer
from sitl.wire.udp_server import UdpPoseServer

BODIES = ("bar", "uav1", "uav2")
NAMES = {b: b for b in BODIES}
Q = (0.1, 0.2, 0.3, math.sqrt(1 - 0.14))


def truth(t: float) -> dict:
    return {b: ((math.sin(t + k), math.cos(t), 1.0 + k), Q) for k, b in enumerate(BODIES)}


def _latency_stats(frames: list) -> dict:
    lat = np.array([f.receive_time - f.capture_time for f in frames]) * 1e3
    numbers = [f.frame_number for f in frames]
    span = numbers[-1] - numbers[0] + 1
    rate = (len(frames) - 1) / (frames[-1].capture_time - frames[0].capture_time)
    return {
        "frames": len(frames),
        "missed": span - len(frames),
        "rate_hz": rate,
        "median_ms": float(np.median(lat)),
        "p99_ms": float(np.percentile(lat, 99)),
        "max_ms": float(lat.max()),
    }


def _collect(gen, seconds: float) -> list:
    frames = []
    end = time.monotonic() + seconds
    for f in gen:
        frames.append(f)
        if time.monotonic() > end:
            break
    return frames


def qtm_latency(rate_hz: float, seconds: float = 2.0) -> dict:
    """Loopback latency capture -> PoseFrame out of QualisysSource.frames()."""
    with QtmServer(BODIES, truth, port=0, rate_hz=rate_hz) as srv:
        src = QualisysSource("127.0.0.1", srv.port, body_names=NAMES, clock_offset=0.0)
        try:
            frames = _collect(src.frames(), seconds)
        finally:
            src.close()
    return _latency_stats(frames[5:])


def udp_latency(rate_hz: float, seconds: float = 2.0) -> dict:
    """Loopback latency capture -> PoseFrame out of UdpPoseSource.frames()."""
    src = UdpPoseSource(body_names=NAMES, clock_offset=0.0)
    srv = UdpPoseServer(src.address, BODIES, truth, rate_hz=rate_hz).start()
    result: list = []
    th = threading.Thread(target=lambda: result.extend(_collect(src.frames(0.01), seconds)))
    th.start()
    th.join()
    srv.stop()
    src.close()
    return _latency_stats(result[5:])


def report() -> str:
    lines = [
        f"QTM decode+assemble (qtm_rt Receiver, frame_from_6d): {qtm_decode_cost():6.2f} us/frame",
        f"UDP receive+decode+assemble (UdpPoseSource.receive):  {udp_receive_cost():6.2f} us/frame",
        "source rate  frames missed  rate_hz  median_ms  p99_ms  max_ms",
    ]
    for name, fn in (("QTM", qtm_latency), ("UDP", udp_latency)):
        for rate in (100.0, 200.0, 500.0):
            s = fn(rate)
            lines.append(
                f"{name:6s} {rate:4.0f}  {s['frames']:6d} {s['missed']:6d}  {s['rate_hz']:7.1f}"
                f"  {s['median_ms']:9.3f}  {s['p99_ms']:6.3f}  {s['max_ms']:6.3f}"
            )
    return "\n".join(lines)


@pytest.mark.benchmark
def test_bench_mocap(capsys: pytest.CaptureFixture[str]) -> None:
    text = report()
    with capsys.disabled():
        print("\n" + text)


if __name__ == "__main__":
    print(report())
