"""`groundstation replay`: a log's mocap frames, with their recorded timing, through the same
`Loop` as in flight, open loop (docs/replay.md).

The source is `McapPoseSource(log, pace="fast")`, which also reads the recorded ticks and
commands in its pass; the sink is nowhere. The new log holds every message of the original
(copied chunk by chunk, or message by message: groundstation/logs/copy.py) plus the
recomputed commands on ``/replay/rc/<vehicle>``, the recomputed control state on
``/replay/control/state`` and the config they were computed with on ``/replay/config``. The
recomputed commands are compared with the recorded ``/rc/<vehicle>`` tick by tick: with the
flight's config they are equal, channel for channel.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import orjson

from groundstation.config import (
    Config,
    Mission,
    config_from_plain,
    load_config,
    load_mission,
    to_plain,
)
from groundstation.logs.copy import log_channels
from groundstation.logs.encode import ns
from groundstation.logs.read import LogError
from groundstation.logs.recorder import Recorder, RecordingStopped
from groundstation.logs.tick_record import TOPIC as TICK_TOPIC
from groundstation.logs.tick_record import recorded_decision, recorded_setpoint, replayable
from groundstation.loop import Decision, Tick
from groundstation.pipeline import build_pipeline, recorder_for
from groundstation.signals import RC_CHANNEL_COUNT, RcCommand, Setpoint, SystemState
from mocap.frames import PoseFrame
from mocap.mcap_source import McapPoseSource, RawMessage, iter_raw
from sitl.config import apply_overrides, from_mapping

__all__ = [
    "REPLAY_CONTROL_TOPIC",
    "REPLAY_RC_PREFIX",
    "ChannelDifference",
    "ReplayResult",
    "VehicleComparison",
    "cmd_replay",
    "format_replay",
    "replay_log",
]

#: Where the recomputed commands go (same message type as ``/rc/<vehicle>``).
REPLAY_RC_PREFIX = "/replay/rc"
#: Where the recomputed control state goes (same message type as ``/control/state``).
REPLAY_CONTROL_TOPIC = "/replay/control/state"
_RC_PREFIX = "/rc/"


@dataclass(frozen=True)
class ChannelDifference:
    """One RC channel of one vehicle: recomputed minus recorded over the matched ticks.

    channel: 1..18.  name: the stick it carries (roll, pitch, throttle, yaw) or ``chN``.
    max_abs: us, max |replayed - recorded|.  ticks: ticks where they differ.
    first_time: s (loop clock) of the first such tick, or None.
    """

    channel: int
    name: str
    max_abs: int
    ticks: int
    first_time: float | None


@dataclass(frozen=True)
class VehicleComparison:
    """Recomputed vs recorded commands of one vehicle, matched by tick time.

    recorded, replayed: commands on ``/rc/<v>`` and ``/replay/rc/<v>``.  matched: ticks having
    both.  differing_ticks: matched ticks with any channel different, plus the unmatched ones.
    first_difference: s of the first of those, or None.
    """

    vehicle: str
    recorded: int
    replayed: int
    matched: int
    differing_ticks: int
    first_difference: float | None
    channels: tuple[ChannelDifference, ...]

    @property
    def max_difference(self) -> int:
        return max((c.max_abs for c in self.channels), default=0)

    def channel(self, name: str) -> ChannelDifference:
        """The channel carrying `name` (roll, pitch, throttle, yaw, or chN)."""
        return next(c for c in self.channels if c.name == name)


@dataclass(frozen=True)
class ReplayResult:
    """What a replay did. ticks: frames replayed.  duration: s of log time they span.
    wall_time: s the replay took.  vehicles: per-vehicle comparison, uav1 first."""

    log: Path
    out: Path
    ticks: int
    duration: float
    wall_time: float
    vehicles: tuple[VehicleComparison, ...]
    recording_stopped: RecordingStopped | None = None  # a write error stopped the new log

    @property
    def identical(self) -> bool:
        """Every recorded command recomputed, and equal on every channel."""
        return all(
            v.differing_ticks == 0 and v.recorded == v.replayed == v.matched > 0
            for v in self.vehicles
        )

    @property
    def speed(self) -> float:
        """Replay speed as a multiple of real time."""
        return self.duration / self.wall_time if self.wall_time > 0 else math.inf


# --- reading the log ----------------------------------------------------------------------


def _header(log: Path) -> tuple[dict | None, dict | None]:
    """The log's /config and /mission messages (written before the first mocap frame), without
    the ``timestamp`` a `Recorder.write_json` adds."""
    found: dict[str, dict] = {}
    for m in iter_raw(log):
        if m.topic in ("/config", "/mission") and m.topic not in found:
            found[m.topic] = json.loads(m.data)
            found[m.topic].pop("timestamp", None)
        elif m.topic.startswith("/mocap/") or len(found) == 2:
            break
    return found.get("/config"), found.get("/mission")


class _Recorded:
    """What the flight recorded, gathered message by message (`add`): the ``/loop/tick``
    records that carry the set-point, by log time (ns), and per vehicle the 18 channels
    recorded on ``/rc/<vehicle>``, by log time."""

    def __init__(self, vehicles: Sequence[str]) -> None:
        self.topics = (TICK_TOPIC, *(f"{_RC_PREFIX}{v}" for v in vehicles))
        self.ticks: dict[int, dict] = {}
        self.commands: dict[str, dict[int, tuple[int, ...]]] = {}
        self._rc = {t: self.commands.setdefault(t[len(_RC_PREFIX) :], {}) for t in self.topics[1:]}

    def add(self, m: RawMessage) -> None:
        rec = orjson.loads(m.data)
        if m.topic == TICK_TOPIC:
            if replayable(rec):
                self.ticks[m.log_time] = rec
        else:
            self._rc[m.topic][m.log_time] = tuple(rec["channels"])


def _recorded(
    log: Path, vehicles: Sequence[str]
) -> tuple[dict[int, dict], dict[str, dict[int, tuple[int, ...]]]]:
    """In one pass over the log: `_Recorded`'s ticks and commands."""
    got = _Recorded(vehicles)
    for m in iter_raw(log, got.topics):
        got.add(m)
    return got.ticks, got.commands


class _ReplayTap:
    """The loop's recorder in replay (its `write_tick`): at each frame, the original's
    messages up to its time are copied (mocap, truth, recorded commands, control state,
    scene, tick latency); the recomputed commands and control state go to
    ``/replay/rc/<vehicle>`` and ``/replay/control/state``; the loop's other records are
    dropped (the mocap and scene would be the original's again, the tick latency is the
    replay's, not the flight's)."""

    def __init__(self, rec: Recorder, control: bool = True) -> None:
        self._rec = rec
        self._copy_until = rec.copy_until
        self._control = control
        self.replayed: dict[str, dict[int, tuple[int, ...]]] = {}
        self.first: float | None = None  # s, the first and the last frame's time
        self.last: float | None = None

    def write_tick(self, tick: Tick, *, rc_prefix: str = "/rc", **_: Any) -> None:
        """`TickRecorder.write_tick`: the tick's latency, the supervisor's word, the truth
        and the scene are the original's, copied."""
        t = tick.t
        if self.first is None:
            self.first = t
        self.last = t
        self._copy_until(ns(t))
        for cmd in tick.commands:
            ch = cmd.channels  # the actuation's: a tuple of ints already
            self.replayed.setdefault(cmd.vehicle, {})[ns(cmd.t)] = (
                ch if type(ch) is tuple else tuple(map(int, ch))
            )
            self._rec.write_rc(cmd, rc_prefix)
        if self._control:
            self._rec.write_control(
                t, tick.state, tick.setpoint, tick.output, topic=REPLAY_CONTROL_TOPIC
            )


class _NoSink:
    """Commands go nowhere in replay."""

    def send(self, commands: Sequence[RcCommand]) -> None:
        pass


class _Progress:
    """A one-line progress bar on `stream`, redrawn at most every 0.1 s of wall time."""

    def __init__(
        self, stream: TextIO, span: tuple[float, float] | None, clock: Callable[[], float]
    ) -> None:
        self.stream = stream
        self.span = span
        self.clock = clock
        self.started = clock()
        self._next = 0.0
        self.first: float | None = None

    def __call__(self, tick: Tick) -> None:
        now = self.clock()
        if self.first is None:
            self.first = tick.t
        if now < self._next:
            return
        self._next = now + 0.1
        self.draw(tick.t, now)

    def draw(self, t: float, now: float) -> None:
        first = self.first or 0.0
        done = t - first
        speed = done / (now - self.started) if now > self.started else 0.0
        if self.span is not None and self.span[1] > first:
            frac = min(1.0, max(0.0, done / (self.span[1] - first)))
            bar = "#" * round(30 * frac) + "." * (30 - round(30 * frac))
            text = f"\rreplay [{bar}] {100 * frac:3.0f}%  {t:7.1f} s  {speed:6.0f}x"
        else:
            text = f"\rreplay {t:7.1f} s  {speed:6.0f}x"
        self.stream.write(text)
        self.stream.flush()

    def finish(self, t: float) -> None:
        self.draw(t, self.clock())
        self.stream.write("\n")
        self.stream.flush()


# --- the replay ----------------------------------------------------------------------------


def _load(
    log: Path, config_overrides: Sequence[str], config_path: Path | None
) -> tuple[Config, Mission]:
    """The config (the log's, or `config_path`; then the overrides) and the mission (the log's
    /mission, else the config's mission file)."""
    plain, mission_plain = _header(log)
    if config_path is not None:
        config = load_config(config_path, config_overrides)
    else:
        if plain is None:
            raise LogError(f"{log}: the log carries no /config message (give --config)")
        config = config_from_plain(apply_overrides(copy.deepcopy(plain), config_overrides))
    if mission_plain is not None:
        mission = from_mapping(Mission, mission_plain, "mission")
    else:
        mission = load_mission(config.mission_path())
    return config, mission


def _channel_names(config: Config) -> list[tuple[str, ...]]:
    """Per vehicle, the name of channels 1..18 (roll, pitch, throttle, yaw, chN)."""
    out = []
    for v in config.vehicles:
        names = [f"ch{k + 1}" for k in range(RC_CHANNEL_COUNT)]
        for stick in ("roll", "pitch", "throttle", "yaw"):
            names[getattr(v.rc, stick).channel - 1] = stick
        out.append(tuple(names))
    return out


def _compare(
    vehicle: str,
    recorded: Mapping[int, tuple[int, ...]],
    replayed: Mapping[int, tuple[int, ...]],
    names: Sequence[str],
) -> VehicleComparison:
    both = sorted(recorded.keys() & replayed.keys())
    unmatched = sorted(recorded.keys() ^ replayed.keys())
    t = np.array(both, dtype=np.int64)
    if both:
        a = np.array([replayed[k] for k in both], dtype=np.int64)
        b = np.array([recorded[k] for k in both], dtype=np.int64)
        diff = np.abs(a - b)
    else:
        diff = np.zeros((0, RC_CHANNEL_COUNT), dtype=np.int64)
    channels = []
    for c in range(diff.shape[1]):
        hit = np.flatnonzero(diff[:, c])
        channels.append(
            ChannelDifference(
                channel=c + 1,
                name=names[c] if c < len(names) else f"ch{c + 1}",
                max_abs=int(diff[:, c].max(initial=0)),
                ticks=int(hit.size),
                first_time=float(t[hit[0]]) * 1e-9 if hit.size else None,
            )
        )
    bad = np.flatnonzero(diff.any(axis=1)) if both else np.zeros(0, dtype=np.int64)
    firsts = [int(t[bad[0]])] if bad.size else []
    if unmatched:
        firsts.append(unmatched[0])
    return VehicleComparison(
        vehicle=vehicle,
        recorded=len(recorded),
        replayed=len(replayed),
        matched=len(both),
        differing_ticks=int(bad.size) + len(unmatched),
        first_difference=min(firsts) * 1e-9 if firsts else None,
        channels=tuple(channels),
    )


_CONTINUE = Decision()


class RecordedDecisions:
    """What the flight's supervisor and operator did, tick by tick, from the log's
    ``/loop/tick``: the set-point the law used (mission, operator steps, hold, descent), whether
    the integral ran, and the commands the supervisor sent instead of the law's (landing
    sticks, kill; in older logs only a flag: the RC released). A replay re-applies them, so it
    recomputes only what the gains change. Ticks the log lacks (an old or cut log) fall back
    to the mission's set-point and no supervisor."""

    def __init__(self, ticks: Mapping[int, Mapping], mission_setpoints: Callable, config) -> None:
        self.ticks = ticks
        self.mission_setpoints = mission_setpoints
        from groundstation.control.actuation import release_channels

        self._release = tuple(release_channels())
        self._names = tuple(v.name for v in config.vehicles)

    @classmethod
    def from_log(cls, log: Path, mission_setpoints: Callable, config) -> RecordedDecisions:
        return cls(_recorded(log, ())[0], mission_setpoints, config)

    def setpoint(self, t: float) -> Setpoint:
        rec = self.ticks.get(ns(t))
        if rec is None:
            return self.mission_setpoints(t)
        return recorded_setpoint(t, rec)

    def decide(self, t: float, frame: PoseFrame, x: SystemState, sp: Setpoint) -> Decision:
        rec = self.ticks.get(ns(t))
        if rec is None:
            return _CONTINUE
        return recorded_decision(t, rec, self._release, self._names)


def replay_log(
    log: Path,
    config_overrides: Sequence[str] = (),
    config_path: Path | None = None,
    out: Path | None = None,
    progress: bool = True,
    commands_only: bool = False,
    clock: Callable[[], float] = time.perf_counter,
    stream: TextIO | None = None,
    live: Any = None,
) -> ReplayResult:
    """Recompute a log's commands with the same `Loop` and compare them with the recorded.

    Parameters
    ----------
    log: the MCAP log (finished or killed).
    config_overrides: ``dotted.key=value`` applied to the log's config (or `config_path`'s).
    config_path: a setup file to use instead of the log's ``/config``.
    out: the new log (default: `log` with suffix ``.replay.mcap``).
    progress: draw a progress bar on `stream` (default stderr).
    commands_only: the new log holds only ``/config``, ``/mission``, the recorded and the
        recomputed commands and ``/replay/config`` (no copy, no control state: for sweeps).
    clock: wall clock (s) for the speed figure and the progress bar.
    live: a `LiveServer` the new log is teed into (``replay --live``).
    """
    log = Path(log)
    if not log.is_file():
        raise LogError(f"log not found: {log}")
    out = Path(out) if out is not None else log.with_suffix(".replay.mcap")
    if out.resolve() == log.resolve():
        raise LogError(f"{out}: the replay log must not overwrite the original")
    config, mission = _load(log, config_overrides, config_path)
    pipe = build_pipeline(config, mission)
    span = log_channels(log)[2]
    body_names = tuple(pipe.estimator.body_names)
    r = config.recorder
    rec = recorder_for(config, out, live=live)
    got = _Recorded([v.name for v in config.vehicles])  # filled as the source reads the log
    source = McapPoseSource(log, body_names, pace="fast", side_topics=got.topics, on_side=got.add)
    bar = None
    if progress:
        bar = _Progress(
            stream or sys.stderr,
            None if span is None else (span[0] * 1e-9, span[1] * 1e-9),
            clock,
        )
    started = clock()
    try:
        topics = None
        if commands_only:
            rc = (f"{_RC_PREFIX}{v.name}" for v in config.vehicles)
            topics = frozenset(("/config", "/mission", *rc))
        rec.copy_from(log, topics)  # the writer copies the original itself
        rec.copy_until(0)  # /config (and /mission) first
        plain = json.dumps(to_plain(config), separators=(",", ":")).encode()
        rec.write_raw("/replay/config", "groundstation.Config", b"", 0, 0, 0, plain)
        tap = _ReplayTap(rec, control=not commands_only)
        decisions = RecordedDecisions(got.ticks, pipe.setpoints, config)
        loop = pipe.loop(
            source,
            _NoSink(),
            setpoints=decisions.setpoint,
            supervisor=decisions,
            recorder=tap,
            observers=(bar,) if bar else (),
            rc_prefix=REPLAY_RC_PREFIX,
            scene_period=1.0 / r.scene_rate,
        )
        result = loop.run()
        rec.copy_until(math.inf)
    finally:
        source.close()
        rec.close()
    wall = clock() - started
    first, last = tap.first, tap.last
    if bar is not None:
        bar.finish(0.0 if last is None else last)
    names = _channel_names(config)
    vehicles = []
    for i, v in enumerate(config.vehicles):
        vehicles.append(
            _compare(
                v.name,
                got.commands.get(v.name, {}),
                tap.replayed.get(v.name, {}),
                names[i],
            )
        )
    return ReplayResult(
        log=log,
        out=out,
        ticks=result.ticks,
        duration=last - first if first is not None and last is not None else 0.0,
        wall_time=wall,
        vehicles=tuple(vehicles),
        recording_stopped=rec.stopped,
    )


def format_replay(result: ReplayResult) -> str:
    """What `groundstation replay` prints: the verdict, or the table of differences."""
    lines = [
        f"replayed {result.duration:.1f} s ({result.ticks} ticks) of {result.log} in "
        f"{result.wall_time:.2f} s: {result.speed:.0f}x real time"
    ]
    counts = ", ".join(f"{v.vehicle} {v.matched}" for v in result.vehicles)
    if result.identical:
        lines.append(
            "commands identical to the recording: max difference 0 us on every channel "
            f"(ticks compared: {counts})"
        )
    else:
        lines.append(f"commands differ from the recording (ticks compared: {counts})")
        lines.append("vehicle  channel        max |diff| us  ticks differing  first at s")
        for v in result.vehicles:
            for c in v.channels:
                if c.ticks:
                    lines.append(
                        f"{v.vehicle:8s} {c.channel:2d} {c.name:10s} {c.max_abs:14d}"
                        f"  {c.ticks:15d}  {c.first_time:10.3f}"
                    )
            missing = v.recorded - v.matched
            extra = v.replayed - v.matched
            if missing or extra:
                lines.append(
                    f"{v.vehicle:8s} {missing} recorded commands not recomputed, "
                    f"{extra} recomputed commands not recorded"
                )
    if result.recording_stopped is not None:
        lines.append(result.recording_stopped.describe())
    lines.append(f"replay log: {result.out}")
    return "\n".join(lines)


def cmd_replay(args: argparse.Namespace) -> int:
    """`groundstation replay LOG [--config F] [--set k=v ...] [--out F]`."""
    try:
        result = replay_log(
            args.log,
            args.overrides,
            args.config,
            args.out,
            progress=sys.stderr.isatty(),  # a bar on a terminal; no carriage returns in a log
            live=getattr(args, "live_server", None),
        )
    except (LogError, FileNotFoundError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    print(format_replay(result))
    return 0
