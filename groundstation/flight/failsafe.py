"""The supervisor: watches the mocap, the links and the limits, and may replace the command.

States and what triggers them (limits in the config's `supervisor` section):

- ``fly``: the mission or the operator's set-points.
- ``hold``: a mocap body older than T1 (`stale_hold`), or the operator's hold: the set-point
  is frozen where it was and the integral stops (the paper's (43) would otherwise wind up on a
  stale error). Fresh poses (for mocap) or resume (for the operator) return to ``fly``.
- ``follow``: the pair reaction. A vehicle left the plan: it is silent (no message for
  `silence_timeout`, or no heartbeat for `heartbeat_timeout`), it reports a mode the ground
  station did not command, it disarmed, it tilts past `max_tilt`, or its battery failsafe
  fired (the firmware's own rule on its BATT_* parameters, `sitl.model.battery_monitor`).
  It flies on its own now (its firmware's failsafe, a safety pilot), tied to the others by
  the bar: the others stay on the law, the set-point held where it was with the bar level,
  its height following the departed vehicle's measured height (and its vertical speed as
  the set-point's rate), the integral frozen. When that vehicle descends faster than a
  quarter of its LAND_SPEED (its firmware's LAND after any pause), or the bar rests on the
  floor, the others switch to LAND too: both descend at the firmware's LAND speed. A silent
  or tilted vehicle, or one whose battery failsafe has no action of its own, is asked to
  LAND too.
- ``land``: both vehicles are switched to ArduCopter's LAND mode (they are tied together: one
  down means both down): a body older than T2 (`stale_land`), geofence, cable angle or bar
  pitch beyond limits, the bar down on the floor unplanned (after it has flown, resting more
  than `BAR_DROP` below the plan's height), operator abort, the end of a follow, or no
  vehicle left to follow with.
- ``descend``: the operator's land: the ground station lowers the bar to the floor on the
  controller, then the vehicles land and disarm.
- ``killed``: the operator's kill key: disarm both at once, in the same tick.

Every transition is returned as an `Event` with its reason (which vehicle did what, and what
the pair does), for the log and the console.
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
from sitl.model.battery_monitor import (
    CRITICAL,
    LEVEL_NAMES,
    NONE,
    BatteryFailsafe,
    BatteryLimits,
)

__all__ = [
    "FLYING",
    "STATES",
    "Departure",
    "Event",
    "FailsafeMachine",
    "LinkReading",
    "LinkStatus",
    "VehicleLimits",
    "Verdict",
    "bar_resting",
]

STATES = ("fly", "hold", "descend", "follow", "land", "killed")
COMMANDED_MODES = {"land": ("LAND", "STABILIZE")}  # STABILIZE until the LAND order arrives
FLOWN_MODES = ("STABILIZE",)  # what the vehicles fly in every other state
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
    """What the supervisor needs of a vehicle link (`LinkHealth` of the links has it): s since
    its last HEARTBEAT and its last message of any kind, its battery (V, SYS_STATUS), and
    the armed flag and mode of its last HEARTBEAT."""

    heartbeat_age: float
    battery_voltage: float | None = None
    last_message_age: float = 0.0
    armed: bool = True
    mode: str = "STABILIZE"


class LinkReading(Protocol):
    """What `FailsafeMachine.step` reads of a link: a `LinkStatus`, or the links' own
    `LinkHealth` (the flight passes those as they are, one object fewer per link and tick)."""

    @property
    def heartbeat_age(self) -> float: ...

    @property
    def battery_voltage(self) -> float | None: ...

    @property
    def last_message_age(self) -> float: ...

    @property
    def armed(self) -> bool: ...

    @property
    def mode(self) -> str: ...


_DEFAULT_BATTERY = BatteryLimits()


@dataclass(frozen=True)
class VehicleLimits:
    """What the supervisor knows of one vehicle's firmware, from its parameters read before
    the flight: its battery failsafe (BATT_LOW_VOLT, BATT_CRT_VOLT, BATT_LOW_TIMER,
    BATT_FS_LOW_ACT, BATT_FS_CRT_ACT) and its LAND_SPEED (m/s)."""

    battery: BatteryLimits = _DEFAULT_BATTERY
    land_speed: float = 0.5

    @classmethod
    def from_params(cls, params: Mapping[str, float], limits: SupervisorConfig) -> VehicleLimits:
        """A vehicle's limits from its parameters; one it did not report is its firmware
        default, except BATT_LOW_VOLT: `supervisor.min_battery_voltage`."""
        battery = BatteryLimits.from_params({"BATT_LOW_VOLT": limits.min_battery_voltage, **params})
        return cls(battery, abs(float(params.get("LAND_SPEED", 50.0))) / 100.0)


@dataclass(frozen=True)
class Departure:
    """A vehicle that left the plan: its name, what it did, and whether the ground station
    asks it to LAND (a silent or tilted one may still hear; one whose firmware or pilot
    chose its mode is left alone)."""

    vehicle: str
    why: str
    land_it: bool


class _Watch:
    """The supervisor's running view of one vehicle (mutable, the machine's own)."""

    def __init__(self, index: int, limits: VehicleLimits) -> None:
        self.index = index
        self.limits = limits
        self.battery = BatteryFailsafe(limits.battery)
        self.was_armed = False
        self.left: Departure | None = None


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
        vehicles: Mapping[str, VehicleLimits] | None = None,
        bar_down: bool = True,
        bar_down_from: float = -math.inf,
        level_time: float = 0.0,
    ) -> None:
        """`start`: when the flight starts (s, the loop's clock). Every body counts as seen
        then (the pre-flight check saw them all), so the stale timers run from the start and
        not from the first frame that holds the body: a flight's first frames may hold none
        (the plausibility gate believes a body only after `confirm_frames` frames). Without
        it a body never seen is stale at once, and lands nothing until one was seen.
        `vehicles`: each vehicle's `VehicleLimits` by name (the vehicles are
        ``body_names[1:]``, uav1 = index 0); default: the firmware defaults with
        `limits.min_battery_voltage` as BATT_LOW_VOLT. `bar_down`: land when the bar comes
        down on the floor unplanned (`BAR_DROP`; off only in a simulation without a floor),
        armed once the bar has flown at or after `bar_down_from` (s, the loop's clock: `fly`
        sets the mission's start, after its lift-off, whose first tug may bounce the bar).
        The links' silence and heartbeat timers run from `start` too: the arming saw both
        vehicles speak, and nothing reads a link between it and the loop's first tick.
        `level_time`: s the descent first holds the bar where it is with its axis levelled
        (the admittance law's (19) turns a tilted load level; 0: the PID law's n* is level)."""
        self.limits = limits
        self.level_time = level_time
        self.bar_down = bar_down
        self.bar_down_from = bar_down_from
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
        self._bar_flew = False  # the bar has hung on its cables (above airborne_height)
        self._bar_down_since: float | None = None  # since when it rests, the plan above
        given = vehicles or {}
        fallback = VehicleLimits.from_params({}, limits)
        self._watches = {
            name: _Watch(i, given.get(name, fallback)) for i, name in enumerate(self.body_names[1:])
        }
        self.departures: dict[str, Departure] = {}
        # the follow: (the departed vehicle's index and limits, the set-point it began from,
        # that vehicle's height then, or None until a valid state), and its newest set-point
        self._follow: tuple[_Watch, Setpoint, float | None] | None = None
        self._follow_sp: Setpoint | None = None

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
        """Operator commands: "land" (controlled descent; while following, LAND now),
        "abort" (LAND now), "kill"."""
        out: list[Event] = []
        if name == "kill" and self.state != "killed":
            self._to(t, "killed", "error", "operator: kill (disarm both)", out)
        elif name == "abort" and self.state not in ("land", "killed"):
            self._to(t, "land", "warning", "operator: abort (both land now)", out)
        elif name == "land" and self.state == "follow":
            self._to(t, "land", "warning", "operator: land (both land now)", out)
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
        tilts: Sequence[float] | None = None,
    ) -> Verdict:
        """One tick: `links` each vehicle's link by name, `tilts` each vehicle's tilt from
        level (rad, its ATTITUDE telemetry; None: all below `max_tilt`, the usual tick)."""
        events: list[Event] = []
        last_seen, tc = self._last_seen, frame.capture_time
        for b in frame.bodies:
            if b.valid:
                last_seen[b.name] = tc
        if self.state != "killed" and (links or tilts):
            self._watch(t, x, sp, links or _NO_LINKS, tilts, events)
        if self.state not in ("land", "killed"):
            self._check_land(t, x, sp, events)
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
        elif state == "follow":
            self._follow_update(t, x, events)
            state = self.state
        setpoint = None
        integrate = True
        if state == "hold":
            setpoint = self._held
            integrate = False
        elif state == "descend":
            setpoint = self._descent_setpoint(t)
            integrate = False
        elif state == "follow":
            setpoint = self._follow_sp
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

    def _check_land(self, t: float, x: SystemState, sp: Setpoint, events: list[Event]) -> None:
        lim = self.limits
        reasons: list[str] = []
        stale = self._stale_bodies(t, lim.stale_land)
        if stale and (self._last_seen or self.start > _NEVER):
            reasons.append(f"mocap lost > {lim.stale_land:g} s: {', '.join(stale)}")
        if x.valid:  # plain floats: numpy's per-call cost on 3-vectors is most of a tick's
            p = x.p.tolist()
            airborne = p[2] > self.airborne_height  # cables are slack on the floor
            if airborne:
                self._bar_flew = self._bar_flew or t >= self.bar_down_from
            elif self._bar_flew and self.bar_down and self.state in ("fly", "hold"):
                planned = float((self._held or sp).p[2]) if self.state == "hold" else sp.p[2]
                down = self.floor_height + BAR_RESTING
                if p[2] < down and planned > down + BAR_DROP:
                    if self._bar_down_since is None:
                        self._bar_down_since = t
                    elif t - self._bar_down_since > BAR_DOWN_TIME:
                        reasons.append(
                            f"bar down: on the floor (z {p[2]:.2f} m) for "
                            f"{t - self._bar_down_since:.1f} s where the plan holds it at "
                            f"{planned:.2f} m"
                        )
                else:
                    self._bar_down_since = None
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

    # --- the pair: each vehicle's reports -------------------------------------------------
    def _watch(
        self,
        t: float,
        x: SystemState,
        sp: Setpoint,
        links: Mapping[str, LinkReading],
        tilts: Sequence[float] | None,
        events: list[Event],
    ) -> None:
        """Each vehicle's link report and tilt against the plan: the first thing that shows
        it left (silent, disarmed, a mode not commanded, its battery failsafe, tilt) is its
        `Departure`, and the pair reacts (`_depart`)."""
        lim = self.limits
        modes = COMMANDED_MODES.get(self.state, FLOWN_MODES)
        for name, st in links.items():
            w = self._watches.get(name)
            if w is None or w.left is not None:
                continue
            since = t - self.start  # no older than the loop: the arming heard both
            quiet, beat = min(st.last_message_age, since), min(st.heartbeat_age, since)
            if quiet > lim.silence_timeout or beat > lim.heartbeat_timeout:
                why = (
                    f"silent ({quiet:.1f} s without a message)"
                    if quiet > lim.silence_timeout
                    else f"link lost ({beat:.1f} s without heartbeat)"
                )
                self._depart(t, x, sp, Departure(name, why, True), events)
                continue
            if st.armed:
                w.was_armed = True
            elif w.was_armed and self.state != "land":  # LAND disarms on touchdown
                self._depart(t, x, sp, Departure(name, "disarmed", False), events)
                continue
            mode = st.mode
            if mode not in modes and mode != "UNKNOWN":
                why = f"mode {mode}, not commanded"
                self._depart(t, x, sp, Departure(name, why, False), events)
                continue
            volts = st.battery_voltage
            level = w.battery.update(t, volts)
            if level != NONE:
                b = w.limits.battery
                critical = level == CRITICAL
                threshold = b.critical_voltage if critical else b.low_voltage
                why = (
                    f"battery {LEVEL_NAMES[level]}: {volts or 0.0:.2f} V below "
                    f"{'BATT_CRT_VOLT' if critical else 'BATT_LOW_VOLT'} {threshold:g} V "
                    f"for more than {b.timer:g} s"
                )
                # a firmware with an action of its own lands itself (after its pause)
                self._depart(t, x, sp, Departure(name, why, b.action(level) == 0), events)
        if tilts is not None:
            names = list(self._watches)
            for i, a in enumerate(tilts):
                w = self._watches[names[i]] if i < len(names) else None
                if w is not None and w.left is None and a > lim.max_tilt:
                    why = f"tilt {math.degrees(a):.0f} deg"
                    self._depart(t, x, sp, Departure(names[i], why, True), events)

    def _depart(
        self, t: float, x: SystemState, sp: Setpoint, d: Departure, events: list[Event]
    ) -> None:
        """`d.vehicle` left the plan: the others follow its height with the bar level, or,
        with no other vehicle left to fly (or already landing), both land."""
        w = self._watches[d.vehicle]
        w.left = d
        self.departures[d.vehicle] = d
        state = self.state
        if state in ("land", "killed"):  # landing already: say so, change nothing
            events.append(Event(t, "warning", state, f"{d.vehicle} {d.why}"))
            return
        others = [n for n, o in self._watches.items() if o.left is None]
        if not others or state == "follow":
            self._to(t, "land", "error", f"{d.vehicle} {d.why}: both land", events)
            return
        if state == "hold":
            base = self._held if self._held is not None else sp
        elif state == "descend":
            base = self._descent_setpoint(t)
        else:
            base = sp
        base = replace(base, v=None, n_dot=None)
        z0 = float(x.p_uav[w.index][2]) if x.valid else None
        self._follow, self._follow_sp = (w, base, z0), base
        why = (
            f"{d.vehicle} {d.why}: {', '.join(others)} follows {d.vehicle}'s height, the bar level"
        )
        self._to(t, "follow", "error", why, events)

    def _follow_update(self, t: float, x: SystemState, events: list[Event]) -> None:
        """The follow's set-point this tick: the departed vehicle's height change since the
        reaction moves the held set-point's height (never below the floor), its vertical
        speed is the set-point's rate; it descending faster than `DESCENT_TRIGGER` of its
        LAND_SPEED, or the bar on the floor, ends the follow: the others land with it."""
        assert self._follow is not None
        w, base, z0 = self._follow
        if not x.valid:
            return  # the last set-point holds; stale mocap lands both (`_check_land`)
        z_k = float(x.p_uav[w.index][2])
        if z0 is None:
            z0 = z_k
            self._follow = (w, base, z0)
        p = base.p.tolist()
        z = max(self.floor_height, p[2] + z_k - z0)
        v_k = float(x.v_uav[w.index][2])
        moving = z > self.floor_height
        rate, n_dot = (np.array([0.0, 0.0, v_k]), _ZERO3) if moving else (None, None)
        self._follow_sp = Setpoint(t, np.array([p[0], p[1], z]), base.n, rate, n_dot)
        others = ", ".join(n for n, o in self._watches.items() if o.left is None)
        if v_k < -DESCENT_TRIGGER * w.limits.land_speed:
            why = f"{self.body_names[w.index + 1]} descends at {-v_k:.2f} m/s: "
            self._to(t, "land", "error", f"{why}{others} lands with it", events)
        elif bar_resting(x):
            self._to(t, "land", "info", f"bar on the floor: {others} lands", events)

    def wants_land(self, vehicle: str) -> bool:
        """Whether the ground station asks `vehicle` to LAND now: every vehicle while landing
        but one whose own firmware or pilot took it (a mode not commanded, disarmed); while
        following, the departed vehicle if it is silent, tilted or low without a battery
        action of its own."""
        w = self._watches.get(vehicle)
        left = w.left if w is not None else None
        if self.state == "land":
            return left is None or left.land_it
        return self.state == "follow" and left is not None and left.land_it

    def _descent_setpoint(self, t: float) -> Setpoint:
        assert self._descend_from is not None
        t0, sp0 = self._descend_from
        if self.level_time > 0.0:  # level first: a held set-point, then the descent
            t0 += self.level_time
            sp0 = replace(sp0, n=_level(sp0.n))
            if t < t0:
                return replace(sp0, t=t, v=None, n_dot=None)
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
_ZERO3 = np.zeros(3)  # a still direction n* (never written to)
DESCENT_TRIGGER = 0.25
"""The departed vehicle descending faster than this fraction of its LAND_SPEED is its LAND
descent (after any failsafe pause): the others land with it. Its estimated vertical speed
holds within 0.02 m/s of 0 while it holds altitude (a wire flight's log)."""


BAR_RESTING = 0.08
"""m above the floor: the bar's estimated centre below this rests on the floor."""
BAR_DROP = 0.2
"""m: the bar resting on the floor for more than `BAR_DOWN_TIME` while the plan holds it more
than this above that height has come down unplanned (a heavy bar, a thrust shortfall): both
land. A planned landing lowers the set-point with the bar, a lift-off starts with the bar on
the floor (it has not flown yet)."""
BAR_DOWN_TIME = 2.0
"""s the bar may rest on the floor unplanned before both land: a brief touch of a sag that
the integral (43) recovers is no failure."""


def _level(n: np.ndarray) -> np.ndarray:
    """The unit axis n with its vertical part removed (x if n is vertical)."""
    h = np.array([n[0], n[1], 0.0], dtype=float)
    norm = float(np.linalg.norm(h))
    return h / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])


def bar_resting(x: SystemState, floor: float = BAR_RESTING) -> bool:
    """The bar (its estimated centre, m) rests on the floor."""
    return bool(x.valid and x.p[2] < floor)


def _unit_clamp(v: float) -> float:
    """max(-1.0, min(1.0, v)) without the builtins' cost, NaN -> 1.0 as theirs."""
    m = v if v < 1.0 else 1.0
    return m if m > -1.0 else -1.0
