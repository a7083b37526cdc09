"""Link work per control tick for both vehicles: 2 x send_rc + 2 x poll (numbers only).

Two simulated ArduCopters run in a child process (``python -m sitl``-style endpoints on
loopback, streaming HEARTBEAT 1 Hz, SYS_STATUS 1 Hz, ATTITUDE 5 Hz, RC_CHANNELS 2 Hz as the
links request), so the measured thread does only the ground station's work. Reported: median,
90th percentile and max of the tick cost, plain and with MAVLink 2 signing.
Run: ``pytest tests/benchmarks/bench_links.py -s -m benchmark`` or
``python tests/benchmarks/bench_links.py``.
"""

from __future__ import annotations

import multiprocessing as mp
import statistics
import tempfile
import time
from pathlib import Path

import pytest

from groundstation.links import MavlinkVehicleLink

KEY = bytes(range(7, 39))


def _serve(ports, ready, stop, key) -> None:
    from sitl.mavlink_vehicle import SimArduCopter

    sims = [SimArduCopter(k, ("127.0.0.1", 0), signing_key=key) for k in (1, 2)]
    ports.extend([s.address[1] for s in sims])
    ready.set()
    while not stop.is_set():
        for s in sims:
            s.service()
        time.sleep(0.001)
    for s in sims:
        s.close()


def tick_cost(signed: bool, ticks: int = 1000, rate_hz: float | None = 100.0) -> dict[str, float]:
    """us per tick (send_rc x 2 + poll x 2), over `ticks` ticks at `rate_hz` (None: back to
    back, hot caches)."""
    manager = mp.Manager()
    ports, ready, stop = manager.list(), mp.Event(), mp.Event()
    key = KEY if signed else None
    proc = mp.Process(target=_serve, args=(ports, ready, stop, key), daemon=True)
    proc.start()
    ready.wait(10)
    key_file = None
    if signed:
        key_file = Path(tempfile.gettempdir()) / f"bench_links_{proc.pid}.key"
        key_file.write_bytes(KEY)
    links = [
        MavlinkVehicleLink(f"udpout:127.0.0.1:{p}", k, signing_key_file=key_file, name=f"uav{k}")
        for k, p in zip((1, 2), list(ports), strict=True)
    ]
    try:
        for link in links:
            link.wait_heartbeat(5.0)
            link.request_streams()
        channels = (1500, 1500, 1400, 1500, 65535, 65535, 65535, 65535)
        costs = []
        next_t = time.perf_counter()
        for _ in range(ticks):
            t0 = time.perf_counter()
            for link in links:
                link.send_rc(channels)
            for link in links:
                link.poll()
            costs.append((time.perf_counter() - t0) * 1e6)
            for link in links:
                link.send_heartbeat_if_due()
            if rate_hz is not None:
                next_t += 1.0 / rate_hz
                time.sleep(max(next_t - time.perf_counter(), 0.0))
        received = sum(link.health().packets_received for link in links)
    finally:
        for link in links:
            link.close()
        stop.set()
        proc.join(5)
        if key_file is not None:
            key_file.unlink(missing_ok=True)
    costs.sort()
    return {
        "median_us": statistics.median(costs),
        "p90_us": costs[int(0.9 * len(costs))],
        "max_us": costs[-1],
        "messages_received": float(received),
    }


def report() -> str:
    lines = ["link work per tick, both vehicles (2 x send_rc + 2 x poll), 1000 ticks:"]
    for signed, rate in ((False, 100.0), (True, 100.0), (False, None)):
        r = tick_cost(signed, rate_hz=rate)
        how = "100 Hz" if rate else "back to back"
        lines.append(
            f"  {'signed' if signed else 'unsigned'}, {how}: median {r['median_us']:.1f} us, "
            f"p90 {r['p90_us']:.1f} us, max {r['max_us']:.1f} us "
            f"({r['messages_received']:.0f} messages received)"
        )
    return "\n".join(lines)


@pytest.mark.benchmark
def test_bench_links(capsys: pytest.CaptureFixture[str]) -> None:
    text = report()
    with capsys.disabled():
        print("\n" + text)


if __name__ == "__main__":
    print(report())
