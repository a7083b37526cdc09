"""Link work per control tick for both vehicles: 2 x send_rc + 2 x poll (numbers only).

Two simulated ArduCopters run in a child process (streaming HEARTBEAT 1 Hz, SYS_STATUS 1 Hz,
ATTITUDE 5 Hz, RC_CHANNELS 2 Hz as the links request), so the measured thread does only the
ground station's work; the measurement is `groundstation.bench.link_cost.link_tick_cost` (the one
`groundstation bench` prints: `LinkSink.send` of the flight's 18 channels). Reported: median,
90th and 99th percentile and max of the tick cost, plain and with MAVLink 2 signing.

What is the machine: the same ticks with no Python link code at all (`syscall_floor`), only
the system calls the work needs (2 x sendto of a pre-packed override to the two vehicles, one
poll(2) over both sockets). Back to back both are a few us; at 100 Hz each tick starts after
a 10 ms sleep with cold caches, and that cold start is what the floor shows.
Run: ``pytest tests/benchmarks/bench_links.py -s -m benchmark`` or
``python tests/benchmarks/bench_links.py``.
"""

from __future__ import annotations

import select
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from groundstation.bench.link_cost import link_tick_cost, relay_cost
from groundstation.config import Config, load_config
from groundstation.sim.sitl_process import LOOPBACK, SitlProcess

CHANNELS = (1500, 1500, 1400, 1500) + (65535,) * 4 + (0,) * 10


def syscall_floor(config: Config, ticks: int = 1000, rate_hz: float | None = 100.0) -> float:
    """p50 us of the link work's bare system calls per tick against the simulated vehicles."""
    with SitlProcess(config, ["--no-qtm", "--freeze"]) as sitl:
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in config.vehicles]
        poller = select.poll()
        frames = []
        for sock, v in zip(socks, config.vehicles, strict=True):
            sock.setblocking(False)
            poller.register(sock.fileno(), select.POLLIN)
            mav = m2.MAVLink(None, srcSystem=config.gcs.sysid, srcComponent=190)
            frame = mav.rc_channels_override_encode(v.sysid, 1, *CHANNELS).pack(mav)
            frames.append((bytes(frame), (LOOPBACK, sitl.ports.vehicles[v.name])))
        costs = np.empty(ticks)
        clock = time.perf_counter
        next_t = clock()
        try:
            for k in range(ticks):
                t0 = clock()
                for sock, (frame, addr) in zip(socks, frames, strict=True):
                    sock.sendto(frame, addr)
                poller.poll(0)
                costs[k] = clock() - t0
                if rate_hz is not None:
                    next_t += 1.0 / rate_hz
                    time.sleep(max(next_t - clock(), 0.0))
        finally:
            for sock in socks:
                sock.close()
    return float(np.percentile(costs * 1e6, 50))


def report() -> str:
    config = load_config(None, [])
    lines = ["link work per tick, both vehicles (2 x send_rc + 2 x poll), 1000 ticks:"]
    for signed, rate in ((False, 100.0), (True, 100.0), (False, None), (True, None)):
        r = link_tick_cost(config, 1000, rate_hz=rate, signed=signed)
        how = "100 Hz" if rate else "back to back"
        lines.append(
            f"  {'signed' if signed else 'unsigned'}, {how}: median {r['p50_us']:.1f} us, "
            f"p90 {r['p90_us']:.1f} us, p99 {r['p99_us']:.1f} us, max {r['max_us']:.1f} us "
            f"({r['messages_received']:.0f} messages received)"
        )
    r = link_tick_cost(config, 1000, rate_hz=100.0, forward=True)
    lines.append(
        f"  unsigned, 100 Hz, each vehicle forwarded to a second station: median "
        f"{r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us, mean {r['mean_us']:.1f} us; "
        f"relay {relay_cost():.2f} us per message"
    )
    for rate in (100.0, None):
        how = "100 Hz" if rate else "back to back"
        lines.append(
            f"  the machine (2 x sendto + 1 poll, no link code), {how}: median "
            f"{syscall_floor(config, 1000, rate):.1f} us"
        )
    return "\n".join(lines)


@pytest.mark.benchmark
def test_bench_links(capsys: pytest.CaptureFixture[str]) -> None:
    text = report()
    with capsys.disabled():
        print("\n" + text)


if __name__ == "__main__":
    print(report())
