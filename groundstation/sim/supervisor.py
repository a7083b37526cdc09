"""The fast simulation's supervisor: the flight's own `FailsafeMachine` (the same limits of the
config's `supervisor` section, the same transitions and reasons) on what `fly` reads of the
vehicles, taken from the simulated world at the rates `fly` asks for them (`TELEMETRY_HZ`,
as `links.STREAM_RATES_HZ`, which is not imported: it would load pymavlink): each vehicle's
battery voltage (SYS_STATUS: the battery model's, sitl/model/arducopter.py
`battery_voltage`), its tilt (ATTITUDE: the thrust direction's angle from vertical) and a
heartbeat that never fails. The geofence, the cable and bar limits and
the mocap's staleness are the machine's, every tick, on the loop's estimate.

When the machine would land the flight (a limit, a low battery), `fly` switches both vehicles
to LAND and they descend and disarm on the floor; the fast simulation's vehicles fly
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

__all__ = ["FLY_WOULD", "TELEMETRY_HZ", "SimFailsafe", "SimSupervisor"]

#: The telemetry rates `fly` requests (groundstation/flight/links.py `STREAM_RATES_HZ`).
TELEMETRY_HZ = {"SYS_STATUS": 1.0, "ATTITUDE": 5.0}
#: What `fly` does where the machine lands the flight (groundstation/flight/supervisor.py).
FLY_WOULD = "fly would switch both vehicles to LAND here: they descend and disarm on the floor"


@dataclass(frozen=True)
class SimFailsafe:
    """The failsafe that ended a fast simulation: the machine's event (time, reason) and what
    `fly` would have done."""

    event: Event
    action: str = FLY_WOULD

    def describe(self) -> str:
        """One line for the summary."""
        e = self.event
        return f"failsafe at {e.t:.2f} s: {e.reason}; {self.action} (the simulation ends)"


class _Reading:
    """A vehicle as the machine reads it (`failsafe.LinkReading`), updated in place."""

    __slots__ = ("battery_voltage", "heartbeat_age")

    def __init__(self) -> None:
        self.heartbeat_age = 0.0
        self.battery_voltage: float | None = None


class SimSupervisor:
    """The loop's supervisor in the fast simulation (module docstring): `decide` per tick;
    `events` the machine's, `failsafe` the one that ended the run (None: none did)."""

    def __init__(self, config: Config, world: Any, recorder: Any = None) -> None:
        self.machine = FailsafeMachine(config.supervisor)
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
        if t >= self._next_attitude:  # an ATTITUDE
            self._next_attitude = max(self._next_attitude + self._attitude_period, t)
            up = world.thrust_dirs[:, 2].tolist()
            if min(up) < self._cos_tilt:
                tilts = [math.acos(max(-1.0, min(1.0, z))) for z in up]
                self._log(machine.check_tilt(t, tilts))
        verdict = machine.step(t, frame, x, sp, self.readings)
        if verdict is FLYING:
            return _CONTINUE
        self._log(verdict.events)
        if verdict.land or verdict.disarm:
            landing = next((e for e in self.events if e.state in ("land", "killed")), None)
            if landing is not None:
                self.failsafe = SimFailsafe(landing)
            return Decision(integrate=False, stop=True)
        return Decision(verdict.integrate, verdict.setpoint)

    def _log(self, events: Any) -> None:
        for e in events:
            self.events.append(e)
            if self.recorder is not None:
                self.recorder.write_event(e.t, e.level, e.state, e.reason)


_CONTINUE = Decision()
