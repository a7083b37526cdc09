"""The marks of a plot: vertical lines on every panel at the mission's phases, the
disturbances and the supervisor's transitions, found in a log (`log_marks`) and drawn on a
figure (`draw_marks`, matplotlib given by the caller's figure).

Phases are the ``/events`` named "mission" (`PHASE_EVENT_NAME`); without them the targets
and disturbances of ``/mission`` or of the config's mission file. Events named after a
supervisor state (fly, hold, descend, land, killed) are that state's marks. Time: log time, s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from groundstation.logs.channels import LOG_LEVELS, PHASE_EVENT_NAME

__all__ = ["MARK_COLORS", "Mark", "draw_marks", "format_vector", "log_marks"]

#: Line colour of each mark kind: mission phases, disturbances, supervisor states.
MARK_COLORS = {
    "phase": "0.45",
    "disturbance": "tab:purple",
    "fly": "tab:blue",
    "hold": "tab:orange",
    "descend": "tab:cyan",
    "land": "tab:brown",
    "killed": "tab:red",
    "error": "tab:red",
    "event": "tab:pink",
}
_STYLES = {"phase": ":", "disturbance": "-."}
_LABEL_BOX = {"fc": "white", "ec": "none", "alpha": 0.75, "pad": 0.5}


@dataclass(frozen=True)
class Mark:
    """A vertical line on every panel: t (s, log time), kind (a `MARK_COLORS` key: "phase",
    "disturbance", a supervisor state, "error" or "event") and a short label."""

    t: float
    kind: str
    label: str


def format_vector(v: Sequence[float]) -> str:
    """A vector in a label: (a, b, c), three significant digits."""
    return "(" + ", ".join(f"{a:.3g}" for a in v) + ")"


def _target_label(target: Mapping) -> str:
    parts = []
    if target.get("position") is not None:
        parts.append(f"p*={format_vector(target['position'])}")
    if target.get("euler_zyx") is not None:
        _, pitch, yaw = target["euler_zyx"]
        parts.append(f"θ*={math.degrees(pitch):.0f}° ψ*={math.degrees(yaw):.0f}°")
    elif target.get("direction") is not None:
        x, y, _ = target["direction"]
        parts.append(f"ψ*={math.degrees(math.atan2(y, x)):.0f}°")
    return " ".join(parts) or "target"


def _mission_marks(mission: Mapping, disturbances: bool) -> list[Mark]:
    """Phase marks of a plain mission (`to_plain(Mission)`): every target after the first,
    and, if `disturbances`, every disturbance."""
    marks = []
    for target in list(mission.get("targets") or ())[1:]:
        marks.append(Mark(float(target["t"]), "phase", _target_label(target)))
    for d in mission.get("disturbances") or () if disturbances else ():
        marks.append(
            Mark(
                float(d["t"]),
                "disturbance",
                f"impulse {d['body']} {format_vector(d['impulse'])} N s",
            )
        )
    return marks


def _config_mission(config: Mapping | None) -> dict | None:
    """The config's mission file as a plain mission, or None (absent, moved, invalid)."""
    if not config or not config.get("mission"):
        return None
    from groundstation.config import (
        ConfigError,
        config_from_plain,
        load_mission,
        to_plain,
    )

    try:
        return to_plain(load_mission(config_from_plain(dict(config)).mission_path()))
    except (ConfigError, OSError, KeyError, TypeError, ValueError):
        return None


def log_marks(
    events: Iterable[tuple[float, int, str, str]],
    mission: Mapping | None = None,
    config: Mapping | None = None,
) -> tuple[Mark, ...]:
    """The vertical marks of a log, in time order.

    events: (t s, level, name, message) of ``/events``. Phases are the "mission" events (those
    whose message starts "impulse" are disturbances); a log without any gets them from
    `mission` (its ``/mission``: the targets only, as the disturbances are simulation-only
    and the simulation writes its own events), else from the mission file `config` (its
    ``/config``) names (targets and disturbances: an older simulation log). Events named
    after a supervisor state (fly, hold, descend, land, killed) are marked as that state;
    other events at level error or fatal as "error", the rest as "event".
    """
    marks: list[Mark] = []
    phases = False
    for t, level, name, message in events:
        if name == PHASE_EVENT_NAME:
            kind = "disturbance" if message.startswith("impulse") else "phase"
            marks.append(Mark(t, kind, message))
            phases = True
        elif name in MARK_COLORS and name not in ("phase", "disturbance", "error", "event"):
            marks.append(Mark(t, name, f"{name}: {message}"))
        else:
            kind = "error" if level >= LOG_LEVELS["error"] else "event"
            marks.append(Mark(t, kind, f"{name}: {message}"))
    if not phases:
        if mission is not None:
            marks.extend(_mission_marks(mission, disturbances=False))
        elif (plain := _config_mission(config)) is not None:
            marks.extend(_mission_marks(plain, disturbances=True))
    return tuple(sorted(marks, key=lambda m: m.t))


def draw_marks(
    fig: Any, axes: Sequence[Any], top: Sequence[Any], marks: Sequence[Mark], span: tuple
) -> None:
    """Every mark within `span` (t0, t1 s: the data's; 2 % of it either side, so an event
    just before the first record shows) as a vertical line on `axes`, labelled on the `top`
    panels (a label closer than 2 % of the span to the previous one is left out, so close
    events stay legible), and one figure legend entry per mark kind drawn."""
    from matplotlib.lines import Line2D

    t0, t1 = span
    slack = 0.02 * max(t1 - t0, 1e-3)
    marks = [mk for mk in marks if t0 - slack <= mk.t <= t1 + slack]
    for ax in axes:
        for mk in marks:
            ax.axvline(mk.t, color=MARK_COLORS[mk.kind], ls=_STYLES.get(mk.kind, "--"),
                       lw=0.9, alpha=0.8, zorder=0)  # fmt: skip
    labelled, last = [], -math.inf
    for mk in marks:
        if mk.t - last >= 0.02 * (t1 - t0):
            labelled.append(mk)
            last = mk.t
    for ax in top:
        lo, hi = ax.get_xlim()
        for mk in labelled:
            # left of its line, or right of it where the line is at the left edge
            ha = "left" if mk.t < lo + 0.05 * (hi - lo) else "right"
            ax.annotate(mk.label[:40], (mk.t, 0.98), xycoords=("data", "axes fraction"),
                        rotation=90, va="top", ha=ha, fontsize=7,
                        color=MARK_COLORS[mk.kind], bbox=_LABEL_BOX)  # fmt: skip
    kinds = dict.fromkeys(mk.kind for mk in marks)
    names = {"phase": "mission phase", "disturbance": "disturbance", "error": "error event",
             "event": "other event"}  # fmt: skip
    if kinds:
        handles = [
            Line2D([], [], color=MARK_COLORS[k], ls=_STYLES.get(k, "--"),
                   label=names.get(k, f"supervisor: {k}"))
            for k in kinds
        ]  # fmt: skip
        fig.legend(handles=handles, loc="outside lower center", ncols=len(handles),
                   fontsize=8, frameon=False)  # fmt: skip
