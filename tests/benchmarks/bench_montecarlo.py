"""Cost of `groundstation check --monte-carlo N` (groundstation/analysis/montecarlo.py): the
workers' start-up, each run's setup (draw, linear certificate, assembly) and flight, and 1000
runs extended from them (reported, never asserted; groundstation/bench/scale.py).

Run: ``python tests/benchmarks/bench_montecarlo.py [RUNS [WORKERS]]`` or
``pytest tests/benchmarks/bench_montecarlo.py -s``.
"""

from __future__ import annotations

import sys

import pytest

from groundstation.bench.scale import monte_carlo_cost
from groundstation.config import load_config, load_mission


def report(runs: int = 20, workers: int = 2) -> None:
    """The paper experiment's sweep (the packaged config and mission)."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    mc = monte_carlo_cost(config, mission, runs, workers)
    print(
        f"monte carlo, {runs} runs of the {mission.duration:g} s mission on "
        f"{mc['workers']:.0f} processes: {mc['wall']:.1f} s wall "
        f"(success {100 * mc['success_rate']:.0f} %)\n"
        f"  start-up        {mc['startup']:7.2f} s  (spawn, imports, loading the kernels)\n"
        f"  setup per run   {1e3 * mc['setup']:7.1f} ms (draw, certificate, assembly)\n"
        f"  flight per run  {mc['flight']:7.3f} s  ({mc['ticks']:.0f} ticks x "
        f"{mc['tick_us']:.1f} us)\n"
        f"  CPU per run     {mc['cpu']:7.3f} s\n"
        f"  1000 runs       {mc['for_1000']:7.0f} s  (by CPU time {mc['for_1000_cpu']:.0f} s; "
        "aim: < 180 s on 2 cores)"
    )


@pytest.mark.benchmark
def test_report_monte_carlo():
    report()


if __name__ == "__main__":
    report(*(int(a) for a in sys.argv[1:3]))
