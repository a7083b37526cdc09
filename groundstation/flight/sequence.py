"""`groundstation fly`: pre-flight checks, arming, lift-off, the mission, landing.

The same `Loop` as the simulation, with the flight's ends: a mocap source on the wire
(Qualisys through qtm-rt, or the UDP pose stream), two pymavlink links, the supervisor, the
operator console and a threaded recorder. The loop is driven by mocap frames; when frames
stop, `FlightSource` still ticks (with every body lost) so the supervisor can hold and land."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.analysis.identify import previous_integral_warning
from groundstation.config import Config, ConfigError, Mission, with_overrides
from groundstation.console.panel import EVENT_LINES, ConsoleStatus, VehicleEvents, format_event
from groundstation.control.actuation import level_channels
from groundstation.flight.arming import ArmTiming, RcStreamer, arm_all, disarm_all
from groundstation.flight.ends import (
    LinkSink,
    MocapHealthRecorder,
    call_quietly,
    flight_source,
    open_links,
    open_source,
)
from groundstation.flight.failsafe import Event, FailsafeMachine
from groundstation.flight.links import LinkError, MavlinkVehicleLink
from groundstation.flight.params import check_params, checked_names, read_params
from groundstation.flight.setpoints import FlightSetpoints, liftoff_mission
from groundstation.flight.supervisor import FlightSupervisor
from groundstation.loop import Tick, WallClock
from groundstation.pipeline import arducopter_params, build_pipeline, record_setup, recorder_for
from groundstation.sim.summary import PhaseSummary, phase_bounds, summarise
from mocap.frames import PoseFrame


@dataclass(frozen=True)
class CheckResult:
    name: str
    passed: bool
    detail: str
    warning: bool = False  # passed, but the operator should know (printed WARN)


def preflight(
    config: Config,
    source: Any,
    links: Sequence[MavlinkVehicleLink],
    clock: Callable[[], float],
    window: float = 1.0,
) -> tuple[list[CheckResult], PoseFrame | None]:
    """Every check printed before arming: mocap, links, batteries, geometry, geofence."""
    results: list[CheckResult] = []
    # issue 16: the previous flight's integral (read first: the window below keeps the links)
    previous = previous_integral_warning(config)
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
    from groundstation.analysis.check import refusal_for_config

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
    results.append(CheckResult("previous integral", True, previous[1], warning=previous[0]))
    return results, last


def param_checks(config: Config, values: Sequence[dict[str, float]]) -> list[CheckResult]:
    """The vehicles' parameters as pre-flight lines: one per mismatch (config value and
    vehicle value), or one line per vehicle saying all matched."""
    out: list[CheckResult] = []
    for k, v in enumerate(config.vehicles):
        if not values[k]:
            wait = config.preflight.param_timeout
            out.append(CheckResult(f"params {v.name}", False, f"no PARAM_VALUE in {wait:g} s"))
            continue
        found = check_params(config, k, values[k])
        out += [CheckResult(f"param {f.vehicle}", f.passed, f.detail) for f in found]
        if not found:
            n = len(values[k])
            out.append(CheckResult(f"params {v.name}", True, f"{n} read, as the config"))
    return out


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
    phases: list[PhaseSummary] | None = None  # the summary (None: no valid tick to sum up)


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
    live: Any = None,
) -> FlightResult:
    """The whole flight. Returns its exit code (0 landed normally, 1 refused or aborted).
    `live`: a `LiveServer` the log is teed into (the live Foxglove view)."""
    if config.controller.type != "pid":
        echo(
            "refused: fly has a lift-off and landing sequence for the PID law (43) only; "
            "the admittance law is simulation-only for now (docs/tognon.md)"
        )
        return FlightResult(1, [])
    # Built once here, before any link is open, for its compiled kernels: the flight builds
    # its pipeline again after arming, where loading them (0.5 s from numba's cache, seconds
    # on a first compile) would stall the links' heartbeats and fire the link failsafe.
    try:
        build_pipeline(config, mission)
    except ConfigError as exc:
        echo(f"refused: {exc}")
        return FlightResult(1, [])

    clock = WallClock()
    links: list[MavlinkVehicleLink] = []
    raw_source = None
    try:
        try:
            links = open_links(config, clock.now)
            raw_source = open_source(config, clock.now)
        except (OSError, ValueError, LinkError) as exc:
            echo(f"cannot open the {'mocap source' if links else 'vehicle links'}: {exc}")
            return FlightResult(1, [])
        echo("waiting for both vehicles' heartbeats ...")
        for link in links:
            if not link.wait_heartbeat(timeout=10.0):
                echo(f"FAIL link {link.name}: no heartbeat in 10 s")
                return FlightResult(1, [])
            link.request_streams()
        values = read_params(
            links,
            [checked_names(v) for v in config.vehicles],
            timeout=config.preflight.param_timeout,
            clock=clock.now,
        )
        checks, last = preflight(config, raw_source, links, clock.now)
        checks += param_checks(config, values)
        for c in checks:
            warned = c.warning or c.detail.endswith("(warning)")
            label = "FAIL" if not c.passed else "WARN" if warned else "PASS"
            echo(f"{label}  {c.name:20s} {c.detail}")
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
        # level sticks, throttle low, to both vehicles from before the arm commands until
        # the loop takes over (the firmware must see RC to arm; docs/mavlink.md, "Arming")
        vehicle_params = [arducopter_params(v) for v in config.vehicles]
        low = RcStreamer(links, [level_channels(p) for p in vehicle_params], clock.now)
        echo("streaming level sticks, throttle low; arming ...")
        try:
            arm_all(low, ArmTiming())
        except LinkError as exc:
            echo(f"arming failed: {exc}")
            if not disarm_all(low):
                echo("warning: a vehicle did not report disarmed")
            return FlightResult(1, [])
        echo("armed: lifting off")
        spool = [x.get("MOT_SPOOL_TIME", 0.5) for x in values]
        ends = _FlightEnds(
            links,
            raw_source,
            clock,
            console,
            echo,
            tuple(observers),
            live,
            spool_time=max(spool),
        )
        return _run_flight(config, mission, log_path, last, ends, max_duration)
    finally:
        for link in links:
            call_quietly(link.release_rc)
            call_quietly(link.close)
        if raw_source is not None:
            call_quietly(raw_source.close)


@dataclass(frozen=True)
class _FlightEnds:
    """What an armed flight runs with: the links, the mocap, the clock and the operator."""

    links: Sequence[MavlinkVehicleLink]
    raw_source: Any
    clock: WallClock
    console: Any
    echo: Callable[[str], None]
    observers: tuple[Callable[[Tick], None], ...]
    live: Any = None
    spool_time: float = 0.5  # MOT_SPOOL_TIME, s: the motors reach full thrust after it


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
    recorder = recorder_for(config, log_path, threaded=True, live=ends.live)
    record_setup(recorder, t0, config, flight_mission)
    recorder.write_event(t0, "info", "fly", f"armed; mission starts at +{offset:.1f} s")
    end = t0 + flight_mission.duration
    if max_duration is not None:
        end = min(end, t0 + max_duration)
    sup = FlightSupervisor(
        FailsafeMachine(config.supervisor),
        links,
        setpoints,
        config,
        recorder=recorder,
        commands=console.commands if console is not None else None,
        end_time=end,
        echo=echo if console is None else None,
        # the motors spin up to ground idle, then the throttle limit ramps, MOT_SPOOL_TIME
        # each (libraries/AP_Motors/AP_MotorsMulticopter.cpp output_logic): no integral
        spool_until=t0 + 2.0 * ends.spool_time,
    )
    source = flight_source(config, raw_source, clock.now)
    health = MocapHealthRecorder(source, recorder)
    history = FlightHistory(flight_mission, sup.events)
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
        observers=tuple(o for o in (status, health, history, *observers) if o is not None),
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
            call_quietly(link.request_mode, "LAND")
        echo("landing: level sticks streamed until both disarm (Ctrl-C again to leave)")
        landing = [
            level_channels(p, p.hover_throttle) for p in map(arducopter_params, config.vehicles)
        ]
        RcStreamer(links, landing, clock.now).run_until(
            lambda: not any(k.health().armed for k in links), 120.0
        )
        raise
    finally:
        source.stop.set()
        sup.link_status(clock.now(), force=True)  # the log ends with every counter
        health.write(clock.now())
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
        phases=history.phases(),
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
        self._vehicle_events = VehicleEvents()

    def __call__(self, tick: Tick) -> None:
        self._lat.append(tick.latency)
        self._misses += tick.latency > self.deadline
        if math.isfinite(tick.frame.capture_time):
            self._frames.append(tick.frame.capture_time)
        if tick.t < self._next:
            return
        self._next = tick.t + self.period

        span = self._frames[-1] - self._frames[0] if len(self._frames) > 1 else 0.0
        rate = (len(self._frames) - 1) / span if span > 0 else 0.0
        x, sp = tick.state, tick.setpoint
        now = self.clock.now()
        links = {}
        for link in self.links:
            h = link.health()
            self._vehicle_events.update(tick.t, link.name, h.mode, link.status_texts())
            links[link.name] = {
                "heartbeat_age": h.heartbeat_age,
                "loss_ratio": h.loss_ratio,
                "armed": h.armed,
                "mode": h.mode,
                "battery_voltage": h.battery_voltage,
            }
        lat = np.array(self._lat)
        news = sorted(self.sup.events[-EVENT_LINES:] + self._vehicle_events.events, key=_at)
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
                events=tuple(map(format_event, news[-EVENT_LINES:])),
            )
        )


def _at(event: Event) -> float:
    return event.t


def _with(config: Config, key: str, value: Any) -> Config:
    return with_overrides(config, [f"{key}={'null' if value is None else value}"])


#: The supervisor states whose first event ends the flight's summary (the landing begins).
LANDING_STATES = ("descend", "land", "killed")
_T, _CABLE, _PWM_MIN, _PWM_MAX = 0, 5, 6, 7  # fields of a FlightHistory row
_ROW_KEYS = ("t", "p", "n", "sp_p", "sp_n", "cable_angle", "pwm_min", "pwm_max", "xi")


class FlightHistory:
    """The end-of-flight summary of `summarise` in constant memory (issue 14, item 5).

    A tick observer of the estimated bar pose, set-points, commands and integrals that keeps,
    of its per-tick rows, only those `summarise` reads: per mission phase the rows of its
    peaks (cable angle, PWM range, over every row but the newest) and the row sampled 1 s
    before its end, and the rows of the last 1 s. The summary ends at the flight's first
    landing event in `events` (the supervisor's, appended during the flight; rows after it
    are dropped) or at its last row, known only at the end: these rows hold the last phase's
    sample and peaks whatever that end, so `summarise` over them is `summarise` over every
    row (tests/groundstation/flight/test_flight_history.py).
    """

    def __init__(self, mission: Mission, events: Sequence[Event]) -> None:
        self.mission = mission
        self.events = events
        self.end = math.inf  # the first landing event's time
        self._events_read = 0
        self._bounds = phase_bounds(mission, math.inf)
        self._at = [max(a, b - 1.0) for a, b in self._bounds]
        self._next_sample = 0
        self._samples: list[tuple] = []
        self._peaks: list[list[tuple | None]] = [[None, None, None] for _ in self._bounds]
        self._phase = 0
        self._newest: tuple | None = None
        self._newest_phase: int | None = None
        self._recent: deque[tuple] = deque()

    def _read_events(self) -> None:
        events = self.events
        for e in events[self._events_read :]:
            if e.state in LANDING_STATES and e.t < self.end:
                self.end = e.t
        self._events_read = len(events)

    def __call__(self, tick: Tick) -> None:
        x = tick.state
        if not x.valid:
            return
        self._read_events()
        t = tick.t
        if t > self.end:
            return
        vals = [c for cmd in tick.commands for c in cmd.channels[:4] if 800 <= c <= 2200]
        row = (
            t,
            x.p,
            x.n,
            tick.setpoint.p,
            tick.setpoint.n,
            float(np.max(np.arccos(np.clip(x.cable_dirs[:, 2], -1, 1)))),
            min(vals) if vals else 0,
            max(vals) if vals else 0,
            tick.output.integral,
        )
        bounds = self._bounds
        k = self._phase
        while k < len(bounds) and t >= bounds[k][1]:
            k += 1
        self._phase = k
        if self._newest is not None and self._newest_phase is not None:
            self._fold(self._newest, self._peaks[self._newest_phase])
        self._newest = row
        self._newest_phase = k if k < len(bounds) and t >= bounds[k][0] else None
        while self._next_sample < len(self._at) and t >= self._at[self._next_sample]:
            self._samples.append(row)
            self._next_sample += 1
        recent = self._recent
        recent.append(row)
        while recent[0][_T] < t - 1.0:
            recent.popleft()

    @staticmethod
    def _fold(row: tuple, peaks: list[tuple | None]) -> None:
        """`row` into its phase's peak rows: largest cable angle (NaN wins, as `np.max`),
        smallest low PWM, largest high PWM (the first such row)."""
        cable, top = row[_CABLE], peaks[0]
        if top is None or cable > top[_CABLE] or (cable != cable and top[_CABLE] == top[_CABLE]):
            peaks[0] = row
        low = peaks[1]
        if low is None or row[_PWM_MIN] < low[_PWM_MIN]:
            peaks[1] = row
        high = peaks[2]
        if high is None or row[_PWM_MAX] > high[_PWM_MAX]:
            peaks[2] = row

    def phases(self) -> list[PhaseSummary] | None:
        """The flight's per-phase summary up to its end (None: no valid tick before it)."""
        self._read_events()
        newest = self._newest
        if newest is None:
            return None
        end = self.end if self.end < math.inf else float(newest[_T])
        kept = {id(r): r for peaks in self._peaks for r in peaks if r is not None}
        kept.update((id(r), r) for r in self._samples)
        kept.update((id(r), r) for r in self._recent)
        rows = sorted((r for r in kept.values() if r[_T] <= end), key=lambda r: r[_T])
        h = {key: np.array([r[i] for r in rows]) for i, key in enumerate(_ROW_KEYS)}
        return summarise(h, self.mission, end)
