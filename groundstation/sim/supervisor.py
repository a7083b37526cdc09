"""The fast simulation's supervisor: the flight's own `FailsafeMachine` (the same limits of the
config's `supervisor` section, the same transitions and reasons) on what `fly` reads of the
vehicles, taken from the simulated world at the rates `fly` asks for them (`TELEMETRY_HZ`,
as `links.STREAM_RATES_HZ`, which is not imported: it would load pymavlink): each vehicle's
battery voltage (SYS_STATUS: the battery model's, sitl/model/arducopter.py
`battery_voltage`), its tilt (ATTITUDE: the thrust direction's angle from vertical) and a
heartbeat that never fails. The geofence, the cable and bar limits and
the mocap's staleness are the machine's, every tick, on the loop's estimate.

When the machine would land the flight (a limit) or a vehicle leaves the plan (its tilt, its
battery failsafe after BATT_LOW_TIMER: the pair reaction), `fly` switches both vehicles to
LAND, or has the other follow the departed one down; the fast simulation's vehicles fly
STABILIZE only, so the simulation ends at that tick and says what `fly` would have done
(`SimFailsafe`): a summary never goes on past a failsafe to distances outside the arena.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from groundstation.config import Config
from groundstation.flight.failsafe import FLYING, Event, FailsafeMachine
from groundstation.loop import Decision
from groundstation.signals import Setpoint, SystemState
from mocap.frames import PoseFrame
from sitl.model.arducopter import battery_voltage
from sitl.model.params import battery_params

__all__ = ["FLY_WOULD", "FLY_WOULD_FOLLOW", "TELEMETRY_HZ", "SimFailsafe", "SimSupervisor"]

#: The telemetry rates `fly` requests (groundstation/flight/links.py `STREAM_RATES_HZ`).
TELEMETRY_HZ = {"SYS_STATUS": 1.0, "ATTITUDE": 5.0}
#: What `fly` does where the machine lands the flight (groundstation/flight/supervisor.py).
FLY_WOULD = "fly would switch both vehicles to LAND here: they descend and disarm on the floor"
#: What `fly` does where one vehicle leaves the plan (the pair reaction, docs/operator.md).
FLY_WOULD_FOLLOW = (
    "fly would have the other vehicle follow it with the bar level, then land both with it"
)


@dataclass(frozen=True)
class SimFailsafe:
    """The failsafe that ended a fast simulation: the machine's events of that tick (the first
    is the cause: a limit, a vehicle that left the plan; a second vehicle's departure in the
    same tick lands both) and what `fly` would have done."""

    events: tuple[Event, ...]
    action: str = FLY_WOULD

    @property
    def event(self) -> Event:
        """The cause: the tick's first event."""
        return self.events[0]

    @property
    def reason(self) -> str:
        """Every event's reason of that tick, in order."""
        return "; ".join(e.reason for e in self.events)

    def describe(self) -> str:
        """One line for the summary."""
        return (
            f"failsafe at {self.event.t:.2f} s: {self.reason}; {self.action} (the simulation ends)"
        )


class _Reading:
    """A vehicle as the machine reads it (`failsafe.LinkReading`), updated in place."""

    __slots__ = ("armed", "battery_voltage", "heartbeat_age", "last_message_age", "mode")

    def __init__(self) -> None:
        self.heartbeat_age = 0.0
        self.last_message_age = 0.0
        self.battery_voltage: float | None = None
        self.armed = True
        self.mode = "STABILIZE"


class SimSupervisor:
    """The loop's supervisor in the fast simulation (module docstring): `decide` per tick;
    `events` the machine's, `failsafe` the one that ended the run (None: none did)."""

    def __init__(self, config: Config, world: Any, recorder: Any = None) -> None:
        floor = config.sim.floor  # the world's floor is the supervisor's (None: no floor)
        self.machine = FailsafeMachine(
            config.supervisor, floor_height=floor or 0.0, bar_down=floor is not None
        )
        self.world = world
        self.recorder = recorder
        self.battery = battery_params(config.sim)
        self.readings = {v.name: _Reading() for v in config.vehicles}
        self._cos_tilt = math.cos(config.supervisor.max_tilt)
        self._battery_period = 1.0 / TELEMETRY_HZ["SYS_STATUS"]
        self._attitude_period = 1.0 / TELEMETRY_HZ["ATTITUDE"]
        self._next_battery = self._next_attitude = -math.inf
        self.events: list[Event] = []
        self.failsafe: SimFailsafe | None = None

    def decide(self, t: float, frame: PoseFrame, x: SystemState, sp: Setpoint) -> Decision:
        world, machine = self.world, self.machine
        if t >= self._next_battery:  # a SYS_STATUS
            self._next_battery = max(self._next_battery + self._battery_period, t)
            volts = battery_voltage(world.t - world.t0, self.battery)
            for reading in self.readings.values():
                reading.battery_voltage = volts
        tilts = None
        if t >= self._next_attitude:  # an ATTITUDE
            self._next_attitude = max(self._next_attitude + self._attitude_period, t)
            up = world.thrust_dirs[:, 2].tolist()
            if min(up) < self._cos_tilt:
                tilts = [math.acos(max(-1.0, min(1.0, z))) for z in up]
        verdict = machine.step(t, frame, x, sp, self.readings, tilts)
        if verdict is FLYING:
            return _CONTINUE
        self._log(verdict.events)
        if verdict.land or verdict.disarm or verdict.state == "follow":
            ending = tuple(e for e in verdict.events if e.state in _ENDING)
            if ending:
                action = FLY_WOULD if ending[-1].state != "follow" else FLY_WOULD_FOLLOW
                self.failsafe = SimFailsafe(ending, action)
            return Decision(integrate=False, stop=True)
        return Decision(verdict.integrate, verdict.setpoint)

    def _log(self, events: Any) -> None:
        for e in events:
            self.events.append(e)
            if self.recorder is not None:
                self.recorder.write_event(e.t, e.level, e.state, e.reason)


_CONTINUE = Decision()
_ENDING = ("follow", "land", "killed")  # the states the fast simulation cannot fly on
