"""One flight, assembled: the loop `fly` flies and `groundstation bench` measures.

A flight learns where the bar rests only once its links and mocap are open, so it is put
together in two steps. `prepare_flight`, before any link opens: the config as flown (the
integral starts at zero and builds while the bar rests), the mission checked, the pipeline
built once with its compiled kernels loaded (a cache load, 0.5 s, or a first compile,
seconds, without polling the links would fire the link failsafe). `assemble_flight`, with
the links and the mocap open and the mission in flight time: the set-points planned once,
the recorder, the supervisor, the mocap source, the observers and the loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.config import Config, Mission, with_overrides
from groundstation.flight.ends import LinkSink, MocapHealthRecorder, flight_source
from groundstation.flight.failsafe import Event, FailsafeMachine, VehicleLimits
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.flight.setpoints import FlightSetpoints
from groundstation.flight.status import StatusPublisher
from groundstation.flight.supervisor import FlightSupervisor
from groundstation.logs.live import LiveServer
from groundstation.logs.recorder import Recorder
from groundstation.loop import Loop, Tick
from groundstation.pipeline import (
    Pipeline,
    build_pipeline,
    check_mission,
    record_setup,
    recorder_for,
)
from groundstation.summary import PhaseStats, PhaseSummary
from mocap.geometry import cable_angle

__all__ = [
    "LANDING_STATES",
    "Flight",
    "FlightSummary",
    "PreparedFlight",
    "assemble_flight",
    "prepare_flight",
]

#: The supervisor states whose first event ends the flight's summary (the landing begins).
LANDING_STATES = ("descend", "follow", "land", "killed")


@dataclass(frozen=True)
class PreparedFlight:
    """What a flight needs before any link opens: the config as flown and its pipeline
    (estimator, law and actuation, kernels loaded; the set-points come with the mission)."""

    config: Config
    pipeline: Pipeline


def prepare_flight(config: Config, mission: Mission) -> PreparedFlight:
    """The flight's config (the integral from zero: `controller.integral_init_bar_mass`
    null) and pipeline, built once; ConfigError if the law cannot fly the mission."""
    check_mission(config, mission)
    # the admittance law lifts off by its own (19) from where the vehicles stand
    start = ["controller.admittance.start=rest"] if config.controller.type == "admittance" else []
    flown = with_overrides(config, ["controller.integral_init_bar_mass=null", *start])
    return PreparedFlight(flown, build_pipeline(flown, None))


@dataclass
class Flight:
    """One flight's parts, wired but not run: `loop` runs them (its source and sink may be
    wrapped, as the bench times them); `finish` ends the log."""

    config: Config
    mission: Mission  # in flight time
    loop: Loop
    source: Any  # `groundstation.flight.ends.FlightSource`
    supervisor: FlightSupervisor
    recorder: Recorder
    health: MocapHealthRecorder
    summary: FlightSummary

    def finish(self, t: float) -> None:
        """The loop is done: the source stops, the log ends with every link and mocap counter
        (at flight time t) and is closed."""
        self.source.stop.set()
        self.supervisor.link_status(t, force=True)
        self.health.write(t)
        self.recorder.close()


def assemble_flight(
    prepared: PreparedFlight,
    mission: Mission,
    links: Sequence[MavlinkVehicleLink],
    raw_source: Any,
    clock: Callable[[], float],
    log_path: Path,
    t0: float,
    *,
    live: LiveServer | None = None,
    end_time: float = math.inf,
    spool_until: float = -math.inf,
    console: Any = None,
    echo: Callable[[str], None] | None = None,
    observers: Sequence[Callable[[Tick], None]] = (),
    vehicles: Mapping[str, VehicleLimits] | None = None,
) -> Flight:
    """The flight of `mission` (in flight time: `fly`'s lift-off mission, the bench's held
    target) on open `links` and mocap `raw_source` (Qualisys or UDP), on `clock` (s).

    log_path: the MCAP log (threaded recorder, teed to `live`), its config and mission
    recorded at t0 (s, the flight's start on `clock`).  end_time: when the
    supervisor lands (s).  spool_until: no integral before it (the motors' spool-up).
    console: the operator's (its commands and status panel), or None (then the supervisor's
    events go to `echo`).  observers: more tick observers, after the flight's own.
    vehicles: each vehicle's `VehicleLimits` (from its parameters read before the flight;
    None: the firmware defaults)."""
    config = prepared.config
    setpoints = FlightSetpoints(mission, config)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    recorder = recorder_for(config, log_path, threaded=True, live=live)
    record_setup(recorder, t0, config, mission)
    sup = FlightSupervisor(
        FailsafeMachine(config.supervisor, vehicles=vehicles, level_time=level_time(config)),
        links,
        setpoints,
        config,
        recorder=recorder,
        commands=console.commands if console is not None else None,
        end_time=end_time,
        echo=echo if console is None else None,
        spool_until=spool_until,
    )
    source = flight_source(config, raw_source, clock)
    health = MocapHealthRecorder(source, recorder)
    summary = FlightSummary(mission, sup.events)
    status = None
    if console is not None:
        console.commands()  # keys typed during the checks are not flight commands
        status = StatusPublisher(console, sup, links, clock, config.supervisor.deadline)
    loop = prepared.pipeline.loop(
        source,
        LinkSink(links),
        setpoints=setpoints,
        recorder=recorder,
        supervisor=sup,
        observers=tuple(o for o in (status, health, summary, *observers) if o is not None),
        deadline=config.supervisor.deadline,
        scene_period=1.0 / config.recorder.scene_rate,
        latency_clock=clock,
        latency_from_receipt=True,
    )
    return Flight(config, mission, loop, source, sup, recorder, health, summary)


def level_time(config: Config) -> float:
    """s the landing first levels the bar before lowering it: the admittance law's
    transport (19) and 5 s to settle (its slowest mode at Table I, -0.25 1/s, docs/tognon.md);
    0 for the PID law (its n* is level)."""
    if config.controller.type != "admittance":
        return 0.0
    return config.controller.admittance.transport_time + 5.0


class FlightSummary:
    """The flight's per-phase summary as a tick observer (`PhaseStats`, constant memory):
    the estimated bar pose, set-points, commanded PWM (800-2200 only: not a release or a
    "no change") and integrals of every valid tick, up to the flight's first landing event
    in `events` (the supervisor's, appended as it flies) or else its last valid tick."""

    def __init__(self, mission: Mission, events: Sequence[Event]) -> None:
        self.stats = PhaseStats(mission)
        self.events = events
        self._read = 0

    def _read_events(self) -> None:
        events = self.events
        for e in events[self._read :]:
            if e.state in LANDING_STATES:
                self.stats.end_at(e.t)
        self._read = len(events)

    def __call__(self, tick: Tick) -> None:
        x = tick.state
        if not x.valid:
            return
        self._read_events()
        a, b = cable_angle(x.cable_dirs.item(2)), cable_angle(x.cable_dirs.item(5))
        pwm = [c for cmd in tick.commands for c in cmd.channels[:4] if 800 <= c <= 2200]
        sp = tick.setpoint
        self.stats.add(
            tick.t,
            x.p,
            x.n,
            sp.p,
            sp.n,
            a if a > b or a != a else b,  # the larger, NaN winning (as max over arrays)
            min(pwm) if pwm else 0,
            max(pwm) if pwm else 0,
            tick.output.integral,
        )

    def phases(self) -> list[PhaseSummary] | None:
        """The summary up to the flight's end (None: no valid tick before it)."""
        self._read_events()
        return self.stats.phases() if self.stats.last is not None else None
