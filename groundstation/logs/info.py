"""`groundstation info LOG`: what a log holds, in a few lines of text.

Duration, every channel with its message count and rate, a config summary, the supervisor
events and mission phases (``/events``), tick latency statistics (``/loop/tick``), and the
last counters of the flight's mocap path (``/mocap/health``) and links (``/link/*``): what
was received, accepted and dropped, and why.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.logs.channels import LOG_LEVELS
from groundstation.logs.read import LogError, is_complete
from groundstation.logs.tick_record import TOPIC as TICK_TOPIC
from groundstation.logs.tick_record import tick_latency
from mocap.mcap_source import iter_raw

__all__ = ["log_info"]

_LEVEL_NAMES = {v: k.upper() for k, v in LOG_LEVELS.items()}
_DECODED = ("/config", "/events", TICK_TOPIC, "/mocap/health")
_LINK_COUNTERS = (
    "packets_received",
    "packets_lost",
    "signature_rejects",
    "bad_data",
    "io_errors",
    "foreign_datagrams",
    "other_sysid",
)
_FORWARD_COUNTERS = ("sent", "received", "passed", "malformed", "foreign", "io_errors")


def _get(tree: Mapping, dotted: str) -> Any:
    node: Any = tree
    for key in dotted.split("."):
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):
            node = node[int(key)]
        elif isinstance(node, Mapping) and key in node:
            node = node[key]
        else:
            return None
    return node


_SUMMARY = (
    ("controller", "controller.type"),
    ("kp", "controller.gains.kp"),
    ("kd", "controller.gains.kd"),
    ("ki_z", "controller.gains.ki_z"),
    ("law bar mass (kg)", "controller.bar_mass"),
    ("true bar mass (kg)", "sim.bar_mass"),
    ("sim seed", "sim.seed"),
    ("mocap", "mocap.source"),
    ("mocap rate (Hz)", "mocap.rate"),
    ("mission", "mission"),
)


def log_info(path: Path | str) -> str:
    """A text report of the log at `path` (finished, or recovered from a killed writer)."""
    if not Path(path).is_file():
        raise LogError(f"log not found: {path}")
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    config: dict | None = None
    events: list[tuple[int, dict]] = []
    latency: list[float] = []
    misses = 0
    health: dict | None = None
    links: dict[str, dict] = {}
    for m in iter_raw(path):
        topic = m.topic
        counts[topic] = counts.get(topic, 0) + 1
        first.setdefault(topic, m.log_time)
        last[topic] = m.log_time
        if topic.startswith("/link/"):
            links[topic[len("/link/") :]] = json.loads(m.data)
        elif topic in _DECODED:
            msg = json.loads(m.data)
            if topic == "/config" and config is None:
                config = msg
            elif topic == "/events":
                events.append((m.log_time, msg))
            elif topic == "/mocap/health":
                health = msg
            elif topic == TICK_TOPIC:
                seconds, missed = tick_latency(msg)
                latency.append(seconds)
                misses += missed
    lines = [
        f"log: {path} ({'complete' if is_complete(path) else 'recovered: writer did not finish'})"
    ]
    if not counts:
        return "\n".join([*lines, "no messages"])
    t0, t1 = min(first.values()), max(last.values())
    duration = (t1 - t0) * 1e-9
    lines.append(f"duration: {duration:.2f} s (log time {t0 * 1e-9:.3f} .. {t1 * 1e-9:.3f} s)")
    lines.append(f"channels: {len(counts)}, messages: {sum(counts.values())}")
    width = max(len(t) for t in counts)
    for topic in sorted(counts):
        n = counts[topic]
        span = (last[topic] - first[topic]) * 1e-9
        rate = (
            f"{(n - 1) / span:8.1f} Hz" if n > 1 and span > 0 else "       once" if n == 1 else ""
        )
        lines.append(f"  {topic:<{width}} {n:>8d} {rate}")
    if config is not None:
        lines.append("config:")
        for label, key in _SUMMARY:
            value = _get(config, key)
            if value is not None:
                lines.append(f"  {label}: {value}")
    else:
        lines.append("config: none recorded")
    lines.append(f"events: {len(events)}")
    for log_ns, ev in events:
        level = _LEVEL_NAMES.get(int(ev.get("level", -1)), "?")
        lines.append(
            f"  {log_ns * 1e-9:9.3f} s {level:<7} {ev.get('name', '')}: {ev.get('message', '')}"
        )
    if latency:
        lat = np.asarray(latency) * 1e3
        p50, p99 = np.percentile(lat, [50, 99])
        lines.append(
            f"tick latency: {len(lat)} ticks, mean {lat.mean():.3f} ms, median {p50:.3f} ms, "
            f"p99 {p99:.3f} ms, max {lat.max():.3f} ms; deadline misses {misses} "
            f"({100.0 * misses / len(lat):.2f} %)"
        )
    else:
        lines.append("tick latency: no /loop/tick channel")
    lines.extend(_counter_lines(health, links))
    return "\n".join(lines)


def _counter_lines(health: Mapping | None, links: Mapping[str, Mapping]) -> list[str]:
    """The last /mocap/health and /link/* counters (logs of earlier versions may have none)."""
    out = []
    if health is not None:
        src = health.get("source", {})
        # the UDP source counts its drops by reason, the Qualisys source as one number
        dropped = src.get("dropped", {})
        gate = {k: v for k, v in health.get("gate", {}).items() if v}
        scalars = ", ".join(f"{k} {v}" for k, v in src.items() if not isinstance(v, Mapping))
        out.append(
            f"mocap: {health.get('frames', 0)} frames ticked, {health.get('timer_ticks', 0)} "
            f"timer ticks, {health.get('bad_frames', 0)} bad frames, "
            f"{health.get('rate_limited', 0)} over the rate"
        )
        if scalars:
            out.append(f"  source: {scalars}")
        if isinstance(dropped, Mapping):
            out.append(f"  source dropped: {_pairs({k: v for k, v in dropped.items() if v})}")
        out.append(f"  plausibility: {_pairs(gate)}")
    for name in sorted(links):
        rec = links[name]
        counts = [f"{k} {rec[k]}" for k in _LINK_COUNTERS if k in rec]
        if counts:
            out.append(f"link {name}: {', '.join(counts)}")
        fwd = rec.get("forward")
        if isinstance(fwd, Mapping):
            out.append(_forward_line(name, fwd))
    return out


def _forward_line(name: str, fwd: Mapping[str, Any]) -> str:
    """The forwards' counters of one vehicle (the ``/link/<name>`` record's ``forward``)."""
    counts = ", ".join(f"{k} {fwd[k]}" for k in _FORWARD_COUNTERS if k in fwd)
    refused = fwd.get("refused", {})
    return (
        f"  forward {name} to {', '.join(fwd.get('endpoints', []))}: {counts}; "
        f"refused: {_pairs(refused) if isinstance(refused, Mapping) else refused}"
    )


def _pairs(d: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items()) if d else "none"
