"""`groundstation fly`: pre-flight checks, arming, lift-off, the mission, landing.

The same `Loop` as the simulation, with the flight's ends: a mocap source on the wire
(Qualisys through qtm-rt, or the UDP pose stream), two pymavlink links, the supervisor, the
operator console and a threaded recorder. The loop is driven by mocap frames; when frames
stop, `FlightSource` still ticks (with every body lost) so the supervisor can hold and land."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.analysis.identify import previous_integral_warning
from groundstation.config import Config, ConfigError, Mission
from groundstation.control.actuation import level_channels
from groundstation.flight.arming import ArmTiming, RcStreamer, arm_all, disarm_all
from groundstation.flight.assemble import PreparedFlight, assemble_flight, prepare_flight
from groundstation.flight.ends import call_quietly, open_links, open_source
from groundstation.flight.failsafe import Event, VehicleLimits
from groundstation.flight.forward import ForwardSpec
from groundstation.flight.links import LinkError, MavlinkVehicleLink
from groundstation.flight.params import (
    check_params,
    checked_names,
    failsafe_summary,
    pair_findings,
    read_params,
)
from groundstation.flight.refusal import record_refusal
from groundstation.flight.setpoints import flight_mission as flight_mission_of
from groundstation.logs.recorder import RecordingStopped
from groundstation.loop import Tick, WallClock
from groundstation.pipeline import arducopter_params, check_mission
from groundstation.summary import PhaseSummary
from mocap.frames import PoseFrame
from mocap.geometry import body_axis, quat_axis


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
    params: Sequence[Mapping[str, float]] = (),
    allow_unstable: bool = False,
) -> tuple[list[CheckResult], PoseFrame | None]:
    """Every check printed before arming: mocap, links, batteries (above each vehicle's
    BATT_LOW_VOLT of `params`, else `supervisor.min_battery_voltage`), the law's gains
    (`allow_unstable`: a failed certificate only warns, a dry run's `--allow-unstable`),
    geometry, geofence."""
    results: list[CheckResult] = []
    # the previous flight's integral (read first: the window below keeps the links)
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
    for k, link in enumerate(links):
        h = link.health()
        up = h.heartbeat_age < config.supervisor.heartbeat_timeout
        results.append(
            CheckResult(f"link {link.name}", up, f"heartbeat {h.heartbeat_age:.1f} s ago")
        )
        v = h.battery_voltage
        low = config.supervisor.min_battery_voltage
        if k < len(params):  # the vehicle's own failsafe threshold, if higher
            low = max(low, params[k].get("BATT_LOW_VOLT", 0.0))
        ok = v is not None and v > low
        vtxt = f"{v:.2f} V" if v is not None else "unknown"
        results.append(CheckResult(f"battery {link.name}", ok, f"{vtxt} (limit {low:g} V)"))
    from groundstation.analysis.check import gains_refusal

    refusal = gains_refusal(config)
    allowed = refusal is not None and allow_unstable
    detail = f"{refusal} (allowed: --allow-unstable)" if allowed else refusal
    results.append(
        CheckResult(
            "gains certified", refusal is None or allowed, detail or "all conditions pass", allowed
        )
    )
    if last is not None and all(last.body(n).valid for n in names):
        bar = last.body("bar")
        n_bar = np.array(quat_axis(bar.orientation, *body_axis(config.mocap.bar_axis)))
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
    for f in pair_findings(config, values):
        out.append(CheckResult(f"param {f.vehicle}", f.passed, f.detail))
    return out


def failsafe_lines(config: Config, values: Sequence[Mapping[str, float]]) -> list[CheckResult]:
    """Each vehicle's own failsafes as pre-flight lines (they pass; the parameter lines fail
    what must not fly): its GCS failsafe (FS_GCS_ENABLE, FS_GCS_TIMEOUT) and its battery
    failsafe (BATT_LOW_VOLT, BATT_LOW_TIMER, BATT_FS_LOW_ACT), in words."""
    out: list[CheckResult] = []
    for v, got in zip(config.vehicles, values, strict=False):
        if not got:
            continue
        gcs, battery = failsafe_summary(got)
        out.append(CheckResult(f"gcs failsafe {v.name}", True, gcs))
        out.append(CheckResult(f"batt failsafe {v.name}", True, battery))
    return out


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
    recording_stopped: RecordingStopped | None = None  # a write error stopped the log


def flight_refusal(config: Config, mission: Mission) -> str | None:
    """Why `fly` refuses this config and mission before opening anything, or None."""
    try:
        check_mission(config, mission)
    except ConfigError as exc:
        return str(exc)
    return None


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
    forwards: Sequence[ForwardSpec] = (),
    forward_allow: Sequence[str] = (),
    allow_unstable: bool = False,
) -> FlightResult:
    """The whole flight. Returns its exit code (0 landed normally, 1 refused or aborted).
    `live`: a `LiveServer` the log is teed into (the live Foxglove view). `forwards`: second
    stations each vehicle's telemetry is relayed to (`forward_allow`: what they may command,
    groundstation/flight/forward.py). `allow_unstable`: gains that fail their certificate
    fly anyway (a dry run's `sim --wire --allow-unstable` only)."""
    refused = flight_refusal(config, mission)
    if refused is not None:
        echo(f"refused: {refused}")
        return FlightResult(1, [])
    try:  # before any link opens (`prepare_flight`)
        prepared = prepare_flight(config, mission)
    except ConfigError as exc:
        echo(f"refused: {exc}")
        return FlightResult(1, [])

    clock = WallClock()
    links: list[MavlinkVehicleLink] = []
    raw_source = None
    try:
        try:
            links = open_links(config, clock.now, forwards, forward_allow)
            raw_source = open_source(config, clock.now)
        except (OSError, ValueError, LinkError) as exc:
            echo(f"cannot open the {'mocap source' if links else 'vehicle links'}: {exc}")
            return FlightResult(1, [])
        for f in forwards:
            echo(f"forwarding {f.vehicle} to {f.url}: its reads pass, its commands are refused")
        if forward_allow:
            echo(f"allowed from the forwards anyway: {', '.join(forward_allow)}")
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
        checks, last = preflight(
            config, raw_source, links, clock.now, params=values, allow_unstable=allow_unstable
        )
        checks += param_checks(config, values) + failsafe_lines(config, values)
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
            reason = f"arming failed: {exc}"
            events = record_refusal(config, mission, log_path, links, clock.now(), reason, echo)
            return FlightResult(1, events, log_path=log_path)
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
            params=tuple(values),
        )
        return _run_flight(prepared, mission, log_path, last, ends, max_duration)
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
    params: tuple[Mapping[str, float], ...] = ()  # each vehicle's, read before the flight


def _run_flight(
    prepared: PreparedFlight,
    mission: Mission,
    log_path: Path,
    last: PoseFrame,
    ends: _FlightEnds,
    max_duration: float | None,
) -> FlightResult:
    """Lift-off, the mission and the landing, on the one loop, from the last pre-flight frame."""
    links, clock, echo = ends.links, ends.clock, ends.echo
    bar = last.body("bar")
    n_bar = np.array(quat_axis(bar.orientation, *body_axis(prepared.config.mocap.bar_axis)))
    t0 = clock.now()
    flight_mission, offset = flight_mission_of(prepared.config, mission, bar.position, n_bar)
    flight_mission = replace(  # on the flight's clock: the phases of its summary too
        flight_mission,
        targets=tuple(replace(tg, t=tg.t + t0) for tg in flight_mission.targets),
        disturbances=tuple(replace(d, t=d.t + t0) for d in flight_mission.disturbances),
    )
    end = t0 + flight_mission.duration
    if max_duration is not None:
        end = min(end, t0 + max_duration)
    flight = assemble_flight(
        prepared,
        flight_mission,
        links,
        ends.raw_source,
        clock.now,
        log_path,
        t0,
        live=ends.live,
        end_time=end,
        # the motors spin up to ground idle, then the throttle limit ramps, MOT_SPOOL_TIME
        # each (libraries/AP_Motors/AP_MotorsMulticopter.cpp output_logic): no integral
        spool_until=t0 + 2.0 * ends.spool_time,
        console=ends.console,
        echo=echo,
        observers=ends.observers,
        vehicles={
            v.name: VehicleLimits.from_params(p, prepared.config.supervisor)
            for v, p in zip(prepared.config.vehicles, ends.params, strict=False)
        },
    )
    recorder, sup = flight.recorder, flight.supervisor
    recorder.write_event(t0, "info", "fly", f"armed; mission starts at +{offset:.1f} s")
    hard_stop = end + 60.0
    sup.sup.start = clock.now()  # the stale timers run from the loop's start
    sup.sup.bar_down_from = t0 + offset  # "bar down" once the bar flies the mission
    try:
        result = flight.loop.run(until=hard_stop)
    except KeyboardInterrupt:
        # Ctrl-C in flight: both land now (they are tied by the bar), then we exit
        recorder.write_event(clock.now(), "error", "land", "operator: interrupt (both land)")
        for link in links:
            call_quietly(link.request_mode, "LAND")
        echo("landing: level sticks streamed until both disarm (Ctrl-C again to leave)")
        landing = [
            level_channels(p, p.hover_throttle)
            for p in map(arducopter_params, prepared.config.vehicles)
        ]
        RcStreamer(links, landing, clock.now).run_until(
            lambda: not any(k.health().armed for k in links), 120.0
        )
        raise
    finally:
        flight.finish(clock.now())
        sup.watch_recording(clock.now())  # the footer's write error, if that was the first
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
        phases=flight.summary.phases(),
        recording_stopped=recorder.stopped,
    )
