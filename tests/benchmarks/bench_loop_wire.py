"""The flight loop over loopback: tick latency p50 / p99 / max and deadline misses at 100, 200
and 500 Hz mocap (groundstation/bench/loop_wire.py, `measure_loop_wire`; reported, never asserted).

An emulated QTM and two simulated ArduCopters run in a child process; this process runs the
flight's parts: QualisysSource, FlightSource, the Loop with the config's pipeline and the
FlightSupervisor, LinkSink on two MAVLink links, the threaded recorder.
Run: ``python tests/benchmarks/bench_loop_wire.py [seconds]`` or
``pytest tests/benchmarks/bench_loop_wire.py -s -m benchmark``.
"""

from __future__ import annotations

import sys

import pytest

from groundstation.bench.loop_wire import format_loop_wire, measure_loop_wire
from groundstation.config import load_config, load_mission


def report(duration: float = 5.0) -> str:
    """The paper experiment's config, hovering at its first target, `duration` s per rate."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    results = [measure_loop_wire(config, mission, rate, duration) for rate in (100, 200, 500)]
    return format_loop_wire(results)


@pytest.mark.benchmark
def test_bench_loop_wire(capsys: pytest.CaptureFixture[str]) -> None:
    text = report()
    with capsys.disabled():
        print("\n" + text)


if __name__ == "__main__":
    print(report(float(sys.argv[1]) if len(sys.argv) > 1 else 5.0))
