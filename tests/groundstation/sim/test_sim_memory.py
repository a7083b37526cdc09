"""Issue 14 item 5: the fast simulation's memory does not grow with the flight's length.

A 30-minute `groundstation sim` must peak within 20 MB of a 2-minute one. Checked here at a
twentieth of the cost: the peak of Python's allocations (tracemalloc) over 10 s and over
100 s of the paper experiment, without the log, the growth extrapolated linearly to 30
minutes.
(Measured: 8 bytes a tick, the loop's latency array; a fresh process's peak RSS is 146.3 MB for
2 minutes and 147.8 MB for 30, tests/benchmarks/bench_sim.py --memory.)
"""

from __future__ import annotations

import tracemalloc

import pytest

from groundstation.config import load_config, load_mission
from groundstation.sim.rigid import run_simulation


def _peak(duration: float) -> int:
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    tracemalloc.start()
    try:
        run_simulation(config, mission, duration=duration)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_a_longer_simulation_does_not_hold_more_memory():
    config = load_config(None, [])
    run_simulation(config, load_mission(config.mission_path()), duration=1.0)  # compile first
    short, long = _peak(10.0), _peak(100.0)
    growth_30_min = (long - short) / 90.0 * (1800.0 - 120.0)
    assert growth_30_min < 20e6, f"{short / 1e6:.2f} MB -> {long / 1e6:.2f} MB"
    assert long - short < 64 * 9000  # bytes a tick: no per-tick summaries or memos kept
