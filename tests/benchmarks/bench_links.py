"""Link work per control tick for both vehicles: 2 x send_rc + 2 x poll (numbers only).

Two simulated ArduCopters run in a child process (streaming HEARTBEAT 1 Hz, SYS_STATUS 1 Hz,
ATTITUDE 5 Hz, RC_CHANNELS 2 Hz as the links request), so the measured thread does only the
ground station's work; the measurement is `groundstation.bench.measure.link_tick_cost` (the one
`groundstation bench` prints). Reported: median, 90th and 99th percentile and max of the tick
cost, plain and with MAVLink 2 signing.
Run: ``pytest tests/benchmarks/bench_links.py -s -m benchmark`` or
``python tests/benchmarks/bench_links.py``.
"""

from __future__ import annotations

import pytest

from groundstation.bench.measure import link_tick_cost
from groundstation.config import load_config


def report() -> str:
    config = load_config(None, [])
    lines = ["link work per tick, both vehicles (2 x send_rc + 2 x poll), 1000 ticks:"]
    for signed, rate in ((False, 100.0), (True, 100.0), (False, None)):
        r = link_tick_cost(config, 1000, rate_hz=rate, signed=signed)
        how = "100 Hz" if rate else "back to back"
        lines.append(
            f"  {'signed' if signed else 'unsigned'}, {how}: median {r['p50_us']:.1f} us, "
            f"p90 {r['p90_us']:.1f} us, p99 {r['p99_us']:.1f} us, max {r['max_us']:.1f} us "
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
