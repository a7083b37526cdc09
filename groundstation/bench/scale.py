"""`groundstation bench`'s rows for issue 14's aims: the compiled plant (first-run compile
time and the cached load), the elastic (Tognon) simulation's speed, the Monte Carlo sweep's
cost per run, the memory a simulated run keeps per minute of flight, and the log size of a
30-minute flight. Reported, never asserted (docs/benchmarks.md).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import tracemalloc

from groundstation.config import Config, Mission, load_config, load_mission
from sitl.paths import configs_dir

__all__ = [
    "TOGNON_CONFIG",
    "kernel_compile_time",
    "memory_growth",
    "monte_carlo_cost",
    "tognon_speed",
]

TOGNON_CONFIG = "tognon_table1.yaml"
"""The packaged config of the elastic plant (T Table I) the Tognon row flies."""

_SIM_ONCE = (
    "import time\n"
    "from groundstation.config import load_config, load_mission\n"
    "from groundstation.sim.rigid import run_simulation\n"
    "c = load_config(None)\n"
    "m = load_mission(c.mission_path())\n"
    "t = time.perf_counter()\n"
    "run_simulation(c, m, duration=0.05)\n"
    "print(time.perf_counter() - t)\n"
)


def kernel_compile_time() -> dict[str, float]:
    """s for the first 0.05 s fast simulation in a fresh process: with an empty numba cache
    ("cold": the plant's kernels are compiled and written to the cache) and again with that
    cache ("cached": loaded). The cache normally lives in the package's __pycache__."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="gs-bench-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for key in ("cold", "cached"):
            run = subprocess.run(
                [sys.executable, "-c", _SIM_ONCE], env=env, capture_output=True, text=True
            )
            out[key] = float(run.stdout.strip().splitlines()[-1]) if run.returncode == 0 else -1.0
    return out


def tognon_speed(duration: float) -> dict[str, float]:
    """The elastic fast simulation (the packaged Tognon config and mission, no log) over
    `duration` s: real-time factor by wall and by this process's CPU time."""
    from groundstation.sim.rigid import run_simulation

    config = load_config(configs_dir() / TOGNON_CONFIG)
    mission = load_mission(config.mission_path())
    run_simulation(config, mission, duration=0.05)  # compile the kernels first
    cpu = time.process_time()
    r = run_simulation(config, mission, duration=duration)
    cpu = time.process_time() - cpu
    return {"rtf": r.real_time_factor, "rtf_cpu": duration / cpu if cpu > 0 else float("inf")}


def monte_carlo_cost(config: Config, mission: Mission, runs: int, workers: int) -> dict:
    """`run_monte_carlo` of `runs` full missions on `workers` local processes: wall s,
    s per run per worker, and the wall time 1000 runs would take at that rate."""
    from groundstation.analysis.montecarlo import run_monte_carlo

    r = run_monte_carlo(config, runs, workers=workers, progress=False, mission=mission)
    per_run = r.wall_time * r.workers / runs
    return {
        "wall": r.wall_time,
        "workers": float(r.workers),
        "per_run": per_run,
        "for_1000": 1000 * per_run / r.workers,
        "success_rate": r.success_rate,
    }


def memory_growth(config: Config, mission: Mission, short: float, long: float) -> dict:
    """Peak Python heap (tracemalloc, MB) of a fast simulation without a log of `short` and of
    `long` simulated s, and the growth per simulated minute between them."""
    from groundstation.sim.rigid import run_simulation

    run_simulation(config, mission, duration=0.05)  # imports and kernels outside the count
    peaks = []
    for d in (short, long):
        tracemalloc.start()
        run_simulation(config, mission, duration=d)
        peaks.append(tracemalloc.get_traced_memory()[1] / 1e6)
        tracemalloc.stop()
    per_min = (peaks[1] - peaks[0]) / ((long - short) / 60.0)
    return {"short": peaks[0], "long": peaks[1], "per_minute": per_min}
