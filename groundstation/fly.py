"""`groundstation fly`: pre-flight checks, arming, lift-off, the mission, landing.

The same `Loop` as the simulation, with the flight's ends: a mocap source on the wire
(Qualisys through qtm-rt, or the UDP pose stream), two pymavlink links, the supervisor, the
operator console and a threaded recorder. The loop is driven by mocap frames; when frames
stop, `FlightSource` still ticks (with every body lost) so the supervisor can hold and land.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.config import Config, Mission, MissionTarget, to_plain
from groundstation.links import LinkError, MavlinkVehicleLink
from groundstation.loop import Decision, Tick, WallClock
from groundstation.pipeline import MissionSetpoints, build_pipeline, record_setup, recorder_for
from groundstation.signals import RcCommand, Setpoint, SystemState
from groundstation.supervisor import Event, LinkStatus, Supervisor
from mocap.frames import BodyPose, PoseFrame

__all__ = [
    "CheckResult",
    "FlightSetpoints",
    "FlightSource",
    "FlightSupervisor",
    "LinkSink",
    "fly",
    "liftoff_mission",
    "open_links",
    "open_source",
    "preflight",
]

_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


@dataclass(frozen=True)
class CheckResult:
    name: str
    passed: bool
    detail: str


# --- ends ------------------------------------------------------------------------------------


class FlightSource:
    """The flight's mocap source as the loop sees it: the newest frame each tick; when none
    arrives within `timeout`, a frame with every body lost (stamped now), so the loop keeps
    ticking and the supervisor sees the mocap go stale."""

    def __init__(
        self,
        source: Any,
        clock: Callable[[], float],
        timeout: float,
        body_names: Sequence[str] = ("bar", "uav1", "uav2"),
    ) -> None:
        self.source = source
        self.clock = clock
        self.timeout = timeout
        self.body_names = tuple(body_names)
        self.stop = threading.Event()
        self.frames_received = 0
        self.empty_ticks = 0
        self._last: PoseFrame | None = None

    def frames(self) -> Iterator[PoseFrame]:
        while not self.stop.is_set():
            frame = self.source.poll(self.timeout)
            if frame is not None:
                self.frames_received += 1
                self._last = frame
                yield frame
                continue
            self.empty_ticks += 1
            last = self._last
            yield PoseFrame(
                frame_number=last.frame_number if last else -1,
                capture_time=last.capture_time if last else -math.inf,
                receive_time=self.clock(),
                bodies=tuple(BodyPose(n, _NAN3, _NAN4, False) for n in self.body_names),
            )

    def close(self) -> None:
        self.stop.set()
        self.source.close()


def open_source(config: Config, clock: Callable[[], float]) -> Any:
    """The configured mocap source (qualisys or udp), stamping frames with `clock`."""
    m = config.mocap
    names = dict(m.bodies)
    if m.source == "qualisys":
        from mocap.qualisys import QualisysSource

        return QualisysSource(m.qualisys.host, m.qualisys.port, body_names=names, clock=clock)
    if m.source == "udp":
        from mocap.udp import UdpPoseSource

        return UdpPoseSource(
            (m.udp.bind, m.udp.port),
            allowed_sources=m.udp.allowed_sources,
            body_names=names,
            clock=clock,
        )
    raise ValueError(f"mocap.source {m.source!r} cannot fly (use qualisys or udp)")


def open_links(config: Config, clock: Callable[[], float]) -> list[MavlinkVehicleLink]:
    key = Path(config.gcs.signing_key_file) if config.gcs.signing_key_file else None
    return [
        MavlinkVehicleLink(
            v.link,
            v.sysid,
            gcs_sysid=config.gcs.sysid,
            baud=v.baud,
            signing_key_file=key,
            clock=clock,
            name=v.name,
        )
        for v in config.vehicles
    ]


class LinkSink:
    """Sends each tick's overrides on both links, drains their telemetry, keeps heartbeats."""

    def __init__(self, links: Sequence[MavlinkVehicleLink]) -> None:
        self.links = list(links)

    def send(self, commands: Sequence[RcCommand]) -> None:
        release = _release_channels()
        for link, cmd in zip(self.links, commands, strict=True):
            if cmd.channels == release:
                link.release_rc()  # on purpose: the supervisor landed or killed
            else:
                link.send_rc(cmd.channels)
        self.service()

    def service(self) -> None:
        for link in self.links:
            link.poll()
            link.send_heartbeat_if_due()


# --- set-points ------------------------------------------------------------------------------


def liftoff_mission(
    mission: Mission, bar_position: np.ndarray, bar_direction: np.ndarray, settle: float = 3.0
) -> tuple[Mission, float]:
    """The mission preceded by a lift-off from where the bar rests.

    The set-point starts at the bar's resting pose (so p_i* = p + d_i n + l_i e3 puts each
    vehicle straight above its attachment with the cable just taut) and rises smoothly to
    the mission's first target; the integral builds while the bar still rests on the floor
    (errata, "properties"). Returns the mission in flight time and the mission's offset.
    """
    n = np.array([bar_direction[0], bar_direction[1], 0.0])
    n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-6 else np.array([1.0, 0.0, 0.0])
    first = mission.targets[0]
    rest = MissionTarget(0.0, tuple(float(v) for v in bar_position), tuple(float(v) for v in n))
    up = MissionTarget(settle, first.position, first.direction)
    # the rise takes at most height / max_speed * 15/8 (setpoints.py); leave 2x that
    rise = float(np.linalg.norm(np.asarray(first.position) - bar_position))
    offset = settle + 2.0 * 15.0 / 8.0 * max(rise, 0.5) / 0.25 + 5.0
    start = MissionTarget(offset, first.position, first.direction)  # marks the mission's start
    later = tuple(replace(t, t=t.t + offset) for t in mission.targets[1:])
    targets = (rest, up, start, *later)
    return replace(mission, targets=targets, duration=mission.duration + offset), offset


class FlightSetpoints:
    """The mission's set-points plus the operator's: a step or yaw command appends a target
    now (blended by the same minimum-jerk shaper); resume returns to the mission."""

    def __init__(self, mission: Mission, config: Config) -> None:
        self.config = config
        self.mission = MissionSetpoints(mission, config)
        self.manual: MissionSetpoints | None = None
        self._manual_targets: list[MissionTarget] = []
        self._return_at = math.inf

    def _source(self, t: float) -> MissionSetpoints:
        if self.manual is not None and t >= self._return_at:
            # back on the mission (a target that moved during the blend is joined here)
            self.manual, self._manual_targets, self._return_at = None, [], math.inf
        return self.manual if self.manual is not None else self.mission

    def __call__(self, t: float) -> Setpoint:
        return self._source(t)(t)

    def rate(self, t: float) -> Any:
        return self._source(t).rate(t)

    def _append(self, t: float, position: np.ndarray, direction: np.ndarray) -> None:
        now = self(t)
        if not self._manual_targets:
            self._manual_targets = [
                MissionTarget(0.0, tuple(map(float, now.p)), tuple(map(float, now.n)))
            ]
        self._manual_targets.append(
            MissionTarget(
                max(t, self._manual_targets[-1].t),
                tuple(map(float, position)),
                tuple(map(float, direction)),
            )
        )
        mission = Mission(duration=math.inf, targets=tuple(self._manual_targets))
        self.manual = MissionSetpoints(mission, self.config)
        self._return_at = math.inf

    def step(self, t: float, delta: Sequence[float]) -> None:
        now = self(t)
        target = self._manual_targets[-1] if self._manual_targets else None
        base = np.asarray(target.position) if target else now.p
        base_n = np.asarray(target.direction) if target else now.n
        self._append(t, base + np.asarray(delta, dtype=float), base_n)

    def yaw(self, t: float, dpsi: float) -> None:
        now = self(t)
        target = self._manual_targets[-1] if self._manual_targets else None
        base = np.asarray(target.position) if target else now.p
        n = np.asarray(target.direction) if target else now.n
        c, s = math.cos(dpsi), math.sin(dpsi)
        self._append(t, base, np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], 0.0]))

    def resume(self, t: float) -> None:
        """Blend from the operator's set-point to the mission's, then follow the mission."""
        if self.manual is None:
            return
        target = self.mission(t)
        self._append(t, target.p, target.n)
        self._return_at = self.manual.settled_at


# --- supervision -----------------------------------------------------------------------------


class FlightSupervisor:
    """The loop's supervisor in flight: the `Supervisor` state machine plus the link actions
    it orders (LAND mode, disarm), the operator's commands and the log of its events."""

    def __init__(
        self,
        supervisor: Supervisor,
        links: Sequence[MavlinkVehicleLink],
        setpoints: FlightSetpoints,
        config: Config,
        recorder: Any = None,
        commands: Callable[[], list[Any]] | None = None,
        end_time: float = math.inf,
        echo: Callable[[str], None] | None = None,
    ) -> None:
        self.sup = supervisor
        self.links = list(links)
        self.setpoints = setpoints
        self.config = config
        self.recorder = recorder
        self.commands = commands or (lambda: [])
        self.end_time = end_time
        self.echo = echo
        self.events: list[Event] = []
        self._landing_since: float | None = None
        self._ordered_land = False
        self._ordered_disarm = False
        self._next_link_record = -math.inf
        self._release = tuple(RcCommand(0.0, v.name, _release_channels()) for v in config.vehicles)

    def _released(self, t: float) -> tuple[RcCommand, ...]:
        return tuple(replace(c, t=t) for c in self._release)

    def _log(self, events: Sequence[Event]) -> None:
        for e in events:
            self.events.append(e)
            if self.recorder is not None:
                self.recorder.write_event(e.t, e.level, e.state, e.reason)
            if self.echo is not None:
                self.echo(f"[{e.t:7.2f} s] {e.state}: {e.reason}")

    def _operator(self, t: float, sp: Setpoint) -> None:
        for cmd in self.commands():
            name = cmd.name
            if name == "step":
                self.setpoints.step(t, cmd.value)
            elif name == "yaw":
                self.setpoints.yaw(t, cmd.value[0])
            elif name == "hold":
                self._log([self.sup.hold(t)])
            elif name == "resume":
                ev = self.sup.resume(t)
                if ev is not None:
                    self.setpoints.resume(t)
                    self._log([ev])
            elif name in ("land", "abort", "kill"):
                self._log(self.sup.command(t, name, sp))
            elif name == "quit":
                self._log(self.sup.command(t, "land", sp))

    def link_status(self, t: float, force: bool = False) -> dict[str, LinkStatus]:
        out = {}
        record = self.recorder is not None and (force or t >= self._next_link_record)
        for link in self.links:
            h = link.health()
            out[link.name] = LinkStatus(h.heartbeat_age, h.battery_voltage)
            if record:
                self.recorder.write_json(
                    f"/link/{link.name}",
                    t,
                    {
                        "heartbeat_age": _finite(h.heartbeat_age),
                        "last_message_age": _finite(h.last_message_age),
                        "loss_ratio": h.loss_ratio,
                        "armed": h.armed,
                        "mode": h.mode,
                        "battery_voltage": h.battery_voltage,
                    },
                    "groundstation.LinkHealth",
                )
        if record:
            self._next_link_record = t + 0.5
        return out

    def decide(self, t: float, frame: PoseFrame, x: SystemState, sp: Setpoint) -> Decision:
        self._operator(t, sp)
        if t >= self.end_time and self.sup.state in ("fly", "hold"):
            self._log(self.sup.command(t, "land", sp))
        verdict = self.sup.step(t, frame, x, sp, self.link_status(t))
        self._log(verdict.events)
        if verdict.disarm:
            if not self._ordered_disarm:
                for link in self.links:
                    link.request_disarm(force=True)
                self._ordered_disarm = True
            return Decision(integrate=False, commands=self._released(t), stop=True)
        if self.sup.state == "descend" and self.sup.descent_done(t) and _bar_down(x):
            self._log([Event(t, "info", "land", "bar on the floor: vehicles land")])
            self.sup.state = "land"
            verdict = replace(verdict, land=True, state="land")
        if verdict.land:
            if not self._ordered_land:
                for link in self.links:
                    link.request_mode("LAND")
                self._ordered_land = True
                self._landing_since = t
            timeout = self.config.supervisor.heartbeat_timeout
            disarmed = all(
                not h.armed or h.heartbeat_age > timeout  # a dead link lands on its own
                for h in (link.health() for link in self.links)
            )
            done = disarmed and self._landing_since is not None and t - self._landing_since > 1.0
            if done:
                self.link_status(t, force=True)  # the log ends with the disarmed vehicles
            return Decision(integrate=False, commands=self._released(t), stop=done)
        return Decision(integrate=verdict.integrate, setpoint=verdict.setpoint)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _bar_down(x: SystemState, floor: float = 0.08) -> bool:
    return bool(x.valid and x.p[2] < floor)


def _release_channels() -> tuple[int, ...]:
    from groundstation.actuation import release_channels

    return tuple(release_channels())


# --- pre-flight ------------------------------------------------------------------------------


def preflight(
    config: Config,
    source: Any,
    links: Sequence[MavlinkVehicleLink],
    clock: Callable[[], float],
    window: float = 1.0,
) -> tuple[list[CheckResult], PoseFrame | None]:
    """Every check printed before arming: mocap, links, batteries, geometry, geofence."""
    results: list[CheckResult] = []
    names = ("bar", "uav1", "uav2")
    frames: list[PoseFrame] = []
    t_end = clock() + window
    while clock() < t_end:
        f = source.poll(0.05)
        if f is not None:
            frames.append(f)
        for link in links:
            link.poll()
            link.send_heartbeat_if_due()
    # the stream's rate from its frame counter; poll() hands over the newest frame only, so a
    # busy machine may see fewer frames than were sent: at least half must arrive
    rate, got = 0.0, 0.0
    if len(frames) > 2:
        span = frames[-1].capture_time - frames[0].capture_time
        counted = frames[-1].frame_number - frames[0].frame_number
        rate = counted / span if span > 0 else 0.0
        got = (len(frames) - 1) / counted if counted > 0 else 0.0
    expected = config.mocap.rate
    results.append(
        CheckResult(
            "mocap rate",
            rate > 0.9 * expected and got > 0.5,
            f"{rate:.0f} Hz (expected {expected:.0f} Hz; {100 * got:.0f}% of frames seen)",
        )
    )
    last = frames[-1] if frames else None
    for n in names:
        ok = last is not None and last.body(n).valid
        age = (clock() - last.capture_time) if last else math.inf
        ok = ok and age < config.supervisor.stale_hold
        results.append(CheckResult(f"body {n}", ok, "seen, fresh" if ok else "lost or stale"))
    for link in links:
        h = link.health()
        up = h.heartbeat_age < config.supervisor.heartbeat_timeout
        results.append(
            CheckResult(f"link {link.name}", up, f"heartbeat {h.heartbeat_age:.1f} s ago")
        )
        v = h.battery_voltage
        ok = v is not None and v > config.supervisor.min_battery_voltage
        vtxt = f"{v:.2f} V" if v is not None else "unknown"
        results.append(
            CheckResult(
                f"battery {link.name}",
                ok,
                f"{vtxt} (limit {config.supervisor.min_battery_voltage} V)",
            )
        )
    from groundstation.check import refusal_for_config

    refusal = refusal_for_config(config)
    results.append(
        CheckResult("gains certified", refusal is None, refusal or "all conditions pass")
    )
    if last is not None and all(last.body(n).valid for n in names):
        from mocap.geometry import quat_to_matrix

        bar = last.body("bar")
        n_bar = quat_to_matrix(bar.orientation) @ _axis(config.mocap.bar_axis)
        for i, name in enumerate(("uav1", "uav2")):
            attach = bar.position + config.system.attachments[i] * n_bar
            dist = float(np.linalg.norm(last.body(name).position - attach))
            l_i = config.system.cable_lengths[i]
            results.append(
                CheckResult(
                    f"cable {i + 1} geometry",
                    dist <= l_i + 0.05,
                    f"{name} {dist:.2f} m from its attachment (cable {l_i:.2f} m)",
                )
            )
        lo = np.asarray(config.supervisor.geofence_min)
        hi = np.asarray(config.supervisor.geofence_max)
        inside = all(
            bool(np.all(last.body(n).position >= lo) and np.all(last.body(n).position <= hi))
            for n in names
        )
        results.append(
            CheckResult("geofence", inside, "all bodies inside" if inside else "outside")
        )
    return results, last


def _axis(name: str) -> np.ndarray:
    sign = -1.0 if name.startswith("-") else 1.0
    return sign * np.eye(3)["xyz".index(name[-1])]


# --- the flight ------------------------------------------------------------------------------


@dataclass
class FlightResult:
    exit_code: int
    events: list[Event]
    ticks: int = 0
    deadline_misses: int = 0
    latency_p50: float = math.nan
    latency_p99: float = math.nan
    log_path: Path | None = None
    mission: Mission | None = None


def fly(
    config: Config,
    mission: Mission,
    log_path: Path,
    yes: bool = False,
    console: Any = None,
    echo: Callable[[str], None] = print,
    confirm: Callable[[str], bool] | None = None,
    max_duration: float | None = None,
    observers: Sequence[Callable[[Tick], None]] = (),
) -> FlightResult:
    """The whole flight. Returns its exit code (0 landed normally, 1 refused or aborted)."""
    if config.controller.type != "pid":
        echo(
            "refused: fly has a lift-off and landing sequence for the PID law (43) only; "
            "the admittance law is simulation-only for now (docs/tognon.md)"
        )
        return FlightResult(1, [])

    clock = WallClock()
    links = open_links(config, clock.now)
    raw_source = open_source(config, clock.now)
    try:
        echo("waiting for both vehicles' heartbeats ...")
        for link in links:
            if not link.wait_heartbeat(timeout=10.0):
                echo(f"FAIL link {link.name}: no heartbeat in 10 s")
                return FlightResult(1, [])
            link.request_streams()
        checks, last = preflight(config, raw_source, links, clock.now)
        for c in checks:
            echo(f"{'PASS' if c.passed else 'FAIL'}  {c.name:20s} {c.detail}")
        if not all(c.passed for c in checks) or last is None:
            echo("pre-flight checks failed: not arming")
            return FlightResult(1, [])
        if not yes:
            ask = confirm or (lambda q: input(q).strip().lower() in ("y", "yes"))
            if not ask("all checks pass. Arm both vehicles and take off? [y/N] "):
                echo("not armed")
                return FlightResult(1, [])
        for link in links:
            link.set_mode("STABILIZE")
        try:
            for link in links:
                link.arm()
        except LinkError as exc:
            echo(f"arming failed: {exc}")
            for link in links:
                _quiet(link.disarm, force=True)
            return FlightResult(1, [])
        echo("armed: lifting off")
        ends = _FlightEnds(links, raw_source, clock, console, echo, tuple(observers))
        return _run_flight(config, mission, log_path, last, ends, max_duration)
    finally:
        for link in links:
            _quiet(link.release_rc)
            _quiet(link.close)
        _quiet(raw_source.close)


@dataclass(frozen=True)
class _FlightEnds:
    """What an armed flight runs with: the links, the mocap, the clock and the operator."""

    links: Sequence[MavlinkVehicleLink]
    raw_source: Any
    clock: WallClock
    console: Any
    echo: Callable[[str], None]
    observers: tuple[Callable[[Tick], None], ...]


def _run_flight(
    config: Config,
    mission: Mission,
    log_path: Path,
    last: PoseFrame,
    ends: _FlightEnds,
    max_duration: float | None,
) -> FlightResult:
    """Lift-off, the mission and the landing, on the one loop, from the last pre-flight frame."""
    links, raw_source, clock = ends.links, ends.raw_source, ends.clock
    console, echo, observers = ends.console, ends.echo, ends.observers
    from mocap.geometry import quat_to_matrix

    bar = last.body("bar")
    n_bar = quat_to_matrix(bar.orientation) @ _axis(config.mocap.bar_axis)
    t0 = clock.now()
    flight_mission, offset = liftoff_mission(mission, bar.position, n_bar)
    flight_mission = replace(
        flight_mission,
        targets=tuple(replace(tg, t=tg.t + t0) for tg in flight_mission.targets),
    )
    # the integral starts at zero and builds while the bar rests on the floor
    config = _with(config, "controller.integral_init_bar_mass", None)
    pipe = build_pipeline(config, flight_mission)
    setpoints = FlightSetpoints(flight_mission, config)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    recorder = recorder_for(config, log_path, threaded=True)
    record_setup(recorder, t0, config, flight_mission)
    recorder.write_event(t0, "info", "fly", f"armed; mission starts at +{offset:.1f} s")
    end = t0 + flight_mission.duration
    if max_duration is not None:
        end = min(end, t0 + max_duration)
    sup = FlightSupervisor(
        Supervisor(config.supervisor),
        links,
        setpoints,
        config,
        recorder=recorder,
        commands=console.commands if console is not None else None,
        end_time=end,
        echo=echo if console is None else None,
    )
    source = FlightSource(raw_source, clock.now, timeout=2.5 / config.mocap.rate)
    status = None
    if console is not None:
        console.commands()  # keys typed during the checks are not flight commands
        status = _StatusPublisher(console, sup, links, clock, config.supervisor.deadline)
    loop = pipe.loop(
        source,
        LinkSink(links),
        setpoints=setpoints,
        recorder=recorder,
        supervisor=sup,
        observers=tuple(o for o in (status, *observers) if o is not None),
        deadline=config.supervisor.deadline,
        scene_period=1.0 / config.recorder.scene_rate,
        latency_clock=clock.now,
        latency_from_receipt=True,
    )
    hard_stop = end + 60.0
    try:
        result = loop.run(until=hard_stop)
    except KeyboardInterrupt:
        # Ctrl-C in flight: both land now (they are tied by the bar), then we exit
        recorder.write_event(clock.now(), "error", "land", "operator: interrupt (both land)")
        for link in links:
            _quiet(link.request_mode, "LAND")
        raise
    finally:
        source.stop.set()
        recorder.close()
    lat = np.array(result.latencies) if result.latencies else np.array([math.nan])
    landed = sup.sup.state in ("land", "killed") or not any(k.health().armed for k in links)
    return FlightResult(
        0 if landed and sup.sup.state != "killed" else 1,
        sup.events,
        ticks=result.ticks,
        deadline_misses=result.deadline_misses,
        latency_p50=float(np.percentile(lat, 50)),
        latency_p99=float(np.percentile(lat, 99)),
        log_path=log_path,
        mission=flight_mission,
    )


class _StatusPublisher:
    """Feeds the console a status at most every `period` s of tick time (the panel redraws
    at 5 Hz); latencies and deadline misses are counted on every tick."""

    def __init__(
        self,
        console: Any,
        sup: FlightSupervisor,
        links: Sequence[Any],
        clock: Any,
        deadline: float,
        period: float = 0.1,
    ) -> None:
        self.console = console
        self.sup = sup
        self.links = links
        self.clock = clock
        self.deadline = deadline
        self.period = period
        self._lat: deque[float] = deque(maxlen=500)
        self._frames: deque[float] = deque(maxlen=100)
        self._misses = 0
        self._next = -math.inf

    def __call__(self, tick: Tick) -> None:
        self._lat.append(tick.latency)
        self._misses += tick.latency > self.deadline
        if math.isfinite(tick.frame.capture_time):
            self._frames.append(tick.frame.capture_time)
        if tick.t < self._next:
            return
        self._next = tick.t + self.period
        from groundstation.console import ConsoleStatus

        span = self._frames[-1] - self._frames[0] if len(self._frames) > 1 else 0.0
        rate = (len(self._frames) - 1) / span if span > 0 else 0.0
        x, sp = tick.state, tick.setpoint
        now = self.clock.now()
        links = {}
        for link in self.links:
            h = link.health()
            links[link.name] = {
                "heartbeat_age": h.heartbeat_age,
                "loss_ratio": h.loss_ratio,
                "armed": h.armed,
                "mode": h.mode,
                "battery_voltage": h.battery_voltage,
            }
        lat = np.array(self._lat)
        cable = tuple(float(math.acos(max(-1.0, min(1.0, c[2])))) for c in x.cable_dirs)
        self.console.publish(
            ConsoleStatus(
                t=tick.t,
                state=self.sup.sup.state,
                mission_phase="manual" if self.sup.setpoints.manual else "mission",
                mocap_rate=rate,
                mocap_age=now - tick.frame.capture_time,
                body_ages=self.sup.sup.body_ages(now),
                links=links,
                bar_position=tuple(map(float, x.p)),
                bar_yaw=math.atan2(x.n[1], x.n[0]),
                bar_pitch=math.asin(max(-1.0, min(1.0, float(x.n[2])))),
                setpoint_position=tuple(map(float, sp.p)),
                setpoint_yaw=math.atan2(sp.n[1], sp.n[0]),
                position_error=float(np.linalg.norm(x.p - sp.p)),
                cable_angles=cable,
                integral=tuple(map(float, tick.output.integral)),
                latency_p50=float(np.percentile(lat, 50)),
                latency_p99=float(np.percentile(lat, 99)),
                deadline_misses=self._misses,
                events=tuple(f"{e.t:.1f} {e.state}: {e.reason}" for e in self.sup.events[-4:]),
            )
        )


def _with(config: Config, key: str, value: Any) -> Config:
    return _with_many(config, [f"{key}={'null' if value is None else value}"])


def _quiet(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
    try:
        fn(*args, **kwargs)
    except Exception as exc:
        print(f"warning: {getattr(fn, '__name__', fn)}: {exc}", file=sys.stderr)


class _FlightHistory:
    """The estimated bar pose, set-points, commands and integrals per tick (the summary)."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {
            k: []
            for k in ("t", "p", "n", "sp_p", "sp_n", "cable_angle", "pwm_min", "pwm_max", "xi")
        }

    def __call__(self, tick: Tick) -> None:
        x = tick.state
        if not x.valid:
            return
        r = self.rows
        r["t"].append(tick.t)
        r["p"].append(x.p)
        r["n"].append(x.n)
        r["sp_p"].append(tick.setpoint.p)
        r["sp_n"].append(tick.setpoint.n)
        r["cable_angle"].append(float(np.max(np.arccos(np.clip(x.cable_dirs[:, 2], -1, 1)))))
        vals = [c for cmd in tick.commands for c in cmd.channels[:4] if 800 <= c <= 2200]
        r["pwm_min"].append(min(vals) if vals else 0)
        r["pwm_max"].append(max(vals) if vals else 0)
        r["xi"].append(tick.output.integral)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self.rows.items()}


def run_fly_command(config: Config, mission: Mission, args: Any, wire_note: str = "") -> int:
    """`groundstation fly` (and the second half of `sim --wire`)."""
    from datetime import datetime

    from groundstation.sim import summarise
    from groundstation.summary import format_phases

    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    log = args.log or Path(config.recorder.directory) / f"fly-{stamp}.mcap"
    console = None
    if not getattr(args, "no_console", False) and sys.stdin.isatty() and sys.stdout.isatty():
        from groundstation.console import Console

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
            observers=(history,),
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
        wired = _with_many(config, overrides)
        return run_fly_command(wired, mission, args, wire_note=", over the wire")
    finally:
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()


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


def _with_many(config: Config, overrides: Sequence[str]) -> Config:
    from groundstation.config import config_from_plain
    from sitl.config import apply_overrides

    return config_from_plain(apply_overrides(to_plain(config), list(overrides)))
