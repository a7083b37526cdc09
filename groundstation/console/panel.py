"""The console's status panel: what it shows (`ConsoleStatus`) and how it is drawn."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from groundstation.console.keys import KEYMAP, OperatorCommand, help_lines
from groundstation.flight.failsafe import Event

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class ConsoleStatus:
    """What the panel shows; the fly loop publishes one per tick (fields NaN until known).

    t: s, loop clock.  state: the supervisor's state (`supervisor.STATES`).  mission_phase:
    free text.  mocap_rate: Hz.  mocap_age: s, age of the newest frame.  body_ages: s since
    each body was last seen valid.  links: per vehicle name, ``heartbeat_age`` (s),
    ``loss_ratio`` (0..1), ``armed`` (bool), ``mode`` (str), ``battery_voltage`` (V or None).
    bar_position, setpoint_position: m, world frame z up.  bar_yaw, setpoint_yaw: rad about
    world z from world x.  bar_pitch: rad, asin(n_z).  position_error: m, |p - p*|.
    cable_angles: rad from vertical, (uav1, uav2).  integral: the integral states xi_i of
    P&D (42)-(43).  latency_p50, latency_p99: s, frame receipt to both overrides sent.
    deadline_misses: ticks over the deadline so far.  events: the last few supervisor
    events (`format_event`), newest last.
    """

    t: float
    state: str
    mission_phase: str = ""
    mocap_rate: float = math.nan
    mocap_age: float = math.nan
    body_ages: Mapping[str, float] = field(default_factory=dict)
    links: Mapping[str, Mapping[str, float | str | bool | None]] = field(default_factory=dict)
    bar_position: tuple[float, ...] = _NAN3
    bar_yaw: float = math.nan
    bar_pitch: float = math.nan
    setpoint_position: tuple[float, ...] = _NAN3
    setpoint_yaw: float = math.nan
    position_error: float = math.nan
    cable_angles: tuple[float, ...] = (math.nan, math.nan)
    integral: tuple[float, ...] = (math.nan, math.nan)
    latency_p50: float = math.nan
    latency_p99: float = math.nan
    deadline_misses: int = 0
    events: tuple[str, ...] = ()


def format_event(event: Event) -> str:
    """One supervisor `Event` as a panel / printed line: time, state (upper case), reason."""
    return f"{event.t:8.2f} {event.state.upper():<7} {event.reason}"


class VehicleEvents:
    """The vehicles' own news as panel events: each flight-mode change (from the HEARTBEAT,
    e.g. ``uav1 mode STABILIZE -> LAND``) and each STATUSTEXT (the vehicle's failsafe or
    refusal reason, e.g. ``Radio Failsafe - Landing``), once each, in `events`."""

    def __init__(self, keep: int = 16) -> None:
        self._modes: dict[str, str] = {}
        self._texts_seen: dict[str, int] = {}
        self._keep = keep
        self.events: list[Event] = []

    def update(self, t: float, vehicle: str, mode: str, texts: tuple[int, Sequence[str]]) -> None:
        """`mode`: the link's current mode name; `texts`: (STATUSTEXTs received so far, the
        newest of them), as `MavlinkVehicleLink.status_texts` returns."""
        old = self._modes.get(vehicle)
        if mode != old and mode != "UNKNOWN":
            if old is not None:
                self.events.append(Event(t, "info", vehicle, f"mode {old} -> {mode}"))
            self._modes[vehicle] = mode
        count, recent = texts
        new = min(count - self._texts_seen.get(vehicle, 0), len(recent))
        if new > 0:
            self.events += [Event(t, "warning", vehicle, text) for text in recent[-new:]]
        self._texts_seen[vehicle] = count
        del self.events[: -self._keep]


def _num(x: float | None, fmt: str, scale: float = 1.0) -> str:
    """`x * scale` formatted, or ``--`` (padded to the same width) when unknown."""
    width = len(format(0.0, fmt))
    if x is None or not math.isfinite(float(x)):
        return "--".rjust(width)
    return format(float(x) * scale, fmt)


def _xyz(p: Sequence[float]) -> str:
    return "  ".join(f"{a} {_num(v, '+.3f')}" for a, v in zip("xyz", p, strict=True))


_STATE_COLOURS = {
    "fly": "32",
    "hold": "33",
    "descend": "33",
    "follow": "1;31",
    "land": "1;31",
    "killed": "1;41",
}
EVENT_LINES = 5


def render_panel(
    status: ConsoleStatus,
    keymap: Mapping[str, OperatorCommand] = KEYMAP,
    note: str = "",
    colour: bool = False,
) -> str:
    """The panel text for `status` (pure; lines joined by newlines, no trailing newline).

    `note` is the console's feedback on the last key; `colour` adds ANSI colour to the
    state only (green fly, yellow hold/descend, red land/killed).
    """
    s = status
    state = s.state.upper()
    if colour:
        state = f"\x1b[{_STATE_COLOURS.get(s.state, '0')}m{state}\x1b[0m"
    ages = "  ".join(f"{name} {_num(a, '.0f', 1e3)}" for name, a in s.body_ages.items())
    ages = f"   {ages} ms" if ages else ""
    lines = [
        f"groundstation console   t {_num(s.t, '8.2f')} s   state {state}   {s.mission_phase}",
        f"mocap    {_num(s.mocap_rate, '6.1f')} Hz  newest {_num(s.mocap_age, '3.0f', 1e3)} ms"
        + ages,
    ]
    for name, link in s.links.items():
        armed = link.get("armed")
        armed_s = "--" if armed is None else ("ARMED" if armed else "disarmed")
        lines.append(
            f"{name:<8} hb {_num(link.get('heartbeat_age'), '4.1f')} s"  # type: ignore[arg-type]
            f"  loss {_num(link.get('loss_ratio'), '5.1f', 100.0)} %"  # type: ignore[arg-type]
            f"  {armed_s:<8}  {link.get('mode') or '--':<10}"
            f"  {_num(link.get('battery_voltage'), '5.2f')} V"  # type: ignore[arg-type]
        )
    lines += [
        f"bar      {_xyz(s.bar_position)} m   yaw {_num(s.bar_yaw, '+6.1f', 180 / math.pi)} deg"
        f"  pitch {_num(s.bar_pitch, '+5.1f', 180 / math.pi)} deg",
        f"set-pt   {_xyz(s.setpoint_position)} m"
        f"   yaw {_num(s.setpoint_yaw, '+6.1f', 180 / math.pi)} deg",
        f"error    {_num(s.position_error, '.3f')} m   cables "
        f"{_num(s.cable_angles[0], '4.1f', 180 / math.pi)} / "
        f"{_num(s.cable_angles[1], '4.1f', 180 / math.pi)} deg   integral "
        f"{_num(s.integral[0], '+.3f')} / {_num(s.integral[1], '+.3f')}",
        f"tick     p50 {_num(s.latency_p50, '.2f', 1e3)} ms  p99 {_num(s.latency_p99, '.2f', 1e3)}"
        f" ms  deadline misses {s.deadline_misses}",
    ]
    events = list(s.events[-EVENT_LINES:])
    events += [""] * (EVENT_LINES - len(events))
    lines += [f"{'events' if i == 0 else '':<8} {e}".rstrip() for i, e in enumerate(events)]
    keys = help_lines(keymap, width=70)
    lines += [f"{'keys' if i == 0 else '':<8} {h}" for i, h in enumerate(keys)]
    lines.append(f">        {note}".rstrip())
    return "\n".join(line.rstrip() for line in lines)
