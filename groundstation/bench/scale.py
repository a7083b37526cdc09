"""`groundstation bench`'s rows for issue 14's aims: the compiled plant (first-run compile
time and the cached load), the elastic (Tognon) simulation's speed, the Monte Carlo sweep's
cost per run, and the peak memory and log size of a simulated flight as it gets longer.
Reported, never asserted (docs/benchmarks.md).
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import tempfile
import time

from groundstation.config import Config, Mission, load_config, load_mission
from sitl.paths import configs_dir

__all__ = [
    "TOGNON_CONFIG",
    "kernel_compile_time",
    "monte_carlo_cost",
    "sim_footprint",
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


def kernel_compile_time(cold: bool = True) -> dict[str, float]:
    """s for the first 0.05 s fast simulation in a fresh process: with an empty numba cache
    ("cold": the kernels are compiled and written to the cache) and again with that cache
    ("cached": loaded). Without `cold`, "cached" alone, from the package's own cache (in its
    __pycache__, filled by this process's earlier runs), and "cold" NaN."""
    out = {"cold": math.nan}
    with tempfile.TemporaryDirectory(prefix="gs-bench-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache} if cold else None
        for key in ("cold", "cached") if cold else ("cached",):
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
    """`run_monte_carlo` of `runs` full missions on `workers` local processes, and what 1000
    runs would take on them: the measured start-up (spawning, imports, loading the kernels)
    plus 1000 x the mean run (setup: draw, certificate, assembly; flight: the loop) over the
    workers, as if they ran in parallel without slowing each other. Returns wall, workers,
    startup, setup, flight (s), ticks (per run), tick_us (flight per tick), per_run
    (setup + flight), for_1000 (s), cpu (a run's CPU s), for_1000_cpu (s, from the CPU time,
    which a busy machine inflates less) and success_rate."""
    from groundstation.analysis.montecarlo import run_monte_carlo

    r = run_monte_carlo(config, runs, workers=workers, progress=False, mission=mission)
    setup, flight, cpu = r.mean_times()
    ticks = round(mission.duration * config.mocap.rate) + 1
    return {
        "wall": r.wall_time,
        "workers": float(r.workers),
        "startup": r.startup,
        "setup": setup,
        "flight": flight,
        "ticks": float(ticks),
        "tick_us": 1e6 * flight / ticks,
        "per_run": setup + flight,
        "for_1000": r.startup + 1000 * (setup + flight) / r.workers,
        "cpu": cpu,
        "for_1000_cpu": r.startup + 1000 * cpu / r.workers,
        "success_rate": r.success_rate,
    }


_SIM_FOOTPRINT = (
    "import pickle, resource, sys\n"
    "from groundstation.sim.rigid import run_simulation\n"
    "config, mission = pickle.loads(open(sys.argv[1], 'rb').read())\n"
    "run_simulation(config, mission, log_path=sys.argv[2], duration=float(sys.argv[3]))\n"
    "try:\n"
    "    status = open('/proc/self/status').read().split('VmHWM:')[1]\n"
    "    print(int(status.split()[0]) / 1024)\n"
    "except (OSError, IndexError):\n"
    "    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)\n"
)
"""A fresh process's simulation with its log, printing its peak RSS (MB): the VmHWM of its
own memory map (getrusage's ru_maxrss where there is no /proc would also count what the
parent held when it forked the child)."""


def _peak_rss_of(args: list[str]) -> float:
    """The peak RSS (MB) the child process running `args` prints last."""
    run = subprocess.run(args, capture_output=True, text=True)
    if run.returncode != 0:
        lines = run.stderr.strip().splitlines()
        raise RuntimeError(f"the simulation child failed: {(lines or ['?'])[-1]}")
    return float(run.stdout.split()[-1])


def sim_footprint(
    config: Config, mission: Mission, durations: tuple[float, float], at: float = 1800.0
) -> dict:
    """Peak RSS (MB, `_SIM_FOOTPRINT`) and log size (MB) of two fresh processes that each
    fly the fast simulation with its MCAP log, as `groundstation sim` does, for `durations`
    (short, long) simulated s; the growth per simulated minute between them, and both
    extrapolated linearly to `at` s (a memory that fills to a bound is overestimated).
    Returns short_s, long_s, rss_short, rss_long, rss_per_min, rss_growth (MB more at `at`
    than at 120 s), log_short, log_long, log_at (MB)."""
    short, long = durations
    with tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp:
        setup = os.path.join(tmp, "setup.pickle")
        with open(setup, "wb") as f:
            pickle.dump((config, mission), f)
        rss, size = [], []
        for d in (short, long):
            log = os.path.join(tmp, f"footprint-{d:g}s.mcap")
            rss.append(_peak_rss_of([sys.executable, "-c", _SIM_FOOTPRINT, setup, log, str(d)]))
            size.append(os.path.getsize(log) / 1e6)
    minutes = (long - short) / 60.0
    rss_rate = (rss[1] - rss[0]) / minutes
    log_rate = (size[1] - size[0]) / (long - short)
    return {
        "short_s": short,
        "long_s": long,
        "rss_short": rss[0],
        "rss_long": rss[1],
        "rss_per_min": rss_rate,
        "rss_growth": rss_rate * (at - 120.0) / 60.0,
        "log_short": size[0],
        "log_long": size[1],
        "log_at": size[1] + log_rate * (at - long),
    }
