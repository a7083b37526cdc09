"""`groundstation fly` and `groundstation sim --wire` as commands: the run, its summary."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.config import Config, Mission, with_overrides
from groundstation.flight.sequence import _FlightHistory, fly
from groundstation.flight.setpoints import liftoff_mission
from groundstation.loop import Tick


def run_fly_command(
    config: Config, mission: Mission, args: Any, wire_note: str = "", observers: tuple = ()
) -> int:
    """`groundstation fly` (and the second half of `sim --wire`, with its `MissionKicks`)."""
    from datetime import datetime

    from groundstation.sim.rigid import summarise
    from groundstation.sim.summary import format_phases

    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    log = args.log or Path(config.recorder.directory) / f"fly-{stamp}.mcap"
    console = None
    if not getattr(args, "no_console", False) and sys.stdin.isatty() and sys.stdout.isatty():
        from groundstation.console.terminal import Console

        console = Console()
    history = _FlightHistory()
    echo = print
    result = None
    try:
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
            observers=(history, *observers),
        )
    finally:
        if console is not None:
            console.stop()
    if result is None:
        return 1
    for e in result.events:
        print(f"[{e.t:8.2f} s] {e.state:8s} {e.reason}")
    if result.mission is not None and result.ticks:
        h = history.arrays()
        landing = [e.t for e in result.events if e.state in ("descend", "land", "killed")]
        end = min(landing) if landing else float(h["t"][-1]) if len(h["t"]) else 0.0
        keep = h["t"] <= end if len(h["t"]) else []
        h = {k: v[keep] for k, v in h.items()}
        if len(h["t"]):
            phases = summarise(h, result.mission, end)
            print(format_phases(phases, note="estimated bar pose (mocap)" + wire_note))
    print(
        f"{result.ticks} ticks, tick latency p50 {result.latency_p50 * 1e3:.2f} ms, "
        f"p99 {result.latency_p99 * 1e3:.2f} ms, {result.deadline_misses} deadline misses"
    )
    print(f"log: {result.log_path}")
    return result.exit_code


def run_wire_dry_run(config: Config, mission: Mission, args: Any) -> int:
    """`groundstation sim --wire`: `python -m sitl` as a child on loopback, then `fly` at it."""
    import subprocess

    cmd = [sys.executable, "-m", "sitl", "--control-stdin", "--qtm-port", "0"]
    if config.source_path:
        cmd += ["--config", config.source_path]
    for o in args.overrides:
        cmd += ["--set", o]
    cmd += [
        "--set",
        "vehicles.0.link=udpout:127.0.0.1:0",
        "--set",
        "vehicles.1.link=udpout:127.0.0.1:0",
    ]
    child = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        endpoints = _read_endpoints(child)
        overrides = [
            "mocap.source=qualisys",
            f"mocap.qualisys.port={endpoints['qtm']}",
            f"vehicles.0.link=udpout:127.0.0.1:{endpoints['uav1']}",
            f"vehicles.1.link=udpout:127.0.0.1:{endpoints['uav2']}",
        ]
        print(
            f"sitl: uav1 udp {endpoints['uav1']}, uav2 udp {endpoints['uav2']}, "
            f"qtm tcp {endpoints['qtm']}",
            flush=True,
        )
        wired = with_overrides(config, overrides)
        kicks = MissionKicks(mission, lambda line: _tell(child, line))
        return run_fly_command(wired, mission, args, ", over the wire", (kicks,))
    finally:
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()


class MissionKicks:
    """A tick observer that gives the mission's disturbances (simulation only) to the
    simulated world over the wire: at mission time d.t it sends ``impulse BODY JX JY JZ``
    (`sitl.__main__.FaultControl`) through `send`. The mission's clock starts where the
    flight's does, `liftoff_mission`'s offset after the first valid tick (the bar at rest)."""

    def __init__(self, mission: Mission, send: Callable[[str], None]) -> None:
        self.pending = sorted(mission.disturbances, key=lambda d: d.t)
        self.mission = mission
        self.send = send
        self.start: float | None = None
        self.sent: list[tuple[float, str]] = []  # (flight time s, line)

    def __call__(self, tick: Tick) -> None:
        if self.start is None:
            if not tick.state.valid:
                return
            _, offset = liftoff_mission(self.mission, tick.state.p, tick.state.n)
            self.start = tick.t + offset
        while self.pending and tick.t >= self.start + self.pending[0].t:
            d = self.pending.pop(0)
            line = f"impulse {d.body} " + " ".join(repr(float(j)) for j in d.impulse)
            self.send(line)
            self.sent.append((tick.t, line))


def _tell(child: Any, line: str) -> None:
    """One line to a child's stdin (a dead child is ignored: the flight goes on)."""
    try:
        child.stdin.write(line + "\n")
        child.stdin.flush()
    except (OSError, ValueError):
        pass


def _read_endpoints(child: Any, timeout: float = 30.0) -> dict[str, int]:
    import re

    found: dict[str, int] = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and len(found) < 3:
        line = child.stdout.readline()
        if not line:
            raise RuntimeError("python -m sitl exited before printing its endpoints")
        m = re.match(r"(uav\d): sysid \d+ MAVLink2 udp [\d.]+:(\d+)", line)
        if m:
            found[m.group(1)] = int(m.group(2))
        m = re.match(r"qtm: tcp [\d.]+:(\d+)", line)
        if m:
            found["qtm"] = int(m.group(1))
    if len(found) < 3:
        raise RuntimeError(f"python -m sitl printed no endpoints in {timeout:g} s")
    return found
