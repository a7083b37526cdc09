"""`groundstation bench`: how fast the ground station runs on this machine, in one table.

What is measured, in this order (wall time on this machine; reported, never asserted), each
by its own module:

1. the flight loop over loopback at 100, 200 and 500 Hz: the flight `fly` flies against
   ``python -m sitl``, its tick latency and its split (`groundstation.bench.loop_wire`);
2. the same at 100 Hz with the log teed to a live Foxglove client
   (`groundstation.bench.live_client`), and with each vehicle forwarded to a second station
   (`groundstation.bench.loop_wire.forward_rows`);
3. the fast simulation's real-time factor with and without the log, and where a tick's time
   goes (`groundstation.bench.sim_speed`);
4. the link work per tick for both vehicles, plain, signed and forwarding, and the forward's
   relay per message (`groundstation.bench.link_cost`);
5. the mocap decode cost per frame, QTM and UDP (`groundstation.bench.mocap_cost`);
6. the estimator's velocity error against the simulation's truth
   (`groundstation.bench.estimator_error`);
7. the replay's speed and the recorder's cost per tick for each writer
   (`groundstation.bench.log_cost`);
8. the plant kernels' compile time, the Tognon simulation, the Monte Carlo sweep, and the
   peak memory and log size of longer simulations (`groundstation.bench.scale`);
9. with a firmware binary, the firmware world's step, lockstep wait and headroom with two
   ArduPilot processes (`groundstation.bench.firmware_lockstep`).

A closing table sets each of the project's aims beside its measured number
(`groundstation.bench.table.format_aims`; the aims: docs/benchmarks.md).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType

from groundstation.bench.estimator_error import estimator_rows
from groundstation.bench.firmware_lockstep import firmware_rows
from groundstation.bench.link_cost import link_rows
from groundstation.bench.live_client import live_client_rows
from groundstation.bench.log_cost import recorder_rows, replay_rows
from groundstation.bench.loop_wire import forward_rows, loop_rows, measure_loop_wire
from groundstation.bench.mocap_cost import mocap_rows
from groundstation.bench.scale import scale_rows
from groundstation.bench.sim_speed import sim_rows
from groundstation.bench.table import Aim, Row, format_aims, format_rows, machine_line
from groundstation.config import Config, Mission

__all__ = ["FULL_SIZES", "QUICK_SIZES", "run_bench"]

QUICK_SIZES: Mapping[str, float] = MappingProxyType(
    {"loop": 1.5, "sim": 20.0, "sim_rtf": 0.0, "replay": 20.0, "link_ticks": 200,
     "decode": 5000, "rec": 3.0, "tognon": 5.0, "mc_runs": 2, "mem": 120.0, "mem_long": 240.0,
     "compile": 0, "firmware": 10.0}
)  # fmt: skip
"""`run_bench(quick=True)`: s of each loop rate, simulated s of the instrumented fast
simulation and of the estimator's error, simulated s of the fast simulation's real-time
factors (0: the whole mission), replayed s, link ticks, decoded frames, simulated s of
recorder input, and the sizes of `scale_rows` (compile 0: the kernels' cached load alone,
without a cold compile)."""
FULL_SIZES: Mapping[str, float] = MappingProxyType(
    {"loop": 5.0, "sim": 120.0, "sim_rtf": 0.0, "replay": 60.0, "link_ticks": 500,
     "decode": 20000, "rec": 10.0, "tognon": 20.0, "mc_runs": 8, "mem": 120.0,
     "mem_long": 1800.0, "compile": 1, "firmware": 30.0}
)  # fmt: skip
"""`run_bench()`: the same, full length (tognon: simulated s of the elastic plant; mc_runs:
Monte Carlo runs of the whole mission; mem, mem_long: the simulated s of the two fresh
processes of the memory and log-size rows: 2 and 30 minutes, the aim measured as it is
stated; the quick bench extends 2 and 4 minutes to 30; compile 1: the kernels' compile in
an empty numba cache too; firmware: wall s of the firmware world's lockstep)."""


def _progress(line: str) -> None:
    import sys

    print(line, file=sys.stderr, flush=True)


def run_bench(
    config: Config,
    mission: Mission,
    quick: bool = False,
    echo: Callable[[str], None] | None = _progress,
    sizes: Mapping[str, float] | None = None,
    firmware: Path | None = None,
) -> str:
    """Every measurement of the module docstring, as `groundstation bench` prints it: a
    header line with the date, CPUs and load, the table, a blank line and the table of the
    aims (`format_aims`).

    quick: `QUICK_SIZES` instead of `FULL_SIZES`; sizes: replaces some of them (tests).
    firmware: ArduPilot's arducopter SITL binary for the firmware world's rows (None: a row
    saying they were skipped).
    echo: called with a line as each measurement starts (default: stderr), or None.
    """
    say = echo or (lambda _s: None)
    sizes = {**(QUICK_SIZES if quick else FULL_SIZES), **(sizes or {})}
    rows: list[Row] = []
    aims: list[Aim] = []
    header = machine_line()

    loops = []
    for rate in (100.0, 200.0, 500.0):
        say(f"loop over loopback at {rate:.0f} Hz ...")
        loops.append(measure_loop_wire(config, mission, rate, sizes["loop"]))
    rows += loop_rows(loops)
    aims.append(Aim("tick compute p50, 100 Hz", loops[0].compute_p50 * 1e6, "us", "<", 100.0))
    say("loop over loopback at 100 Hz with a live Foxglove client ...")
    rows += live_client_rows(config, mission, sizes["loop"], loops[0])
    say("loop over loopback at 100 Hz forwarding to second stations ...")
    rows += forward_rows(config, mission, sizes["loop"], loops[0])
    say("fast simulation ...")
    rows += sim_rows(config, mission, sizes["sim_rtf"] or None, sizes["sim"], aims)
    say("link work per tick ...")
    rows += link_rows(config, int(sizes["link_ticks"]), aims)
    say("mocap decode ...")
    rows += mocap_rows(int(sizes["decode"]), aims)
    say("estimator ...")
    rows += estimator_rows(config, mission, sizes["sim"])
    say("replay ...")
    rows += replay_rows(config, mission, sizes["replay"], aims)
    say("recorder ...")
    rows += recorder_rows(config, mission, sizes["rec"], aims)
    rows += scale_rows(config, mission, sizes, say, aims)
    say("firmware world ...")
    rows += firmware_rows(config, firmware, sizes["firmware"])
    return header + "\n" + format_rows(rows) + "\n\n" + format_aims(aims)
