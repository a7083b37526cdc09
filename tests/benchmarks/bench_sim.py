"""Speed of the fast simulation (`groundstation sim`): RTF with and without the MCAP log and
µs per tick per stage (reported, never asserted; groundstation/bench/sim_speed.py); and its
peak memory (RSS of a fresh process) for 2 and 30 simulated minutes, with and without the log.

Run: ``python tests/benchmarks/bench_sim.py [--memory]`` or
``pytest tests/benchmarks/bench_sim.py -s``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from groundstation.bench.sim_speed import format_measurement, measure_sim
from groundstation.config import load_config, load_mission


def report(duration: float | None = None) -> None:
    """The paper experiment (the packaged config and mission), 120 s by default."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    print(format_measurement(measure_sim(config, mission, duration)))


_PEAK = """
import resource, sys
from pathlib import Path
from groundstation.config import load_config, load_mission
from groundstation.sim.rigid import run_simulation
config = load_config(None, [])
mission = load_mission(config.mission_path())
log = Path(sys.argv[2]) if len(sys.argv) > 2 else None
run_simulation(config, mission, log_path=log, duration=float(sys.argv[1]))
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def peak_rss_mb(duration: float, log: Path | None) -> float:
    """Peak RSS (MB) of a fresh process that runs `duration` s of the fast simulation."""
    args = [sys.executable, "-c", _PEAK, str(duration)] + ([str(log)] if log else [])
    out = subprocess.run(args, capture_output=True, text=True, check=True, env=os.environ)
    return int(out.stdout.split()[-1]) / 1024.0


def memory_report(durations: tuple[float, float] = (120.0, 1800.0)) -> None:
    """Peak RSS of 2 and 30 simulated minutes (the aim: within 20 MB of each other)."""
    with tempfile.TemporaryDirectory(prefix="gs-mem-") as tmp:
        for with_log in (False, True):
            peaks = []
            for d in durations:
                log = Path(tmp) / f"{d:.0f}.mcap" if with_log else None
                peaks.append(peak_rss_mb(d, log))
                size = f", log {log.stat().st_size / 1e6:.0f} MB" if log else ""
                print(
                    f"{d:6.0f} s {'with' if with_log else 'without'} log: {peaks[-1]:6.1f} MB{size}"
                )
                if log:
                    log.unlink()
            print(f"  growth: {peaks[1] - peaks[0]:+.1f} MB")


@pytest.mark.benchmark
def test_report_sim_speed():
    report()


if __name__ == "__main__":
    memory_report() if "--memory" in sys.argv else report()
