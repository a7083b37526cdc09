"""`FlightSupervisor`: the failsafe state machine plus the link actions it orders.

Every tick it hands the machine each vehicle's link report (HEARTBEAT mode and armed flag,
message ages, battery) and, when one is beyond `max_tilt`, the vehicles' tilts from their
ATTITUDE; the machine decides the pair's reaction (groundstation/flight/failsafe.py) and this
class carries it out: LAND to the vehicles the machine names, the follow's set-point, level
sticks while landing. The vehicles' own news (each mode change, each STATUSTEXT) goes to the
log's ``/events`` and the console with the supervisor's events, so the log says which vehicle
did what, and why the pair reacted.

The overrides never lapse while a vehicle is armed: with no receiver fitted, ArduCopter
holds the last sticks when the overrides stop and then fires its radio failsafe
(libraries/RC_Channel/RC_Channel.cpp ``RC_Channel::update``, ArduCopter/radio.cpp
``read_radio``), so landing streams level sticks at mid throttle (LAND ignores the throttle,
ArduCopter/mode_land.cpp) and a kill streams the throttle low; the channels are released only
after the loop, once both vehicles are disarmed."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from groundstation.config import Config
from groundstation.console.keys import OperatorCommand, apply_command
from groundstation.console.panel import VehicleEvents, format_event
from groundstation.control.actuation import level_channels
from groundstation.flight.failsafe import FLYING, Event, FailsafeMachine, LinkStatus, bar_resting
from groundstation.flight.links import LinkHealth, MavlinkVehicleLink
from groundstation.flight.setpoints import FlightSetpoints
from groundstation.logs.recorder import finite_or_none
from groundstation.loop import Decision
from groundstation.pipeline import arducopter_params
from groundstation.signals import RcCommand, Setpoint, SystemState
from mocap.frames import PoseFrame


class FlightSupervisor:
    """The loop's supervisor in flight: the `FailsafeMachine` state machine plus the link actions
    it orders (LAND mode, disarm), the operator's commands and the log of its events."""

    def __init__(
        self,
        supervisor: FailsafeMachine,
        links: Sequence[MavlinkVehicleLink],
        setpoints: FlightSetpoints,
        config: Config,
        recorder: Any = None,
        commands: Callable[[], list[OperatorCommand]] | None = None,
        end_time: float = math.inf,
        echo: Callable[[str], None] | None = None,
        spool_until: float = -math.inf,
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
        self._next_land_request: dict[str, float] = {}  # by vehicle: when to ask LAND again
        self._recording_said = False
        self.spool_until = spool_until  # the integral waits for the motors' spool-up
        self._names = [link.name for link in self.links]
        self._attitudes: list[Any] = []  # the links' last ATTITUDE and its tilts (`decide`)
        self._tilt_values: list[float] = []
        self._news = VehicleEvents()  # the vehicles' mode changes and STATUSTEXTs
        self._next_news = -math.inf
        self._modes: list[str] = []
        params = [arducopter_params(v) for v in config.vehicles]
        self._landing = tuple(
            RcCommand(0.0, v.name, level_channels(p, p.hover_throttle))
            for v, p in zip(config.vehicles, params, strict=True)
        )
        self._low = tuple(
            RcCommand(0.0, v.name, level_channels(p))
            for v, p in zip(config.vehicles, params, strict=True)
        )

    def _level(self, t: float, commands: tuple[RcCommand, ...]) -> tuple[RcCommand, ...]:
        return tuple(replace(c, t=t) for c in commands)

    def _log(self, events: Sequence[Event]) -> None:
        for e in events:
            self.events.append(e)
            if self.recorder is not None:
                self.recorder.write_event(e.t, e.level, e.state, e.reason)
            if self.echo is not None:
                self.echo(format_event(e))

    def watch_recording(self, t: float) -> None:
        """Say once, as an event, that the recorder stopped on a write error (the flight goes
        on without its log)."""
        stopped = None if self._recording_said else getattr(self.recorder, "stopped", None)
        if stopped is not None:
            self._recording_said = True
            self._log([Event(t, "warning", "log", f"{stopped.describe()}; the flight goes on")])

    def _operator(self, t: float, sp: Setpoint) -> None:
        for cmd in self.commands():
            self._log(apply_command(cmd, t, sp, self.sup, self.setpoints))

    def link_status(
        self, t: float, force: bool = False, healths: Sequence[LinkHealth] | None = None
    ) -> dict[str, LinkStatus]:
        """Each link's status for the failsafe machine (`healths`: this tick's, if fetched);
        recorded on ``/link/<name>`` at its period (or now with `force`)."""
        record = self.recorder is not None and (force or t >= self._next_link_record)
        if healths is None:
            healths = [k.health() for k in self.links]
        out = {link.name: _status(h) for link, h in zip(self.links, healths, strict=True)}
        if not record:  # every tick
            return out
        for link, h in zip(self.links, healths, strict=True):
            self.recorder.write_json(
                f"/link/{link.name}",
                t,
                {
                    "heartbeat_age": finite_or_none(h.heartbeat_age),
                    "last_message_age": finite_or_none(h.last_message_age),
                    "loss_ratio": h.loss_ratio,
                    "armed": h.armed,
                    "mode": h.mode,
                    "battery_voltage": h.battery_voltage,
                    "packets_received": h.packets_received,
                    "packets_lost": h.packets_lost,
                    "signature_rejects": h.signature_rejects,
                    "bad_data": h.bad_data,
                    "io_errors": h.io_errors,
                    "foreign_datagrams": h.foreign_datagrams,
                    "other_sysid": h.other_sysid,
                    **_forward_record(link),
                },
                "groundstation.LinkHealth",
            )
        self._next_link_record = t + 0.5
        return out

    @staticmethod
    def _tilts(healths: Sequence[LinkHealth]) -> list[float]:
        """Each vehicle's tilt from its ATTITUDE telemetry (0 before the first)."""
        out = []
        for h in healths:
            attitude, tilt = h.attitude, 0.0
            if attitude is not None:
                for a in attitude:
                    if not math.isfinite(a):
                        break
                else:
                    tilt = _tilt(attitude)
            out.append(tilt)
        return out

    def _vehicle_news(self, t: float, healths: Sequence[LinkHealth]) -> None:
        """Each vehicle's new mode and STATUSTEXTs as events, logged once (at 10 Hz)."""
        self._next_news = t + 0.1
        news = self._news
        for link, h in zip(self.links, healths, strict=True):
            news.update(t, link.name, h.mode, link.status_texts())
        if news.events:
            self._log(list(news.events))
            news.events.clear()

    def decide(self, t: float, frame: PoseFrame, x: SystemState, sp: Setpoint) -> Decision:
        # every tick at the mocap rate: one pass over the links, the tilts only recomputed
        # when an ATTITUDE arrived, the usual word a shared constant (a cold tick costs
        # about 4x a warm one: fewer calls, objects and attribute chases is what pays)
        for cmd in self.commands():
            self._log(apply_command(cmd, t, sp, self.sup, self.setpoints))
        sup = self.sup
        if t >= self.end_time and sup.state in ("fly", "hold"):
            self._log(sup.command(t, "land", sp))
        for link in self.links:  # what is queued now counts: silent means nothing came,
            link.poll()  # not that this process was late to read it
        healths = [link.health() for link in self.links]
        modes = [h.mode for h in healths]
        if t >= self._next_news or modes != self._modes:  # a new mode: said before the reaction
            self._modes = modes
            self._vehicle_news(t, healths)
        attitudes = [h.attitude for h in healths]
        if attitudes != self._attitudes:  # equal attitudes, equal tilts
            self._attitudes, self._tilt_values = attitudes, self._tilts(healths)
        tilts, max_tilt = self._tilt_values, sup.limits.max_tilt
        tilted = None
        for a in tilts:
            if a > max_tilt:  # else the machine has nothing to check
                tilted = tilts
                break
        if self.recorder is not None and t >= self._next_link_record:
            self.link_status(t, healths=healths)  # recorded at its period
            self.watch_recording(t)
        verdict = sup.step(t, frame, x, sp, dict(zip(self._names, healths, strict=True)), tilted)
        if verdict.events:
            self._log(verdict.events)
        if verdict is FLYING:
            return _INTEGRATE if t >= self.spool_until else _FREEZE
        if verdict.disarm:
            if not self._ordered_disarm:
                for link in self.links:
                    link.request_disarm(force=True)
                self._ordered_disarm = True
            return Decision(integrate=False, commands=self._level(t, self._low), stop=True)
        if self.sup.state == "descend" and self.sup.descent_done(t) and bar_resting(x):
            self._log(self.sup.touchdown(t))
            verdict = replace(verdict, land=True, state="land")
        if verdict.land or verdict.state == "follow":
            self._request_land(t, healths)
        if verdict.land:
            if not self._ordered_land:
                self._ordered_land = True
                self._landing_since = t
            lim = self.config.supervisor
            disarmed = all(  # a silent vehicle lands on its own
                not h.armed
                or h.heartbeat_age > lim.heartbeat_timeout
                or h.last_message_age > lim.silence_timeout
                for h in (link.health() for link in self.links)
            )
            done = disarmed and self._landing_since is not None and t - self._landing_since > 1.0
            if done:  # the log ends with the disarmed vehicles and their last words
                self.link_status(t, force=True)
                self._vehicle_news(t, [link.health() for link in self.links])
            return Decision(integrate=False, commands=self._level(t, self._landing), stop=done)
        return Decision(verdict.integrate and t >= self.spool_until, verdict.setpoint)

    def _request_land(self, t: float, healths: Sequence[LinkHealth]) -> None:
        """LAND to each vehicle the machine asks it of: at once, then every 0.5 s until its
        heartbeat says LAND (a vehicle that left on its own mode, or disarmed, is not asked)."""
        first = not self._ordered_land
        for link, h in zip(self.links, healths, strict=True):
            name = link.name
            if not self.sup.wants_land(name) or h.mode == "LAND" or not (h.armed or first):
                continue
            if t >= self._next_land_request.get(name, -math.inf):
                self._next_land_request[name] = t + 0.5
                link.request_mode("LAND")


def _status(h: LinkHealth) -> LinkStatus:
    return LinkStatus(h.heartbeat_age, h.battery_voltage, h.last_message_age, h.armed, h.mode)


_INTEGRATE = Decision(True, None)  # the usual words (Decision is frozen: shared)
_FREEZE = Decision(False, None)


def _tilt(attitude: Sequence[float]) -> float:
    """rad from level of a (roll, pitch, yaw) attitude (NED/FRD, ZYX Euler): the body z axis
    against the vertical, cos(tilt) = cos(roll) cos(pitch)."""
    c = math.cos(attitude[0]) * math.cos(attitude[1])
    return math.acos(max(-1.0, min(1.0, c)))


def _forward_record(link: MavlinkVehicleLink) -> dict[str, Any]:
    """The link's forwards' counters as the ``/link/<name>`` record's ``forward`` (none
    without forwards)."""
    counters = link.forward_counters()
    return {} if counters is None else {"forward": counters}
