"""`groundstation bench`'s rows for the project's scale aims: the compiled plant (first-run
compile time and the cached load), the elastic (Tognon) simulation's speed, the Monte Carlo
sweep's cost per run, and the peak memory and log size of a simulated flight as it gets
longer. Reported, never asserted (docs/benchmarks.md).
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping

from groundstation.bench.table import Aim, Row
from groundstation.config import Config, Mission, load_config, load_mission, with_overrides
from sitl.paths import configs_dir

__all__ = [
    "TOGNON_CONFIG",
    "kernel_compile_time",
    "monte_carlo_cost",
    "scale_rows",
    "sim_footprint",
    "tognon_speed",
]

TOGNON_CONFIG = "tognon_table1.yaml"
"""The packaged config of the elastic plant (T Table I) the Tognon row flies."""

_SIM_ONCE = (
    "import time\n"
    "from groundstation.config import load_config, load_mission\n"
    "c = load_config(None)\n"
    "m = load_mission(c.mission_path())\n"
    "t = time.perf_counter()\n"
    "from groundstation.sim.rigid import run_simulation\n"
    "run_simulation(c, m, duration=0.05)\n"
    "print(time.perf_counter() - t)\n"
)
"""A new process's first 0.05 s simulation, the simulation's import included (numba's import
and start-up and the kernels' compile or load happen there or in building the pipeline)."""


def kernel_compile_time(cold: bool = True) -> dict[str, float]:
    """s for the first 0.05 s fast simulation in a fresh process, importing the simulation
    included (`_SIM_ONCE`): with an empty numba cache ("cold": the kernels are compiled and
    written to the cache) and again with that cache ("cached": loaded). Without `cold`,
    "cached" alone, from the package's own cache (in its __pycache__, filled by this
    process's earlier runs), and "cold" NaN."""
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


def scale_rows(
    config: Config,
    mission: Mission,
    sizes: Mapping[str, float],
    say: Callable[[str], None],
    aims: list[Aim] | None = None,
) -> list[Row]:
    """The compiled plant's compile time, the Tognon simulation, the Monte Carlo sweep and
    the peak memory and log size of longer simulations, with their aims (appended to
    `aims`)."""
    aims = [] if aims is None else aims
    rows = []
    say("plant kernels: compile time ...")
    k = kernel_compile_time(cold=bool(sizes.get("compile", 1)))
    cold = "--" if math.isnan(k["cold"]) else f"{k['cold']:.2f}"
    rows.append(
        (
            "plant kernels: first run / cached",
            f"{cold} / {k['cached']:.2f}",
            "s",
            "the first 0.05 s simulation in a new process, its imports included: numba "
            "compiles the kernels and caches them on disk / later runs load them"
            + (" (the compile: the full bench)" if cold == "--" else ""),
        )
    )
    say("Tognon simulation ...")
    tognon_s = float(sizes.get("tognon", 5.0))
    tg = tognon_speed(tognon_s)
    aims.append(Aim(f"Tognon simulation, {tognon_s:g} s", tg["rtf"], "x", ">=", 100.0))
    rows.append(
        (
            "Tognon simulation RTF",
            f"{tg['rtf']:.0f}",
            "x real time",
            f"elastic plant (configs/{TOGNON_CONFIG}), no log, {tognon_s:g} s "
            f"({tg['rtf_cpu']:.0f}x by this process's CPU time) (aim: >= 100x)",
        )
    )
    runs = int(sizes.get("mc_runs", 2))
    workers = min(2, os.cpu_count() or 1, runs)
    say("Monte Carlo ...")
    mc = monte_carlo_cost(config, mission, runs, workers)
    aims.append(Aim("Monte Carlo, 1000 runs (from a sample)", mc["for_1000"], "s", "<", 180.0))
    rows.append(
        (
            "Monte Carlo, 1000 runs (from a sample)",
            f"{mc['for_1000']:.0f}",
            "s",
            f"start-up {mc['startup']:.1f} s + 1000 x {mc['per_run']:.3f} s / "
            f"{mc['workers']:.0f} processes; from {runs} runs of the {mission.duration:g} s "
            f"mission in {mc['wall']:.1f} s; by the runs' CPU time {mc['for_1000_cpu']:.0f} s "
            "(aim: < 180 s on 2 cores)",
        )
    )
    rows.append(
        (
            "  Monte Carlo per run: setup + flight",
            f"{1e3 * mc['setup']:.0f} + {1e3 * mc['flight']:.0f}",
            "ms",
            f"setup: draw, linear certificate, assembly; flight: {mc['ticks']:.0f} ticks x "
            f"{mc['tick_us']:.1f} us (1000 runs in 180 s on 2 cores: setup + flight "
            "< 0.35 s per run)",
        )
    )
    say("memory and log size of longer simulations ...")
    short, long = float(sizes.get("mem", 120.0)), float(sizes.get("mem_long", 240.0))
    # a pack that lasts: the default one's battery failsafe ends a sim at 731 s
    lasting = with_overrides(
        config,
        ["sim.battery.thrust_loss_per_minute=0.0", "sim.battery.capacity_minutes=1000.0"],
    )
    fp = sim_footprint(lasting, mission, (short, long))
    how = "measured" if long == 1800.0 else "extended linearly to 1800 s"
    aims.append(Aim("30-min sim peak RSS over a 2-min one", fp["rss_growth"], "MB", "<", 20.0))
    aims.append(Aim("30-min sim log", fp["log_at"], "MB", "<", 200.0))
    span = f"fresh processes flying {short:g} s and {long:g} s with the log (a pack that lasts)"
    rows.append(
        (
            "sim peak RSS growth",
            f"{fp['rss_per_min']:.2f}",
            "MB/min",
            f"{span}: peak RSS {fp['rss_short']:.1f} / {fp['rss_long']:.1f} MB; "
            f"{fp['rss_growth']:.1f} MB more at 30 min than at 2 min ({how}) (aim: < 20 MB)",
        )
    )
    rows.append(
        (
            "sim log size, 30 min",
            f"{fp['log_at']:.0f}",
            "MB",
            f"{span}: {fp['log_short']:.1f} / {fp['log_long']:.1f} MB ({how}) (aim: < 200 MB)",
        )
    )
    return rows
