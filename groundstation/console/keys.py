"""The operator's keys: the key map, terminal input parsing, the key help, and commands."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Protocol

import numpy as np

from groundstation.flight.failsafe import Event, FailsafeMachine
from groundstation.signals import Setpoint
from mocap.geometry import rotate_z

COMMAND_NAMES = ("step", "yaw", "hold", "resume", "land", "abort", "kill", "quit")


@dataclass(frozen=True)
class OperatorCommand:
    """One operator command.

    name: one of `COMMAND_NAMES`.  value: ``step``: (dx, dy, dz) m, world frame;
    ``yaw``: (dpsi,) rad about world z (positive counter-clockwise seen from above).
    """

    name: str
    value: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.name not in COMMAND_NAMES:
            raise ValueError(f"unknown operator command {self.name!r}")

    def describe(self) -> str:
        """Short text for the panel, e.g. ``x+0.10`` or ``yaw-15`` (deg) or ``KILL``."""
        if self.name == "step":
            parts = [f"{a}{d:+.2f}" for a, d in zip("xyz", self.value, strict=True) if d]
            return " ".join(parts) or "step 0"
        if self.name == "yaw":
            return f"yaw{math.degrees(self.value[0]):+.0f}"
        return "KILL" if self.name == "kill" else self.name


def make_keymap(
    step_xy: float = 0.1, step_z: float = 0.05, step_yaw: float = math.radians(15.0)
) -> Mapping[str, OperatorCommand]:
    """The key -> command table (read-only), with step sizes in m and rad.

    w / Up, s / Down: x +-step_xy.  a / Left, d / Right: y +-step_xy (y is to the left of x,
    z up).  r / f: z +-step_z.  q / e: yaw +-step_yaw.  h: hold.  m: resume the mission.
    l: land (controlled descent).  A (shift-a): abort, both LAND now.  K (shift-k): kill,
    disarm both.  x: quit (the fly runner lands first).  Lower-case k and space are left
    unbound so that the kill needs the shift key: one press, but not a slip.
    """

    def step(dx: float, dy: float, dz: float) -> OperatorCommand:
        return OperatorCommand("step", (dx, dy, dz))

    table = {
        "w": step(step_xy, 0.0, 0.0),
        "up": step(step_xy, 0.0, 0.0),
        "s": step(-step_xy, 0.0, 0.0),
        "down": step(-step_xy, 0.0, 0.0),
        "a": step(0.0, step_xy, 0.0),
        "left": step(0.0, step_xy, 0.0),
        "d": step(0.0, -step_xy, 0.0),
        "right": step(0.0, -step_xy, 0.0),
        "r": step(0.0, 0.0, step_z),
        "f": step(0.0, 0.0, -step_z),
        "q": OperatorCommand("yaw", (step_yaw,)),
        "e": OperatorCommand("yaw", (-step_yaw,)),
        "h": OperatorCommand("hold"),
        "m": OperatorCommand("resume"),
        "l": OperatorCommand("land"),
        "A": OperatorCommand("abort"),
        "K": OperatorCommand("kill"),
        "x": OperatorCommand("quit"),
    }
    return MappingProxyType(table)


KEYMAP: Mapping[str, OperatorCommand] = make_keymap()

_ARROWS = {"A": "up", "B": "down", "C": "right", "D": "left"}


def parse_keys(buf: str, final: bool = False) -> tuple[tuple[str, ...], str]:
    """Split terminal input into key names; return (keys, unparsed rest).

    Printable characters are their own name; ``ESC [ A..D`` and ``ESC O A..D`` (normal and
    application cursor mode) are ``up``, ``down``, ``right``, ``left``; other escape
    sequences (``ESC [ 5 ~``, ...) become ``esc:<sequence>`` and ESC followed by a character
    ``alt-<c>`` -- neither is bound, so Alt-w never steps.  An escape sequence cut off at the
    end of `buf` is returned as the rest, to be completed by the next read, unless `final`
    (no more input came): then a lone ESC is the key ``esc``.
    """
    keys: list[str] = []
    i, n = 0, len(buf)
    while i < n:
        c = buf[i]
        if c != "\x1b":
            keys.append(c)
            i += 1
            continue
        if i + 1 >= n:
            if final:
                keys.append("esc")
                i += 1
                continue
            break
        c1 = buf[i + 1]
        if c1 not in "[O":
            keys.append("esc" if c1 == "\x1b" else f"alt-{c1}")
            i += 1 if c1 == "\x1b" else 2
            continue
        # CSI / SS3: parameters 0x30-0x3f, intermediates 0x20-0x2f, final byte 0x40-0x7e
        j = i + 2
        while j < n and 0x20 <= ord(buf[j]) <= 0x3F:
            j += 1
        if j >= n:
            if final:
                keys.append("esc:" + buf[i + 1 :])
                i = n
                continue
            break
        seq = buf[i + 1 : j + 1]
        keys.append(_ARROWS[seq[-1]] if len(seq) == 2 and seq[-1] in _ARROWS else "esc:" + seq)
        i = j + 1
    return tuple(keys), buf[i:]


KEY_LABELS = {"up": "Up", "down": "Down", "left": "Left", "right": "Right", " ": "Space"}


def help_lines(keymap: Mapping[str, OperatorCommand], width: int = 72) -> list[str]:
    """The on-screen key help generated from `keymap` (so configured steps show), wrapped."""
    groups: dict[OperatorCommand, list[str]] = {}
    for key, cmd in keymap.items():
        groups.setdefault(cmd, []).append(KEY_LABELS.get(key, key))
    tokens = [f"{'/'.join(keys)} {cmd.describe()}" for cmd, keys in groups.items()]
    lines: list[str] = []
    line = ""
    for tok in tokens:
        if line and len(line) + 2 + len(tok) > width:
            lines.append(line)
            line = tok
        else:
            line = f"{line}  {tok}" if line else tok
    if line:
        lines.append(line)
    return lines


class OperatorSetpoints(Protocol):
    """What an operator's step, yaw and resume move: the flight's `FlightSetpoints`, or a
    `HeldSetpoint` where there is no mission (the demo, unit tests)."""

    def step(self, t: float, delta: Sequence[float]) -> None: ...

    def yaw(self, t: float, dpsi: float) -> None: ...

    def resume(self, t: float) -> None: ...


class HeldSetpoint:
    """A set-point without a mission that the operator's commands move at once: `value`."""

    def __init__(self, value: Setpoint) -> None:
        self.value = value

    def __call__(self, t: float) -> Setpoint:
        return self.value

    def step(self, t: float, delta: Sequence[float]) -> None:
        sp = self.value
        self.value = replace(sp, t=t, p=np.asarray(sp.p, float) + np.asarray(delta))

    def yaw(self, t: float, dpsi: float) -> None:
        self.value = replace(self.value, t=t, n=np.array(rotate_z(self.value.n, dpsi), dtype=float))

    def resume(self, t: float) -> None:
        """Nothing to return to."""


def apply_command(
    cmd: OperatorCommand,
    t: float,
    sp: Setpoint,
    machine: FailsafeMachine,
    setpoints: OperatorSetpoints,
) -> tuple[Event, ...]:
    """Apply one operator command (flight, demo and tests alike); the events it caused.

    ``step`` / ``yaw`` move p* / rotate n* about world z (`setpoints`), only in the failsafe
    machine's ``fly`` state (in hold the set-point is frozen; otherwise the vehicles are
    landing): elsewhere they are refused with an info event.  ``hold`` / ``resume`` /
    ``land`` / ``abort`` / ``kill`` go to the machine (`FailsafeMachine.hold`, `.resume`,
    `.command`), which acts on its next `step` (kill: disarm in that same tick); an accepted
    resume also returns `setpoints` to the mission.  ``quit`` is a controlled landing (the
    runner exits once landed).  `sp` is the tick's set-point (where a descent starts).
    """
    if cmd.name in ("step", "yaw"):
        if machine.state != "fly":
            why = f"operator: {cmd.describe()} refused ({machine.state})"
            return (Event(t, "info", machine.state, why),)
        if cmd.name == "step":
            setpoints.step(t, cmd.value)
        else:
            setpoints.yaw(t, cmd.value[0])
        return ()
    if cmd.name in ("hold", "resume"):
        ev = machine.hold(t) if cmd.name == "hold" else machine.resume(t)
        if ev is None:
            return ()
        if cmd.name == "resume":
            setpoints.resume(t)
        return (ev,)
    if cmd.name in ("land", "abort", "kill"):
        return tuple(machine.command(t, cmd.name, sp))
    if cmd.name == "quit":
        return tuple(machine.command(t, "land", sp))
    return ()
