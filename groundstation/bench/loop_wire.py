"""`groundstation bench`: the flight loop over loopback, the tick latency and its split.

``python -m sitl`` runs in a child process (`groundstation.sim.sitl_process.SitlProcess`:
its QTM emulator at the measured rate and two simulated ArduCopters), as QTM and the vehicles
are other machines in flight. This process runs the flight `fly` flies, assembled by
`groundstation.flight.assemble` (`prepare_flight`, `assemble_flight`): `QualisysSource` ->
`FlightSource` (plausibility gate, rate cap) -> `Loop` (the config's estimator, law and
actuation, `FlightSupervisor`) -> `LinkSink` on two `MavlinkVehicleLink`s, with the threaded
`Recorder` writing to a temporary file; the bench only times its source and sink. A tick's
latency runs from the frame's receipt (`receive_time`, stamped by the source's thread on
`time.monotonic`) to both overrides sent and both links polled. The simulator runs with
``--freeze`` (its world not stepped, so its physics does not load the machine being
measured): the poses are the system at rest on the floor, the vehicles disarmed (the loop's
work per tick does not depend on where the bar is), the set-point the mission's first target
held (`hold_mission`).
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.bench.link_cost import attach_stations, sitl_links
from groundstation.bench.table import Row, format_rows
from groundstation.config import Config, Mission, MissionTarget, with_overrides
from groundstation.loop import Loop
from groundstation.sim.sitl_process import LOOPBACK, SitlProcess

__all__ = [
    "LoopWireResult",
    "format_loop_wire",
    "forward_rows",
    "hold_mission",
    "loop_rows",
    "measure_loop_wire",
]


@dataclass(frozen=True)
class LoopWireResult:
    """One rate of the loop over loopback. Times in s.

    ticks: measured ticks (after the warm-up) that sent both overrides.  latency_*: frame
    receipt -> both overrides sent (and both links polled).  deadline: min(the config's
    `supervisor.deadline`, the frame period); misses: ticks longer than it.  handoff: receipt
    -> the loop holds the frame (the source thread's queue); compute: estimator, set-point,
    supervisor, law, actuation; send: `LinkSink.send` (2 x send_rc, 2 x poll, heartbeats).
    skipped: frames `poll` dropped for a newer one; missed: frame numbers never received;
    empty: ticks with no frame within 2.5 periods.  wire_p50: capture -> receipt (the
    emulator's send and TCP on loopback).  state: the supervisor's state at the end.
    """

    rate_hz: float
    duration: float
    ticks: int
    latency_p50: float
    latency_p99: float
    latency_max: float
    deadline: float
    misses: int
    handoff_p50: float
    compute_p50: float
    send_p50: float
    handoff_p99: float
    compute_p99: float
    send_p99: float
    wire_p50: float
    skipped: int
    missed: int
    empty: int
    state: str


class _StampedSource:
    """`FlightSource` with the time each frame reaches the loop."""

    def __init__(self, inner: Any, clock: Callable[[], float]) -> None:
        self.inner = inner
        self.clock = clock
        self.got = math.nan

    def frames(self) -> Iterator[Any]:
        clock = self.clock
        for frame in self.inner.frames():
            self.got = clock()
            yield frame

    def close(self) -> None:
        self.inner.close()


class _TimedSink:
    """`LinkSink` with the start and end of each `send`."""

    def __init__(self, inner: Any, clock: Callable[[], float]) -> None:
        self.inner = inner
        self.clock = clock
        self.started = math.nan
        self.ended = math.nan

    def send(self, commands: Sequence[Any]) -> None:
        self.started = self.clock()
        self.inner.send(commands)
        self.ended = self.clock()


class _Collector:
    """Per-tick latency and its split, for ticks after `start` that sent both overrides."""

    def __init__(
        self,
        source: _StampedSource,
        sink: _TimedSink,
        start: float,
        counters: Callable[[], tuple[int, int, int]],
    ) -> None:
        self.source, self.sink, self.start = source, sink, start
        self.counters = counters
        self.at_start: tuple[int, int, int] | None = None  # the counters when counting began
        self.rows: list[tuple[float, float, float, float, float]] = []

    def __call__(self, tick: Any) -> None:
        frame = tick.frame
        if tick.t < self.start:
            return
        if self.at_start is None:
            self.at_start = self.counters()
        if len(tick.commands) < 2 or self.sink.started < frame.receive_time:
            return
        got, s0, s1 = self.source.got, self.sink.started, self.sink.ended
        self.rows.append(
            (
                tick.latency,
                got - frame.receive_time,
                s0 - got,
                s1 - s0,
                frame.receive_time - frame.capture_time,
            )
        )


def hold_mission(mission: Mission, duration: float = 1e6) -> Mission:
    """The mission's first target, held: the loop hovers at it whatever the clock reads."""
    first = mission.targets[0]
    return replace(
        mission,
        duration=duration,
        targets=(MissionTarget(0.0, first.position, first.direction),),
        disturbances=(),
    )


def measure_loop_wire(
    config: Config,
    mission: Mission,
    rate_hz: float,
    duration: float = 5.0,
    warmup: float = 0.5,
    log_dir: Path | None = None,
    live: Any = None,
    instrument: Callable[[Loop], Loop] | None = None,
    forward: bool = False,
) -> LoopWireResult:
    """The flight's loop against ``python -m sitl`` at `rate_hz` for `duration` s (after
    `warmup` s not counted). See the module docstring; `log_dir`: where the threaded
    recorder writes (default: a temporary folder, removed); `live`: a `LiveServer` the
    recorder tees into; `instrument`: the loop as it will run, returned as it should
    (tests/benchmarks/bench_tick_stages.py times each stage); `forward`: each vehicle also
    forwarded to a second station on loopback (`--forward`)."""
    from groundstation.flight.assemble import assemble_flight, prepare_flight
    from mocap.qualisys import QualisysSource

    clock = time.monotonic
    config = with_overrides(config, [f"mocap.rate={rate_hz:g}"])
    mission = hold_mission(mission)
    prepared = prepare_flight(config, mission)  # as `fly`: before any link opens
    with (
        tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp,
        SitlProcess(config, ["--freeze"]) as sitl,
        ExitStack() as stations,
    ):
        links = sitl_links(config, sitl.ports)
        if forward:
            attach_stations(links, stations)
        for link in links:  # as `fly`: the telemetry the pair supervisor watches
            if not link.wait_heartbeat(timeout=10.0):
                raise RuntimeError(f"no heartbeat from {link.name} in 10 s")
            link.request_streams()
        assert sitl.ports.qtm is not None
        source = QualisysSource(
            LOOPBACK,
            sitl.ports.qtm,
            body_names=dict(config.mocap.bodies),
            clock=clock,
            clock_offset=0.0,  # the emulator stamps with the same monotonic clock
        )
        flight = None
        try:
            end = clock() + 10.0
            while source.poll(0.5) is None:
                if clock() > end:
                    raise RuntimeError("no frame from the QTM emulator in 10 s")
            path = Path(log_dir or tmp) / f"bench-wire-{rate_hz:.0f}hz.mcap"
            flight = assemble_flight(
                prepared, mission, links, source, clock, path, clock(), live=live
            )
            ticks = flight.source

            def counters() -> tuple[int, int, int]:
                st = source.stats
                return st.skipped, st.missed_frames, ticks.empty_ticks

            loop, collect = _timed(flight.loop, clock, clock() + warmup, counters)
            if instrument is not None:
                loop = instrument(loop)
            loop.run(until=collect.start + duration)
            at_end = counters()
            state = flight.supervisor.sup.state
        finally:
            source.close()
            if flight is not None:
                flight.finish(clock())
            for link in links:
                link.release_rc()
                link.close()
    deadline = min(config.supervisor.deadline, 1.0 / rate_hz)
    return _result(rate_hz, duration, deadline, collect, at_end, state)


def _timed(
    loop: Loop,
    clock: Callable[[], float],
    start: float,
    counters: Callable[[], tuple[int, int, int]],
) -> tuple[Loop, _Collector]:
    """`loop` with its source and sink timed and a collector of the ticks after `start`."""
    stamped = _StampedSource(loop.source, clock)
    sink = _TimedSink(loop.sink, clock)
    collect = _Collector(stamped, sink, start, counters)
    return replace(loop, source=stamped, sink=sink, observers=(*loop.observers, collect)), collect


def _result(
    rate_hz: float,
    duration: float,
    deadline: float,
    collect: _Collector,
    at_end: tuple[int, int, int],
    state: str,
) -> LoopWireResult:
    """The collected ticks' percentiles and the counters' growth while counting."""
    at_start = collect.at_start or at_end
    rows = np.array(collect.rows) if collect.rows else np.full((1, 5), np.nan)
    lat = rows[:, 0]
    p50 = np.percentile(rows, 50, axis=0)
    p99 = np.percentile(rows, 99, axis=0)
    return LoopWireResult(
        rate_hz=rate_hz,
        duration=duration,
        ticks=len(collect.rows),
        latency_p50=float(p50[0]),
        latency_p99=float(p99[0]),
        latency_max=float(np.max(lat)),
        deadline=deadline,
        misses=int(np.sum(lat > deadline)),
        handoff_p50=float(p50[1]),
        compute_p50=float(p50[2]),
        send_p50=float(p50[3]),
        handoff_p99=float(p99[1]),
        compute_p99=float(p99[2]),
        send_p99=float(p99[3]),
        wire_p50=float(p50[4]),
        skipped=at_end[0] - at_start[0],
        missed=at_end[1] - at_start[1],
        empty=at_end[2] - at_start[2],
        state=state,
    )


def format_loop_wire(results: Sequence[LoopWireResult]) -> str:
    """The loop's rows alone, as tests/benchmarks/bench_loop_wire.py prints them."""
    return format_rows(loop_rows(results))


def loop_rows(results: Sequence[LoopWireResult]) -> list[Row]:
    rows = []
    for r in results:
        hz = f"{r.rate_hz:.0f} Hz"
        rows.append(
            (
                f"loop tick latency, {hz}: p50 / p99 / max",
                f"{r.latency_p50 * 1e3:.3f} / {r.latency_p99 * 1e3:.3f} / "
                f"{r.latency_max * 1e3:.3f}",
                "ms",
                f"frame receipt -> both overrides sent, {r.ticks} ticks in {r.duration:g} s "
                "(aim: p99 < 1 ms)",
            )
        )
        rows.append(
            (
                f"  deadline misses, {hz}",
                f"{r.misses} of {r.ticks}",
                "ticks",
                f"ticks over {r.deadline * 1e3:g} ms (min of supervisor.deadline and the frame "
                "period): the next frame waited (aim: 0)",
            )
        )
        rows.append(
            (
                f"  split p50 (p99), {hz}",
                f"{r.handoff_p50 * 1e6:.0f} ({r.handoff_p99 * 1e6:.0f}) + "
                f"{r.compute_p50 * 1e6:.0f} ({r.compute_p99 * 1e6:.0f}) + "
                f"{r.send_p50 * 1e6:.0f} ({r.send_p99 * 1e6:.0f})",
                "us",
                "handoff from the mocap thread + estimator/supervisor/law/actuation + "
                "2 x send_rc and 2 x poll (aim: compute < 100 us, send < 60 us)",
            )
        )
        rows.append(
            (
                f"  frames, {hz}",
                f"{r.skipped} skipped, {r.missed} missed, {r.empty} empty",
                "frames",
                f"skipped: a newer frame was waiting; missed: never received; supervisor "
                f"ended in '{r.state}'; capture -> receipt p50 {r.wire_p50 * 1e6:.0f} us",
            )
        )
    return rows


def forward_rows(
    config: Config, mission: Mission, duration: float, without: LoopWireResult
) -> list[Row]:
    """The 100 Hz loop over loopback with each vehicle forwarded to a second station, beside
    `without` (the same loop, no forwards)."""
    r = measure_loop_wire(config, mission, 100.0, duration, forward=True)
    return [
        (
            "loop tick latency, 100 Hz, forwarding: p50 / p99 / max",
            f"{r.latency_p50 * 1e3:.3f} / {r.latency_p99 * 1e3:.3f} / {r.latency_max * 1e3:.3f}",
            "ms",
            "each vehicle also relayed to a second station on loopback (--forward), without: "
            f"{without.latency_p50 * 1e3:.3f} / {without.latency_p99 * 1e3:.3f} ms; send p50 "
            f"{r.send_p50 * 1e6:.0f} us (without {without.send_p50 * 1e6:.0f})",
        )
    ]
