"""A vehicle's parameters over MAVLink (PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET,
each answered by PARAM_VALUE) and in a Mission Planner / MAVProxy ``.param`` file; what
`groundstation params` and the pre-flight check read and write (groundstation/flight/params.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from groundstation.flight.links import MavlinkVehicleLink

__all__ = [
    "RENAMED",
    "format_param_file",
    "read_all_params",
    "read_param_file",
    "read_params",
    "set_params",
]

RENAMED = {"ANGLE_MAX": "ATC_ANGLE_MAX", "SYSID_MYGCS": "MAV_GCS_SYSID"}
"""Old name -> master's name; master's ATC_ANGLE_MAX is in degrees (ANGLE_MAX centidegrees)."""


# --- reading over MAVLink -------------------------------------------------------------------


def read_params(
    links: Sequence[MavlinkVehicleLink],
    names: Sequence[Sequence[str]],
    timeout: float = 5.0,
    clock: Callable[[], float] = time.monotonic,
    resend: float = 1.0,
    batch: int = 10,
) -> list[dict[str, float]]:
    """PARAM_REQUEST_READ of `names[i]` on `links[i]`, all links at once, `batch` requests at
    a time (ArduPilot queues only a few, GCS_Param.cpp), the next batch when the last has
    answered, the missing ones re-asked every `resend` s, until
    each name (or master's name for it, RENAMED) has arrived or `timeout` s pass. Returns
    what arrived per link; a name the firmware does not have is simply absent."""
    wanted = [list(dict.fromkeys(n)) for n in names]

    def missing(i: int) -> list[str]:
        got = links[i].params()
        return [n for n in wanted[i] if n not in got and RENAMED.get(n) not in got]

    end = clock() + timeout
    next_ask = [-math.inf] * len(links)
    asked: list[set[str]] = [set() for _ in links]
    while True:
        now = clock()
        todo = [missing(i) for i in range(len(links))]
        if not any(todo) or now >= end:
            break
        for i, link in enumerate(links):
            # the next batch once the last one has answered, or the same again after `resend`
            if todo[i] and (now >= next_ask[i] or not asked[i].intersection(todo[i])):
                next_ask[i] = now + resend
                asked[i] = set(todo[i][:batch])
                for n in todo[i][:batch]:
                    link.request_param(n)
                    if n in RENAMED:
                        link.request_param(RENAMED[n])
            link.poll()
            link.send_heartbeat_if_due()
        time.sleep(0.01)
    return [
        {n: x for n, x in link.params().items() if n in w or n in RENAMED.values()}
        for link, w in zip(links, wanted, strict=True)
    ]


def read_all_params(
    links: Sequence[MavlinkVehicleLink],
    timeout: float = 30.0,
    clock: Callable[[], float] = time.monotonic,
) -> list[dict[str, float]]:
    """PARAM_REQUEST_LIST on every link, then PARAM_REQUEST_READ by index for the gaps, until
    each link has param_count values or `timeout` s pass. Returns every value per link."""
    for link in links:
        link.request_param_list()
    end = clock() + timeout
    quiet_since = [clock()] * len(links)
    counts = [0] * len(links)
    while clock() < end:
        done = True
        for i, link in enumerate(links):
            link.poll()
            link.send_heartbeat_if_due()
            got, total = link.param_progress()
            if got != counts[i]:
                counts[i], quiet_since[i] = got, clock()
            if total is None or got < total:
                done = False
                if clock() - quiet_since[i] > 1.0:  # the stream stalled: ask for the gaps
                    quiet_since[i] = clock()
                    gaps = link.missing_param_indices()
                    if not gaps and total is None:
                        link.request_param_list()
                    for idx in gaps[:10]:
                        link.request_param_index(idx)
        if done:
            break
        time.sleep(0.01)
    return [link.params() for link in links]


def set_params(
    links: Sequence[MavlinkVehicleLink],
    wanted: Sequence[Mapping[str, float]],
    timeout: float = 5.0,
    clock: Callable[[], float] = time.monotonic,
    resend: float = 1.0,
    batch: int = 10,
) -> list[dict[str, float]]:
    """PARAM_SET of `wanted[i]` on `links[i]`, all links at once, `batch` names at a time,
    each re-sent every `resend` s until the vehicle's PARAM_VALUE for it arrives or `timeout`
    s pass. Returns what each vehicle answered it stored (the firmware rounds integer
    parameters and clamps some ranges); a name with no answer is absent."""
    todo = [dict(w) for w in wanted]
    answered: list[dict[str, float]] = [{} for _ in links]
    sent: list[dict[str, float]] = [{} for _ in links]
    end = clock() + timeout
    while any(todo) and clock() < end:
        now = clock()
        for i, link in enumerate(links):
            link.poll()
            link.send_heartbeat_if_due()
            got = link.params()
            for name in [n for n in todo[i] if n in sent[i] and n in got]:
                answered[i][name] = got[name]
                del todo[i][name]
            due = [n for n in todo[i] if now >= sent[i].get(n, -math.inf) + resend]
            waiting = sum(1 for n in todo[i] if now < sent[i].get(n, -math.inf) + resend)
            for name in due[: max(batch - waiting, 0)]:
                link.set_param(name, todo[i][name])
                sent[i][name] = now
        time.sleep(0.01)
    return answered


# --- the .param file ------------------------------------------------------------------------


def format_param_file(values: Mapping[str, float], header: str = "") -> str:
    """Parameters as a ``.param`` file: ``NAME,VALUE`` per line, sorted by name, ``#``
    comments first. Mission Planner writes this form; MAVProxy's ``param load`` reads it too
    (pymavlink mavparm.py ``MAVParmDict.load``: '#' starts a comment, ',' is a separator)."""
    lines = [f"# {h}" for h in header.splitlines() if h]
    for name in sorted(values):
        x = float(values[name])
        text = f"{int(x)}" if x.is_integer() else f"{x:.6g}"
        lines.append(f"{name},{text}")
    return "\n".join(lines) + "\n"


def read_param_file(path: Path) -> dict[str, float]:
    """A ``.param`` file (``NAME,VALUE`` or ``NAME VALUE`` lines, ``#`` comments) as a dict;
    a malformed line raises ValueError naming the file and the line number."""
    out: dict[str, float] = {}
    for i, raw in enumerate(Path(path).read_text().splitlines(), start=1):
        line = raw.split("#")[0].strip().replace(",", " ")
        if not line:
            continue
        parts = line.split()
        try:
            if len(parts) != 2:
                raise ValueError
            out[parts[0]] = float(
                int(parts[1], 16) if parts[1].lower().startswith("0x") else parts[1]
            )
        except ValueError:
            raise ValueError(f"{path}:{i}: expected NAME,VALUE, got {raw.strip()!r}") from None
    return out
