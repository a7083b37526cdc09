"""Speed of the fast simulation (`groundstation sim`): RTF with and without the MCAP log and
µs per tick per stage (reported, never asserted; groundstation/bench/sim_speed.py).

Run: ``python tests/benchmarks/bench_sim.py`` or ``pytest tests/benchmarks/bench_sim.py -s``.
"""

from __future__ import annotations

import pytest

from groundstation.bench.sim_speed import format_measurement, measure_sim
from groundstation.config import load_config, load_mission


def report(duration: float | None = None) -> None:
    """The paper experiment (the packaged config and mission), 120 s by default."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    print(format_measurement(measure_sim(config, mission, duration)))


@pytest.mark.benchmark
def test_report_sim_speed():
    report()


if __name__ == "__main__":
    report()
