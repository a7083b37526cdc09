"""The supervisor: watches the mocap, the links and the limits, and may replace the command.

States and what triggers them (limits in the config's `supervisor` section):

- ``fly``: the mission or the operator's set-points.
- ``hold``: a mocap body older than T1 (`stale_hold`), or the operator's hold: the set-point
  is frozen where it was and the integral stops (the paper's (43) would otherwise wind up on a
  stale error). Fresh poses (for mocap) or resume (for the operator) return to ``fly``.
- ``land``: both vehicles are switched to ArduCopter's LAND mode (they are tied together: one
  down means both down): a body older than T2 (`stale_land`), either link's heartbeat lost,
  geofence, vehicle tilt, cable angle or bar pitch beyond limits, battery low, operator abort.
- ``descend``: the operator's land: the ground station lowers the bar to the floor on the
  controller, then the vehicles land and disarm.
- ``killed``: the operator's kill key: disarm both at once, in the same tick.

Every transition is returned as an `Event` with its reason, for the log and the console.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from groundstation.config import SupervisorConfig
from groundstation.signals import Setpoint, SystemState, direct_init
from mocap.frames import PoseFrame
from mocap.geometry import cable_angle

__all__ = ["FLYING", "STATES", "Event", "FailsafeMachine", "LinkReading", "LinkStatus", "Verdict"]

STATES = ("fly", "hold", "descend", "land", "killed")
_NEVER = -math.inf  # the last sight of a body never seen


@dataclass(frozen=True)
class Event:
    """A supervisor transition: time (s), level ("info" | "warning" | "error"), new state, why."""

    t: float
    level: str
    state: str
    reason: str


@direct_init
@dataclass(frozen=True)
class LinkStatus:
    """What the supervisor needs of a vehicle link (`LinkHealth` of the links has it)."""

    heartbeat_age: float
    battery_voltage: float | None = None


class LinkReading(Protocol):
    """What `FailsafeMachine.step` reads of a link: a `LinkStatus`, or the links' own
    `LinkHealth` (the flight passes those as they are, one object fewer per link and tick)."""

    @property
    def heartbeat_age(self) -> float: ...

    @property
    def battery_voltage(self) -> float | None: ...


@direct_init
@dataclass(frozen=True)
class Verdict:
    """The supervisor's word for one tick.

    state: one of STATES.  integrate: False freezes the integral.  setpoint: replaces the
    mission's, or None.  land: switch both vehicles to LAND now.  disarm: disarm both now.
    events: transitions that happened this tick.
    """

    state: str
    integrate: bool
    setpoint: Setpoint | None
    land: bool
    disarm: bool
    events: tuple[Event, ...]


class FailsafeMachine:
    """The failsafe state machine (fly, hold, descend, land, killed); `step` is called once
    per tick and returns a `Verdict`."""

    def __init__(
        self,
        limits: SupervisorConfig,
        body_names: Sequence[str] = ("bar", "uav1", "uav2"),
        descent_rate: float = 0.15,
        floor_height: float = 0.0,
        airborne_height: float = 0.15,
        start: float = -math.inf,
    ) -> None:
        """`start`: when the flight starts (s, the loop's clock). Every body counts as seen
        then (the pre-flight check saw them all), so the stale timers run from the start and
        not from the first frame that holds the body: a flight's first frames may hold none
        (the plausibility gate believes a body only after `confirm_frames` frames). Without
        it a body never seen is stale at once, and lands nothing until one was seen."""
        self.limits = limits
        self.start = start
        self.body_names = tuple(body_names)
        self.descent_rate = descent_rate
        self.floor_height = floor_height
        self.airborne_height = airborne_height  # m: bar higher than this hangs on its cables
        self.state = "fly"
        self._last_seen: dict[str, float] = {}
        self._held: Setpoint | None = None
        self._operator_hold = False
        self._operator_said: str | None = None  # the transition hold()/resume() reported
        self._descend_from: tuple[float, Setpoint] | None = None

    # --- operator commands (from the console; applied on the next step) -----------------
    def hold(self, t: float) -> Event | None:
        """The operator's hold: its event now (once), the transition on the next `step`."""
        if self.state not in ("fly", "hold") or self._operator_hold:
            return None
        self._operator_hold = True
        self._operator_said = "hold"
        return Event(t, "info", "hold", "operator: hold")

    def resume(self, t: float) -> Event | None:
        """The operator's resume (of their own hold): its event now, the transition on the
        next `step` once the mocap is fresh."""
        if self.state in ("land", "killed", "descend") or not self._operator_hold:
            return None
        self._operator_hold = False
        self._operator_said = "fly"
        return Event(t, "info", "fly", "operator: resume")

    def _to(self, t: float, state: str, level: str, reason: str, out: list[Event]) -> None:
        if self.state == state:
            return
        self.state = state
        if self._operator_said == state and reason.startswith("operator: "):
            self._operator_said = None  # hold() / resume() reported it already: once
            return
        out.append(Event(t, level, state, reason))

    def command(self, t: float, name: str, sp: Setpoint) -> list[Event]:
        """Operator commands: "land" (controlled descent), "abort" (LAND now), "kill"."""
        out: list[Event] = []
        if name == "kill" and self.state != "killed":
            self._to(t, "killed", "error", "operator: kill (disarm both)", out)
        elif name == "abort" and self.state not in ("land", "killed"):
            self._to(t, "land", "warning", "operator: abort (both land now)", out)
        elif name == "land" and self.state in ("fly", "hold"):
            self._descend_from = (t, sp)
            self._to(t, "descend", "info", "operator: land (bar to the floor)", out)
        return out

    def touchdown(self, t: float) -> list[Event]:
        """The operator's descent has put the bar on the floor: descend -> land (the vehicles
        land and disarm)."""
        out: list[Event] = []
        if self.state == "descend":
            self._to(t, "land", "info", "bar on the floor: vehicles land", out)
        return out

    # --- the per-tick decision -------------------------------------------------------------
    def step(
        self,
        t: float,
        frame: PoseFrame,
        x: SystemState,
        sp: Setpoint,
        links: Mapping[str, LinkReading] | None = None,
    ) -> Verdict:
        events: list[Event] = []
        last_seen, tc = self._last_seen, frame.capture_time
        for b in frame.bodies:
            if b.valid:
                last_seen[b.name] = tc
        if self.state not in ("land", "killed"):
            self._check_land(t, x, links or _NO_LINKS, events)
        state = self.state
        if state in ("fly", "hold"):
            stale = self._stale_bodies(t, self.limits.stale_hold)
            if stale or self._operator_hold:
                if state == "fly":
                    self._held = replace(sp, v=None, n_dot=None)  # held still
                    why = f"mocap stale: {', '.join(stale)}" if stale else "operator: hold"
                    self._to(t, "hold", "warning" if stale else "info", why, events)
            elif state == "hold":
                self._held = None
                why = "operator: resume" if self._operator_said == "fly" else "mocap fresh again"
                self._to(t, "fly", "info", why, events)
            elif not events:
                return FLYING  # the usual tick: nothing new
            state = self.state
        setpoint = None
        integrate = True
        if state == "hold":
            setpoint = self._held
            integrate = False
        elif state == "descend":
            setpoint = self._descent_setpoint(t)
            integrate = False
        return Verdict(
            state, integrate, setpoint, state == "land", state == "killed", tuple(events)
        )

    def body_ages(self, t: float) -> dict[str, float]:
        """s since each body was last seen valid (inf if never)."""
        return {n: t - self._last_seen.get(n, -math.inf) for n in self.body_names}

    def _stale_bodies(self, t: float, limit: float) -> list[str]:
        seen, start = self._last_seen.get, self.start
        for n in self.body_names:  # every tick, twice: the list only when one is stale
            if t - seen(n, start) > limit:
                return [n for n in self.body_names if t - seen(n, start) > limit]
        return _NONE_STALE

    def _check_land(
        self, t: float, x: SystemState, links: Mapping[str, LinkReading], events: list[Event]
    ) -> None:
        lim = self.limits
        reasons: list[str] = []
        stale = self._stale_bodies(t, lim.stale_land)
        if stale and (self._last_seen or self.start > _NEVER):
            reasons.append(f"mocap lost > {lim.stale_land:g} s: {', '.join(stale)}")
        for name, st in links.items():
            if st.heartbeat_age > lim.heartbeat_timeout:
                reasons.append(f"{name} link lost ({st.heartbeat_age:.1f} s without heartbeat)")
            if st.battery_voltage is not None and st.battery_voltage < lim.min_battery_voltage:
                reasons.append(f"{name} battery low ({st.battery_voltage:.2f} V)")
        if x.valid:  # plain floats: numpy's per-call cost on 3-vectors is most of a tick's
            p = x.p.tolist()
            airborne = p[2] > self.airborne_height  # cables are slack on the floor
            lo0, lo1, lo2 = lim.geofence_min
            hi0, hi1, hi2 = lim.geofence_max
            p_uav = x.p_uav.tolist()
            for name, q in (("bar", p), ("uav1", p_uav[0]), ("uav2", p_uav[1])):
                q0, q1, q2 = q
                if q0 < lo0 or q1 < lo1 or q2 < lo2 or q0 > hi0 or q1 > hi1 or q2 > hi2:
                    reasons.append(f"geofence: {name} at ({q0:.2f}, {q1:.2f}, {q2:.2f})")
            if airborne:
                for i, c in enumerate(x.cable_dirs.tolist()):
                    angle = cable_angle(c[2])  # NaN (unknown) is not beyond the limit
                    if angle > lim.max_cable_angle:
                        reasons.append(f"cable {i + 1} angle {math.degrees(angle):.0f} deg")
                pitch = math.asin(_unit_clamp(x.n.item(2)))
                if abs(pitch) > lim.max_bar_pitch:
                    reasons.append(f"bar pitch {math.degrees(pitch):.0f} deg")
        if reasons:
            self._to(t, "land", "error", "; ".join(reasons), events)

    def check_tilt(self, t: float, tilts: Sequence[float]) -> list[Event]:
        """Vehicle tilt (rad, from ATTITUDE telemetry) beyond the limit -> land."""
        out: list[Event] = []
        for i, a in enumerate(tilts):
            if a > self.limits.max_tilt and self.state not in ("land", "killed"):
                self._to(t, "land", "error", f"uav{i + 1} tilt {math.degrees(a):.0f} deg", out)
        return out

    def _descent_setpoint(self, t: float) -> Setpoint:
        assert self._descend_from is not None
        t0, sp0 = self._descend_from
        z = max(self.floor_height, float(sp0.p[2]) - self.descent_rate * (t - t0))
        p = np.array([sp0.p[0], sp0.p[1], z])
        v = np.array([0.0, 0.0, -self.descent_rate]) if z > self.floor_height else None
        return replace(sp0, t=t, p=p, v=v, n_dot=None if v is None else np.zeros(3))

    def descent_done(self, t: float) -> bool:
        """The descent's set-point has reached the floor."""
        return self._descend_from is not None and float(self._descent_setpoint(t).p[2]) <= (
            self.floor_height + 1e-9
        )


FLYING = Verdict("fly", True, None, False, False, ())
"""The usual tick's verdict (fly, nothing new): `step` returns this one instance."""
_NO_LINKS: Mapping[str, LinkReading] = {}
_NONE_STALE: list[str] = []  # never appended to


def _unit_clamp(v: float) -> float:
    """max(-1.0, min(1.0, v)) without the builtins' cost, NaN -> 1.0 as theirs."""
    m = v if v < 1.0 else 1.0
    return m if m > -1.0 else -1.0
