"""`groundstation fly` and `groundstation sim --wire` as commands: the run, its summary."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.config import Config, Mission
from groundstation.console.panel import format_event
from groundstation.console.style import styled_printer
from groundstation.flight.ends import call_quietly
from groundstation.flight.forward import ForwardSpec, check_allow, parse_forward
from groundstation.flight.sequence import flight_refusal, fly
from groundstation.flight.setpoints import flight_mission
from groundstation.logs.live import start_live
from groundstation.logs.names import new_log_path
from groundstation.loop import Tick
from groundstation.sim.sitl_process import SitlProcess


def run_fly_command(
    config: Config,
    mission: Mission,
    args: Any,
    wire_note: str = "",
    dry_run: bool = False,
    observers: tuple = (),
) -> int:
    """`groundstation fly` (and the second half of `sim --wire`, `dry_run`: there a landing
    on a failsafe is a failed run, exit 1 with the reason on one line; `observers` such as
    its `MissionKicks`). A refused flight prints its reason alone on stderr and exits 1, a
    flight that never started its loop prints no summary; `args.forward` and
    `args.forward_allow` (already checked, `forward_options`) are the second stations."""

    from groundstation.summary import format_phases

    refused = flight_refusal(config, mission)
    if refused is not None:
        print(f"refused: {refused}", file=sys.stderr)
        return 1
    forwards, allow = forward_options(args, config)
    log = new_log_path(args.log, config.recorder.directory, "fly")
    console = None
    if not getattr(args, "no_console", False) and sys.stdin.isatty() and sys.stdout.isatty():
        from groundstation.console.terminal import Console

        console = Console()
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
            observers=observers,
            live=live,
            forwards=forwards,
            forward_allow=allow,
            allow_unstable=dry_run and getattr(args, "allow_unstable", False),
        )
    finally:
        if console is not None:
            console.stop()
        if live is not None:
            live.close()
    if result is None:
        return 1
    if result.log_path is None:  # refused or failed before the loop: its lines were its reason
        return result.exit_code or 1
    if result.mission is None:  # the vehicles refused to arm: no summary, the log says why
        print(f"log: {result.log_path}")
        return result.exit_code or 1
    if console is not None:  # the panel showed them; without it they were echoed as they came
        for e in result.events:
            echo(format_event(e))
    if result.mission is not None and result.ticks and result.phases is not None:
        print(format_phases(result.phases, note="estimated bar pose (mocap)" + wire_note))
    print(
        f"{result.ticks} ticks, tick latency p50 {result.latency_p50 * 1e3:.2f} ms, "
        f"p99 {result.latency_p99 * 1e3:.2f} ms, {result.deadline_misses} deadline misses"
    )
    if result.recording_stopped is not None:
        print(result.recording_stopped.describe())
    print(f"log: {result.log_path}")
    failsafe = next((e for e in result.events if e.level == "error"), None)
    if dry_run and failsafe is not None:
        print(f"dry run failed: {failsafe.state} on a failsafe: {failsafe.reason}", file=sys.stderr)
        return 1
    return result.exit_code


def run_wire_dry_run(config: Config, mission: Mission, args: Any) -> int:
    """`groundstation sim --wire`: `python -m sitl` as a child on loopback, then `fly` at it
    (a flight `fly` refuses is refused before the child starts); with `args.firmware`,
    ArduPilot's own firmware flies the world (`prepare_firmware`)."""
    refused = flight_refusal(config, mission)
    if refused is not None:
        print(f"refused: {refused}", file=sys.stderr)
        return 1
    firmware = getattr(args, "firmware", None)
    sitl_args = [] if firmware is None else ["--firmware", str(firmware)]
    with SitlProcess(config, sitl_args) as sitl:
        ports = sitl.ports
        print(
            f"sitl: uav1 udp {ports.vehicles['uav1']}, uav2 udp {ports.vehicles['uav2']}, "
            f"qtm tcp {ports.qtm}" + (f", firmware {firmware}" if firmware else ""),
            flush=True,
        )
        wired = sitl.flight_config(config)
        if firmware is not None:
            from groundstation.sim.firmware import prepare_firmware

            if not prepare_firmware(wired, lambda line: print(line, flush=True)):
                return 1
        kicks = MissionKicks(mission, lambda line: call_quietly(sitl.inject, line), wired)
        code = run_fly_command(
            wired, mission, args, ", over the wire", dry_run=True, observers=(kicks,)
        )
    if firmware is not None:  # the lockstep's statistics, as the world printed them at its end
        for line in sitl.final_output.splitlines():
            if line.startswith(("lockstep:", "firmware ", "uav")):
                print(line)
    return code


class ForwardOptionError(ValueError):
    """A ``--forward`` or ``--forward-allow`` the command refuses: the message names the
    option, its value and the reason (one line)."""


def forward_options(args: Any, config: Config) -> tuple[list[ForwardSpec], list[str]]:
    """`args.forward` (``VEHICLE=udpout:HOST:PORT``, repeatable) and `args.forward_allow`
    (message or MAV_CMD names) checked against `config`'s vehicles; ForwardOptionError."""
    names = [v.name for v in config.vehicles]
    specs = []
    for text in getattr(args, "forward", None) or ():
        try:
            spec = parse_forward(text)
        except ValueError as exc:
            raise ForwardOptionError(f"--forward {text}: {exc}") from None
        if spec.vehicle not in names:
            raise ForwardOptionError(
                f"--forward {text}: no vehicle {spec.vehicle!r} in the config ({', '.join(names)})"
            )
        specs.append(spec)
    allow = []
    for name in getattr(args, "forward_allow", None) or ():
        try:
            allow.append(check_allow(name))
        except ValueError as exc:
            raise ForwardOptionError(f"--forward-allow {name}: {exc}") from None
    if allow and not specs:
        raise ForwardOptionError(f"--forward-allow {allow[0]}: no --forward to allow it on")
    return specs, allow


class MissionKicks:
    """A tick observer that gives the mission's disturbances (simulation only) to the
    simulated world over the wire: at mission time d.t it sends ``impulse BODY JX JY JZ``
    (`sitl.__main__.FaultControl`) through `send`. The mission's clock starts where the
    flight's does, `flight_mission`'s offset (the lift-off of `config`'s law) after the first
    valid tick (the bar at rest)."""

    def __init__(self, mission: Mission, send: Callable[[str], None], config: Config) -> None:
        self.pending = sorted(mission.disturbances, key=lambda d: d.t)
        self.mission = mission
        self.config = config
        self.send = send
        self.start: float | None = None
        self.sent: list[tuple[float, str]] = []  # (flight time s, line)

    def __call__(self, tick: Tick) -> None:
        if self.start is None:
            if not tick.state.valid:
                return
            _, offset = flight_mission(self.config, self.mission, tick.state.p, tick.state.n)
            self.start = tick.t + offset
        while self.pending and tick.t >= self.start + self.pending[0].t:
            d = self.pending.pop(0)
            line = f"impulse {d.body} " + " ".join(repr(float(j)) for j in d.impulse)
            self.send(line)
            self.sent.append((tick.t, line))
