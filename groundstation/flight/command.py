"""`groundstation fly` and `groundstation sim --wire` as commands: the run, its summary."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from groundstation.config import Config, Mission
from groundstation.console.panel import format_event
from groundstation.console.style import styled_printer
from groundstation.flight.sequence import FlightHistory, fly
from groundstation.logs.live import start_live
from groundstation.logs.names import new_log_path
from groundstation.sim.sitl_process import SitlProcess


def run_fly_command(
    config: Config, mission: Mission, args: Any, wire_note: str = "", dry_run: bool = False
) -> int:
    """`groundstation fly` (and the second half of `sim --wire`, `dry_run`: there a landing
    on a failsafe is a failed run, exit 1 with the reason on one line)."""

    from groundstation.sim.summary import format_phases, summarise

    log = new_log_path(args.log, config.recorder.directory, "fly")
    console = None
    if not getattr(args, "no_console", False) and sys.stdin.isatty() and sys.stdout.isatty():
        from groundstation.console.terminal import Console

        console = Console()
    history = FlightHistory()
    echo = styled_printer(sys.stdout)
    result = None
    live = None
    try:
        live = start_live(getattr(args, "live", None))
        if console is not None:
            console.start()
        result = fly(
            config,
            mission,
            Path(log),
            yes=args.yes,
            console=console,
            echo=echo,
            max_duration=args.duration,
            observers=(history,),
            live=live,
        )
    finally:
        if console is not None:
            console.stop()
        if live is not None:
            live.close()
    if result is None:
        return 1
    if console is not None:  # the panel showed them; without it they were echoed as they came
        for e in result.events:
            echo(format_event(e))
    if result.mission is not None and result.ticks:
        h = history.arrays()
        landing = [e.t for e in result.events if e.state in ("descend", "land", "killed")]
        end = min(landing) if landing else float(h["t"][-1]) if len(h["t"]) else 0.0
        keep: Any = h["t"] <= end if len(h["t"]) else []
        h = {k: v[keep] for k, v in h.items()}
        if len(h["t"]):
            phases = summarise(h, result.mission, end)
            print(format_phases(phases, note="estimated bar pose (mocap)" + wire_note))
    print(
        f"{result.ticks} ticks, tick latency p50 {result.latency_p50 * 1e3:.2f} ms, "
        f"p99 {result.latency_p99 * 1e3:.2f} ms, {result.deadline_misses} deadline misses"
    )
    print(f"log: {result.log_path}")
    failsafe = next((e for e in result.events if e.level == "error"), None)
    if dry_run and failsafe is not None:
        print(f"dry run failed: {failsafe.state} on a failsafe: {failsafe.reason}", file=sys.stderr)
        return 1
    return result.exit_code


def run_wire_dry_run(config: Config, mission: Mission, args: Any) -> int:
    """`groundstation sim --wire`: `python -m sitl` as a child on loopback, then `fly` at it."""
    with SitlProcess(config) as sitl:
        ports = sitl.ports
        print(
            f"sitl: uav1 udp {ports.vehicles['uav1']}, uav2 udp {ports.vehicles['uav2']}, "
            f"qtm tcp {ports.qtm}",
            flush=True,
        )
        wired = sitl.flight_config(config)
        return run_fly_command(wired, mission, args, wire_note=", over the wire", dry_run=True)
