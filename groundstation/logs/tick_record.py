"""``/loop/tick`` (groundstation.Tick): what the loop records of a tick beyond its other
channels, written and read here only.

The record holds the tick's latency (s) and deadline miss, whether the estimate was valid,
the supervisor's word (integrate, released, and the commands it sent instead of the law's)
and the set-point the law used: what a replay re-applies (groundstation/logs/replay.py) and
identify reads as hover windows (groundstation/analysis/flight_data.py). Logs of earlier
versions lack some fields (the oldest hold only latency and deadline_miss); each reader
below says what it makes of a missing one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from groundstation.logs.scene import stamp
from groundstation.loop import Decision
from groundstation.signals import RcCommand, Setpoint

__all__ = [
    "SCHEMA",
    "TOPIC",
    "recorded_decision",
    "recorded_setpoint",
    "replayable",
    "tick_latency",
    "tick_message",
    "tick_released",
    "tick_still",
]

TOPIC = "/loop/tick"
SCHEMA = "groundstation.Tick"

_CONTINUE = Decision()
_HOLD = Decision(integrate=False)


def tick_message(
    ns: int,
    latency: float,
    missed: bool,
    valid: bool,
    integrate: bool,
    own_commands: Mapping[str, list[int]] | None,
    setpoint: tuple[Sequence[float], Sequence[float], Sequence[float] | None,
                    Sequence[float] | None],
) -> dict:  # fmt: skip
    """The record of the tick at log time `ns`: `own_commands` (by vehicle) are the
    supervisor's commands that replaced the law's (None: the law's went out); `setpoint`
    is (p, n, v, n_dot) as floats, v and n_dot None where the set-point is still."""
    p, n, v, n_dot = setpoint
    return {
        "latency": latency,
        "deadline_miss": missed,
        "valid": valid,
        "integrate": integrate,
        "released": own_commands is not None,
        **({} if own_commands is None else {"commands": own_commands}),
        "setpoint": {"p": p, "n": n, "v": v, "n_dot": n_dot},
        "timestamp": stamp(ns),
    }


def replayable(msg: Mapping) -> bool:
    """The record carries the set-point the law used (logs of earlier versions may not)."""
    return "setpoint" in msg


def recorded_setpoint(t: float, msg: Mapping) -> Setpoint:
    """The Setpoint of a `replayable` record, at time t (s)."""
    sp = msg["setpoint"]

    def arr(v: list[float] | None) -> np.ndarray | None:
        return None if v is None else np.array(v, dtype=float)

    p, n = np.array(sp["p"], dtype=float), np.array(sp["n"], dtype=float)
    return Setpoint(t, p, n, arr(sp.get("v")), arr(sp.get("n_dot")))


def recorded_decision(
    t: float, msg: Mapping, release: Sequence[int], vehicles: Sequence[str]
) -> Decision:
    """The supervisor's word of a record, at time t (s): whether the integral ran (missing:
    it did) and the commands sent instead of the law's. A released record without its
    commands (written before they were recorded) released the RC: `release` (the channels of
    a released override) for every vehicle of `vehicles`."""
    commands = None
    if msg.get("released"):
        sent = msg.get("commands")
        if isinstance(sent, dict):
            commands = tuple(RcCommand(t, name, tuple(c)) for name, c in sent.items())
        else:
            commands = tuple(RcCommand(t, name, tuple(release)) for name in vehicles)
    integrate = bool(msg.get("integrate", True))
    if commands is None:
        return _CONTINUE if integrate else _HOLD
    return Decision(integrate=integrate, commands=commands)


def tick_latency(msg: Mapping) -> tuple[float, bool]:
    """(latency s, deadline missed) of a record (missing: NaN, not missed)."""
    return float(msg.get("latency", float("nan"))), bool(msg.get("deadline_miss", False))


def tick_released(msg: Mapping) -> bool:
    """The supervisor's commands replaced the law's in this tick (missing: they did not)."""
    return bool(msg.get("released"))


def tick_still(msg: Mapping) -> bool:
    """The law integrated a valid estimate toward a still set-point on its own commands (no
    set-point rate above 1e-9; a record lacking valid or integrate: not still)."""
    sp = msg.get("setpoint") or {}
    v, n_dot = sp.get("v"), sp.get("n_dot")
    moving = v is not None and any(abs(a) > 1e-9 for a in v)
    moving = moving or (n_dot is not None and any(abs(a) > 1e-9 for a in n_dot))
    ok = bool(msg.get("valid")) and bool(msg.get("integrate")) and not msg.get("released")
    return ok and not moving
