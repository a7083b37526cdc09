"""`groundstation bench`: how fast the ground station runs on this machine, in one table.

What is measured (wall time on this machine; reported, never asserted):

1. the flight loop over loopback: ``python -m sitl`` in a child process
   (`groundstation.sim.sitl_process.SitlProcess`: its QTM emulator at the measured rate and
   two simulated ArduCopters), as QTM and the vehicles are other machines in flight; in this
   process the flight's own parts: `mocap.qualisys.QualisysSource` ->
   `flight.ends.FlightSource` -> `Loop` (the config's estimator, law and actuation,
   `flight.supervisor.FlightSupervisor`) -> `flight.ends.LinkSink` on two
   `MavlinkVehicleLink`s, with the threaded `Recorder` writing to a temporary file. A tick's
   latency runs from the frame's receipt (`receive_time`, stamped by the source's thread on
   `time.monotonic`) to both overrides sent and both links polled. The simulator runs with
   ``--freeze`` (its world not stepped, so its physics does not load the machine being
   measured): the poses are the system at rest on the floor, the vehicles disarmed (the
   loop's work per tick does not depend on where the bar is);
2. the fast simulation's real-time factor with and without the log
   (`groundstation.bench.sim_speed.measure_sim`);
3. the link work per tick for both vehicles (2 x send_rc + 2 x poll);
4. the mocap decode cost per frame (QTM: qtm_rt parse + `frame_from_6d`; UDP:
   `UdpPoseSource.receive` on a real socket);
5. the replay speed (`groundstation.logs.replay.replay_log` of a sim log);
6. the recorder's cost per tick (the loop's writes of real ticks, plain and threaded);
7. the loop's tick latency with the log teed to a live Foxglove client (`live_client_rows`);
8. the plant kernels' compile time, the Tognon simulation, the Monte Carlo sweep, and the
   peak memory and log size of longer simulations (`scale_rows`, groundstation/bench/scale.py).

A closing table sets each of issue 14's aims beside its measured number (`format_aims`).
"""

from __future__ import annotations

import functools
import math
import os
import socket
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from groundstation.config import Config, Mission, MissionTarget, to_plain, with_overrides
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.sim.sitl_process import LOOPBACK, SitlPorts, SitlProcess

__all__ = [
    "FULL_SIZES",
    "QUICK_SIZES",
    "Aim",
    "LoopWireResult",
    "format_aims",
    "format_loop_wire",
    "hold_mission",
    "link_tick_cost",
    "live_client_rows",
    "measure_loop_wire",
    "qtm_decode_cost",
    "recorder_cost",
    "replay_speed",
    "run_bench",
    "udp_receive_cost",
]

_SIGNING_KEY = bytes(range(7, 39))


def _links(config: Config, ports: SitlPorts, key_file: Path | None = None) -> list[Any]:
    links = [
        MavlinkVehicleLink(
            f"udpout:{LOOPBACK}:{ports.vehicles[v.name]}",
            v.sysid,
            gcs_sysid=config.gcs.sysid,
            signing_key_file=key_file,
            clock=time.monotonic,
            name=v.name,
        )
        for v in config.vehicles
    ]
    for link in links:
        if not link.wait_heartbeat(10.0):
            raise RuntimeError(f"{link.name}: no heartbeat from the simulated vehicle in 10 s")
        link.request_streams()
    return links


# --- 1. the flight loop over loopback ---------------------------------------------------------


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
) -> LoopWireResult:
    """The flight's loop against ``python -m sitl`` at `rate_hz` for `duration` s (after
    `warmup` s not counted). See the module docstring; `log_dir`: where the threaded
    recorder writes (default: a temporary folder, removed); `live`: a `LiveServer` the
    recorder tees into (item 7)."""
    from groundstation.flight.ends import FlightSource, LinkSink
    from groundstation.flight.failsafe import FailsafeMachine
    from groundstation.flight.supervisor import FlightSupervisor
    from groundstation.pipeline import build_pipeline, recorder_for
    from mocap.qualisys import QualisysSource

    clock = time.monotonic
    mission = hold_mission(mission)
    with (
        tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp,
        SitlProcess(with_overrides(config, [f"mocap.rate={rate_hz:g}"]), ["--freeze"]) as sitl,
    ):
        links = _links(config, sitl.ports)
        assert sitl.ports.qtm is not None
        source = QualisysSource(
            LOOPBACK,
            sitl.ports.qtm,
            body_names=dict(config.mocap.bodies),
            clock=clock,
            clock_offset=0.0,  # the emulator stamps with the same monotonic clock
        )
        recorder = None
        try:
            end = clock() + 10.0
            while source.poll(0.5) is None:
                if clock() > end:
                    raise RuntimeError("no frame from the QTM emulator in 10 s")
            pipe = build_pipeline(config, mission)
            path = Path(log_dir or tmp) / f"bench-wire-{rate_hz:.0f}hz.mcap"
            r = config.recorder
            recorder = recorder_for(config, path, threaded=True, live=live)
            recorder.write_config(clock(), to_plain(config))
            sup = FlightSupervisor(
                FailsafeMachine(config.supervisor),
                links,
                pipe.setpoints,  # type: ignore[arg-type]  # no operator steps while benching
                config,
                recorder=recorder,
            )
            flight_source = FlightSource(source, clock, timeout=2.5 / rate_hz)
            stamped = _StampedSource(flight_source, clock)
            sink = _TimedSink(LinkSink(links), clock)
            t0 = clock()

            def counters() -> tuple[int, int, int]:
                st = source.stats
                return st.skipped, st.missed_frames, flight_source.empty_ticks

            collect = _Collector(stamped, sink, t0 + warmup, counters)
            deadline = min(config.supervisor.deadline, 1.0 / rate_hz)
            loop = pipe.loop(
                stamped,
                sink,
                recorder=recorder,
                supervisor=sup,
                observers=(collect,),
                deadline=deadline,
                scene_period=1.0 / r.scene_rate,
                latency_clock=clock,
                latency_from_receipt=True,
            )
            loop.run(until=t0 + warmup + duration)
            at_end = counters()
        finally:
            source.close()
            if recorder is not None:
                recorder.close()
            for link in links:
                link.release_rc()
                link.close()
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
        state=sup.sup.state,
    )


def format_loop_wire(results: Sequence[LoopWireResult]) -> str:
    """Item 1 alone, as tests/benchmarks/bench_loop_wire.py prints it."""
    return _table(_loop_rows(results))


def _loop_rows(results: Sequence[LoopWireResult]) -> list[tuple[str, str, str, str]]:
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


# --- 3. link work per tick --------------------------------------------------------------------


def link_tick_cost(
    config: Config, ticks: int = 1000, rate_hz: float | None = 100.0, signed: bool = False
) -> dict[str, float]:
    """us per tick of the link work for both vehicles (`LinkSink.send`: 2 x send_rc of the
    flight's 18 channels + 2 x poll, heartbeats when due) against two simulated ArduCopters in
    a child process streaming what the links request, over `ticks` ticks at `rate_hz` (None:
    back to back). Returns p50_us, p90_us, p99_us, max_us and messages_received."""
    from groundstation.flight.ends import LinkSink
    from groundstation.signals import RcCommand

    with tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp:
        key_file = None
        if signed:
            key_file = Path(tmp) / "signing.key"
            key_file.write_bytes(_SIGNING_KEY)
        args = ["--no-qtm", "--freeze"] + (
            ["--signing-key-file", str(key_file)] if key_file else []
        )
        with SitlProcess(config, args) as sitl:
            links = _links(config, sitl.ports, key_file)
            try:
                channels = (1500, 1500, 1400, 1500) + (65535,) * 4 + (0,) * 10
                commands = [RcCommand(0.0, link.name, channels) for link in links]
                sink = LinkSink(links)
                costs = np.empty(ticks)
                clock = time.perf_counter
                next_t = clock()
                for k in range(ticks):
                    t0 = clock()
                    sink.send(commands)
                    costs[k] = clock() - t0
                    if rate_hz is not None:
                        next_t += 1.0 / rate_hz
                        time.sleep(max(next_t - clock(), 0.0))
                received = sum(link.health().packets_received for link in links)
            finally:
                for link in links:
                    link.release_rc()
                    link.close()
    us = costs * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "messages_received": float(received),
    }


# --- 4. mocap decode --------------------------------------------------------------------------

_BODIES = ("bar", "uav1", "uav2")
_Q = (0.1, 0.2, 0.3, math.sqrt(1 - 0.14))


def _mocap_truth(t: float) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
    return {b: ((math.sin(t + k), math.cos(t), 1.0 + k), _Q) for k, b in enumerate(_BODIES)}


def qtm_decode_cost(n: int = 20_000) -> float:
    """us per frame: qtm_rt's framing and 6D packet parse + our `frame_from_6d` assembly
    (three bodies), on one prebuilt data packet of the emulator's encoder."""
    from qtm_rt import Receiver
    from qtm_rt.packet import QRTPacketType

    from mocap.geometry import quat_to_matrix
    from mocap.qualisys import frame_from_6d
    from sitl.wire.qtm_server import encode_data_packet

    poses = [
        (np.array(p), np.array(q), quat_to_matrix(np.array(q)))
        for p, q in _mocap_truth(0.3).values()
    ]
    data = encode_data_packet(123, 1, poses, ("6d",))
    index = {b: i for i, b in enumerate(_BODIES)}
    out: list[Any] = []
    rx = Receiver({QRTPacketType.PacketData: lambda pk: out.append(frame_from_6d(pk, index, 0, 0))})
    t0 = time.perf_counter()
    for _ in range(n):
        rx.data_received(data)
    dt = time.perf_counter() - t0
    if len(out) != n:
        raise RuntimeError(f"qtm_rt decoded {len(out)} of {n} frames")
    return dt / n * 1e6


def udp_receive_cost(n: int = 20_000, batch: int = 100) -> float:
    """us per frame: recvfrom + decode + checks + PoseFrame assembly of `UdpPoseSource` on a
    real loopback socket (frames sent in batches of `batch`, the send not counted)."""
    from mocap.frames import BodyPose
    from mocap.udp import UdpPoseSource, encode_frame

    src = UdpPoseSource(body_names={b: b for b in _BODIES}, clock_offset=0.0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bodies = [BodyPose(b, np.array(p), np.array(q)) for b, (p, q) in _mocap_truth(0.3).items()]
    spent, got, k = 0.0, 0, 0
    try:
        while got < n:
            for _ in range(batch):
                k += 1
                tx.sendto(encode_frame(k, 0.01 * k, bodies), src.address)
            t0 = time.perf_counter()
            end = t0 + 5.0
            while src.stats.received < k and time.perf_counter() < end:
                got += len(src.receive())
            spent += time.perf_counter() - t0
            if src.stats.received < k:
                raise RuntimeError("UDP frames lost on loopback")
    finally:
        tx.close()
        src.close()
    return spent / got * 1e6


# --- 5. replay --------------------------------------------------------------------------------


def replay_speed(config: Config, mission: Mission, duration: float = 20.0) -> dict[str, float]:
    """Replay of a `duration` s sim log (`replay_log`: the loop, the copy, the new log), as a
    multiple of real time. Returns speed, us_per_tick, ticks and identical (1.0 if every
    recorded command was recomputed exactly)."""
    from groundstation.logs.replay import replay_log
    from groundstation.sim.rigid import run_simulation

    with tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp:
        log = Path(tmp) / "sim.mcap"
        run_simulation(config, mission, log, duration=duration)
        r = replay_log(log, out=Path(tmp) / "replay.mcap", progress=False)
    return {
        "speed": r.speed,
        "us_per_tick": 1e6 * r.wall_time / max(r.ticks, 1),
        "ticks": float(r.ticks),
        "identical": float(r.identical),
    }


# --- 6. recorder ------------------------------------------------------------------------------


def _sim_ticks(config: Config, mission: Mission, duration: float) -> list[tuple[Any, Any]]:
    """(Tick, truth) of every tick of a short fast simulation: real records to write."""
    from groundstation.sim.rigid import assemble_simulation

    a = assemble_simulation(config, mission, None, duration)
    out: list[tuple[Any, Any]] = []
    world = a.world
    a.loop.observers = (*a.loop.observers, lambda tick: out.append((tick, world.truth())))
    try:
        a.loop.run()
    finally:
        a.source.close()
    return out


def recorder_cost(
    config: Config,
    mission: Mission,
    duration: float = 10.0,
    threaded: bool = False,
    writer: str | None = None,
) -> dict[str, float]:
    """us per tick in the `Recorder` calls the loop makes (`write_tick`: frame, truth at its
    rate, 2 RC, control state, /loop/tick; `write_scene` at the scene rate), on the ticks of a
    `duration` s fast simulation (prebuilt), and of `close()` spread over the ticks. `writer`:
    the recorder's (inline, thread, process; default: thread if `threaded` else inline).
    Returns hot_us (wall), hot_cpu_us (this process's CPU in those calls), close_us, cpu_us
    (this process's CPU, close included), writer_us (a writer process's CPU per tick, its
    start and finish taken out), writer_start_ms (that fixed cost), bytes_per_tick and
    ticks."""
    import resource

    from groundstation.pipeline import recorder_for

    writer = writer or ("thread" if threaded else "inline")  # threaded + process: flight
    config = with_overrides(config, [f"recorder.writer={writer}"])
    ticks = _sim_ticks(config, mission, duration)

    def child_cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    with tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp:
        # a writer process's fixed cost (fork, open, finish): taken out of its per-tick CPU
        start = child_cpu()
        recorder_for(config, Path(tmp) / "empty.mcap").close()
        start = child_cpu() - start
        path = Path(tmp) / "rec.mcap"
        rec = recorder_for(config, path, threaded=threaded and writer == "process")
        rec.write_config(0.0, to_plain(config))
        clock = time.perf_counter
        children = child_cpu()
        cpu0 = time.process_time()
        t0 = clock()
        for tick, truth in ticks:  # what the loop records of a tick (groundstation/loop.py)
            t = tick.t
            decision = tick.decision
            rec.write_tick(
                t, tick.frame, tick.state, tick.setpoint, tick.output, tick.commands,
                tick.latency, False, integrate=decision.integrate,
                own_commands=decision.commands, truth=functools.partial(dict, truth),
            )  # fmt: skip
            rec.write_scene(t, tick.state, tick.setpoint)
        hot_cpu = time.process_time() - cpu0
        t1 = clock()
        rec.close()
        t2 = clock()
        cpu = time.process_time() - cpu0
        child = max(child_cpu() - children - start, 0.0)
        size = path.stat().st_size
    n = max(len(ticks), 1)
    return {
        "hot_us": 1e6 * (t1 - t0) / n,
        "close_us": 1e6 * (t2 - t1) / n,
        "cpu_us": 1e6 * cpu / n,
        "hot_cpu_us": 1e6 * hot_cpu / n,
        "writer_us": 1e6 * child / n,
        "writer_start_ms": 1e3 * start,
        "bytes_per_tick": size / n,
        "ticks": float(len(ticks)),
    }


# --- the table --------------------------------------------------------------------------------


def _table(rows: Sequence[tuple[str, str, str, str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    head = ("measurement", "value", "unit", "what this means")
    widths = [max(w, len(h)) for w, h in zip(widths, head, strict=False)]
    lines = []
    for r in (head, *rows):
        lines.append(
            "  ".join(c.ljust(w) for c, w in zip(r[:3], widths, strict=True)) + "  " + r[3]
        )
    lines.insert(1, "-" * (sum(widths) + 6 + len(head[3])))
    return "\n".join(lines)


def _machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return (
        f"{time.strftime('%Y-%m-%d %H:%M:%S')}, {os.cpu_count()} CPUs, load average "
        f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (numbers are wall time on this machine; "
        "a busy machine inflates them)"
    )


QUICK_SIZES: Mapping[str, float] = MappingProxyType(
    {"loop": 1.5, "sim": 20.0, "sim_rtf": 0.0, "replay": 20.0, "link_ticks": 200,
     "decode": 5000, "rec": 3.0, "tognon": 5.0, "mc_runs": 2, "mem": 120.0, "mem_long": 240.0,
     "compile": 0}
)  # fmt: skip
"""`run_bench(quick=True)`: s of each loop rate, simulated s of the instrumented fast
simulation and of the estimator's error, simulated s of the fast simulation's real-time
factors (0: the whole mission), replayed s, link ticks, decoded frames, simulated s of
recorder input, and the sizes of `scale_rows` (compile 0: the kernels' cached load alone,
without a cold compile)."""
FULL_SIZES: Mapping[str, float] = MappingProxyType(
    {"loop": 5.0, "sim": 120.0, "sim_rtf": 0.0, "replay": 60.0, "link_ticks": 500,
     "decode": 20000, "rec": 10.0, "tognon": 20.0, "mc_runs": 8, "mem": 120.0,
     "mem_long": 1800.0, "compile": 1}
)  # fmt: skip
"""`run_bench()`: the same, full length (tognon: simulated s of the elastic plant; mc_runs:
Monte Carlo runs of the whole mission; mem, mem_long: the simulated s of the two fresh
processes of the memory and log-size rows: 2 and 30 minutes, issue 14's aim measured as it
is stated; the quick bench extends 2 and 4 minutes to 30; compile 1: the kernels' compile in
an empty numba cache too)."""


@dataclass(frozen=True)
class Aim:
    """One of issue 14's aims: `value` (in `unit`) against `target`; op "<" or ">="."""

    name: str
    value: float
    unit: str
    op: str
    target: float

    @property
    def met(self) -> bool:
        return self.value < self.target if self.op == "<" else self.value >= self.target


def format_aims(aims: Sequence[Aim]) -> str:
    """The closing table of `groundstation bench`: each aim, its measured number, met or not."""

    def num(x: float) -> str:
        return f"{x:.0f}" if abs(x) >= 10 else f"{x:.1f}"

    rows = [(a.name, f"{num(a.value)} {a.unit}", f"{a.op} {num(a.target)} {a.unit}") for a in aims]
    head = ("issue 14 aim", "measured", "aim")
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(head, widths, strict=True)) + "  met"]
    lines.append("-" * (sum(widths) + 9))
    for cells, aim in zip(rows, aims, strict=True):
        line = "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True))
        lines.append(line + ("  yes" if aim.met else "  NO"))
    return "\n".join(lines)


def _progress(line: str) -> None:
    import sys

    print(line, file=sys.stderr, flush=True)


def run_bench(
    config: Config,
    mission: Mission,
    quick: bool = False,
    echo: Callable[[str], None] | None = _progress,
    sizes: Mapping[str, float] | None = None,
) -> str:
    """Every measurement of the module docstring, as `groundstation bench` prints it: a
    header line with the date, CPUs and load, the table, a blank line and the table of issue
    14's aims (`format_aims`).

    quick: `QUICK_SIZES` instead of `FULL_SIZES`; sizes: replaces some of them (tests).
    echo: called with a line as each measurement starts (default: stderr), or None.
    """
    say = echo or (lambda _s: None)
    sizes = {**(QUICK_SIZES if quick else FULL_SIZES), **(sizes or {})}
    counts = {k: int(sizes[k]) for k in ("link_ticks", "decode")}
    rows: list[tuple[str, str, str, str]] = []
    aims: list[Aim] = []
    header = _machine()

    loops = []
    for rate in (100.0, 200.0, 500.0):
        say(f"loop over loopback at {rate:.0f} Hz ...")
        loops.append(measure_loop_wire(config, mission, rate, sizes["loop"]))
    rows += _loop_rows(loops)
    aims.append(Aim("tick compute p50, 100 Hz", loops[0].compute_p50 * 1e6, "us", "<", 100.0))

    say("loop over loopback at 100 Hz with a live Foxglove client ...")
    rows += live_client_rows(config, mission, sizes["loop"], loops[0])

    say("fast simulation ...")
    rows += _sim_rows(config, mission, sizes["sim_rtf"] or None, sizes["sim"], aims)

    say("link work per tick ...")
    for signed in (False, True):
        c = link_tick_cost(config, ticks=counts["link_ticks"], rate_hz=100.0, signed=signed)
        if not signed:
            aims.append(Aim("link work per tick p50, both vehicles", c["p50_us"], "us", "<", 60))
        rows.append(
            (
                f"link work per tick{', signed' if signed else ''}: p50 / p99",
                f"{c['p50_us']:.0f} / {c['p99_us']:.0f}",
                "us",
                "both vehicles: 2 x send_rc + 2 x poll at 100 Hz"
                + (" with MAVLink 2 signing" if signed else "")
                + " (aim: < 60 us)",
            )
        )

    say("mocap decode ...")
    qtm_us = qtm_decode_cost(counts["decode"])
    aims.append(Aim("QTM frame decode", qtm_us, "us", "<", 30.0))
    rows.append(
        (
            "mocap decode per frame, QTM",
            f"{qtm_us:.1f}",
            "us",
            "qtm_rt packet parse + PoseFrame of 3 bodies (no socket) (aim: < 30 us)",
        )
    )
    rows.append(
        (
            "mocap receive+decode per frame, UDP",
            f"{udp_receive_cost(counts['decode']):.1f}",
            "us",
            "recvfrom + decode + checks + PoseFrame on a loopback socket",
        )
    )

    say("estimator ...")
    ev = estimator_velocity_error(config, mission, sizes["sim"])
    rows.append(
        (
            "estimator velocity error, 100 Hz",
            f"{100 * ev['bar']:.2f} / {100 * ev['uav']:.2f}",
            "cm/s RMS",
            f"bar / vehicles vs the plant's truth over {ev['duration']:g} s of the mission, "
            f"default noise ({1e3 * config.sim.mocap.position_noise:g} mm, "
            f"{1e3 * config.sim.mocap.latency:g} ms latency)",
        )
    )

    say("replay ...")
    rp = replay_speed(config, mission, sizes["replay"])
    aims.append(Aim(f"replay speed, {sizes['replay']:g} s log", rp["speed"], "x", ">=", 200.0))
    rows.append(
        (
            "replay speed",
            f"{rp['speed']:.0f}",
            "x real time",
            f"replay_log of a {sizes['replay']:g} s sim log, opening it included "
            f"({rp['us_per_tick']:.0f} us/tick; "
            f"commands identical: {'yes' if rp['identical'] else 'NO'}; aim: >= 200x)",
        )
    )

    say("recorder ...")
    for writer, threaded in (("inline", 0), ("thread", 1), ("process", 0), ("process", 1)):
        rc = recorder_cost(config, mission, sizes["rec"], bool(threaded), writer)
        if writer == "process" and not threaded:  # the default writer of sim and replay
            # judged on the caller's CPU time (wall time on a shared machine is mostly others')
            aims.append(
                Aim("recorder per tick, in the caller (CPU)", rc["hot_cpu_us"], "us", "<", 50.0)
            )
        rows.append(
            (
                f"recorder per tick, {writer}"
                + (", threaded (flight)" if threaded and writer == "process" else ""),
                f"{rc['hot_cpu_us']:.0f} CPU, {rc['hot_us']:.0f} wall (+{rc['close_us']:.0f})",
                "us",
                "the loop's writes per tick, the caller's CPU time and wall time (+ close() per "
                "tick); "
                + {
                    "inline": "encoding and writing in the call",
                    "thread": "the caller's share, encoding on a thread (holding the GIL)",
                    "process": (
                        "the caller's share (a thread takes the numbers out)"
                        if threaded
                        else "the caller's share (it takes the numbers out)"
                    )
                    + f", encoding in a writer process ({rc['writer_us']:.0f} us/tick of CPU "
                    f"there, its throughput beside the caller's; + {rc['writer_start_ms']:.0f} "
                    "ms to start and finish it)",
                }[writer]
                + f"; this process's CPU {rc['cpu_us']:.0f} us/tick; "
                + f"{rc['bytes_per_tick']:.0f} B/tick"
                + (
                    " (aim: < 50 us of the caller's CPU)"
                    if writer == "process" and not threaded
                    else ""
                ),
            )
        )
    mb_30 = rc["bytes_per_tick"] * config.mocap.rate * 1800.0 / 1e6
    rows.append(
        (
            "log size, 30 min at the mocap rate",
            f"{mb_30:.0f}",
            "MB",
            f"{rc['bytes_per_tick']:.0f} B/tick x {config.mocap.rate:g} Hz x 1800 s "
            "(the recorder's input alone; the sim log's own size: 'sim log size' below)",
        )
    )
    rows += scale_rows(config, mission, sizes, say, aims)
    return header + "\n" + _table(rows) + "\n\n" + format_aims(aims)


def estimator_velocity_error(config: Config, mission: Mission, duration: float) -> dict:
    """RMS error (m/s) of the estimator's bar and vehicle velocities against the fast
    simulation's truth, at the configured mocap rate, noise and latency."""
    from groundstation.sim.rigid import assemble_simulation

    a = assemble_simulation(config, mission, None, duration)
    bar, uav = [], []

    def observe(tick: Any) -> None:
        if tick.t < 1.0 or not tick.state.valid:
            return
        truth = a.world.state
        bar.append(float(np.linalg.norm(tick.state.v - truth.v)))
        uav.extend(np.linalg.norm(tick.state.v_uav - truth.v_uav, axis=1).tolist())

    a.loop.observers = (*a.loop.observers, observe)
    try:
        a.loop.run()
    finally:
        a.source.close()
    rms = lambda e: float(np.sqrt(np.mean(np.square(e)))) if e else math.nan  # noqa: E731
    return {"bar": rms(bar), "uav": rms(uav), "duration": duration}


def _sim_rows(
    config: Config,
    mission: Mission,
    duration: float | None,
    split_duration: float,
    aims: list[Aim],
) -> list[tuple[str, str, str, str]]:
    """The fast simulation's real-time factors over `duration` s (None: the whole mission,
    as issue 14's aims mean) and the per-stage split over `split_duration` s."""
    from groundstation.bench.sim_speed import measure_sim

    m = measure_sim(config, mission, duration, split_duration)
    ticks = max(m["ticks"], 1)
    cpu = (m["duration"] / m["cpu_nolog"], m["duration"] / m["cpu_log"])
    us = m["us_per_tick"]
    total = sum(us.values())
    top = sorted(us.items(), key=lambda kv: -kv[1])[:3]
    split = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in top) if total > 0 else ""
    what = f"{m['duration']:g} s experiment"
    aims.append(Aim(f"fast simulation, {what}, with log", m["rtf_log"], "x", ">=", 200.0))
    aims.append(Aim(f"fast simulation, {what}, no log", m["rtf_nolog"], "x", ">=", 500.0))
    return [
        (
            "fast simulation RTF, no log",
            f"{m['rtf_nolog']:.1f}",
            "x real time",
            f"{what}, {ticks} ticks, {1e6 * m['wall_nolog'] / ticks:.1f} us/tick "
            f"({cpu[0]:.0f}x by this process's CPU time) (aim: >= 500x)",
        ),
        (
            "fast simulation RTF, with log",
            f"{m['rtf_log']:.1f}",
            "x real time",
            f"the same, writing the MCAP log, {1e6 * m['wall_log'] / ticks:.1f} us/tick "
            f"({cpu[1]:.0f}x by CPU time); time goes to {split} "
            f"(instrumented {m['split_duration']:g} s) (aim: >= 200x)",
        ),
    ]


# --- 7. the loop with a live Foxglove client ----------------------------------------------


class _LiveClient:
    """A Foxglove WebSocket client (`websockets`, subprotocol foxglove.sdk.v1) on a thread:
    subscribes to every channel the server advertises and counts the messages it gets."""

    def __init__(self, url: str) -> None:
        import threading

        self.received = 0
        self._url = url
        self._ws: Any = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-client", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._ws is None:
            raise RuntimeError(f"cannot connect to {url}")

    def _run(self) -> None:
        import json

        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        try:
            protocols = [Subprotocol("foxglove.sdk.v1")]
            with connect(self._url, subprotocols=protocols, max_size=None) as ws:
                self._ws = ws
                self._ready.set()
                for msg in ws:
                    if isinstance(msg, bytes):
                        self.received += 1
                        continue
                    m = json.loads(msg)
                    if m.get("op") == "advertise":
                        subs = [{"id": c["id"], "channelId": c["id"]} for c in m["channels"]]
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        except Exception:  # refused, or the server went away: the count stands
            return
        finally:
            self._ready.set()

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
        self._thread.join(timeout=5.0)


def live_client_rows(
    config: Config, mission: Mission, duration: float, without: LoopWireResult
) -> list[tuple[str, str, str, str]]:
    """Item 7: the 100 Hz loop over loopback with its log teed to a `LiveServer` and a client
    subscribed to every channel, beside `without` (the same loop, no live server)."""
    from groundstation.extras import MissingExtraError, import_extra
    from groundstation.logs.live import LiveServer

    name = "loop tick latency, 100 Hz, live client: p50 / p99"
    try:
        import_extra("websockets", "dev", "the live-client benchmark")
        live = LiveServer("127.0.0.1", 0)
    except MissingExtraError as exc:
        return [(name, "--", "ms", f"skipped: {exc}")]
    try:
        client = _LiveClient(live.url)
        try:
            r = measure_loop_wire(config, mission, 100.0, duration, live=live)
        finally:
            client.close()
    finally:
        live.close()
    return [
        (
            name,
            f"{r.latency_p50 * 1e3:.3f} / {r.latency_p99 * 1e3:.3f}",
            "ms",
            f"a Foxglove client subscribed to every channel ({client.received} messages "
            f"received, {live.dropped} dropped at the queue); without: "
            f"{without.latency_p50 * 1e3:.3f} / {without.latency_p99 * 1e3:.3f} ms",
        )
    ]


def scale_rows(
    config: Config,
    mission: Mission,
    sizes: Mapping[str, float],
    say: Callable[[str], None],
    aims: list[Aim] | None = None,
) -> list[tuple[str, str, str, str]]:
    """The compiled plant's compile time, the Tognon simulation, the Monte Carlo sweep and
    the peak memory and log size of longer simulations (`groundstation.bench.scale`), with
    their aims (appended to `aims`)."""
    from groundstation.bench import scale

    aims = [] if aims is None else aims
    rows = []
    say("plant kernels: compile time ...")
    k = scale.kernel_compile_time(cold=bool(sizes.get("compile", 1)))
    cold = "--" if math.isnan(k["cold"]) else f"{k['cold']:.2f}"
    rows.append(
        (
            "plant kernels: first run / cached",
            f"{cold} / {k['cached']:.2f}",
            "s",
            "the first 0.05 s simulation in a new process: numba compiles the kernels and "
            "caches them on disk / later runs load them"
            + (" (the compile: the full bench)" if cold == "--" else ""),
        )
    )
    say("Tognon simulation ...")
    tognon_s = float(sizes.get("tognon", 5.0))
    tg = scale.tognon_speed(tognon_s)
    aims.append(Aim(f"Tognon simulation, {tognon_s:g} s", tg["rtf"], "x", ">=", 100.0))
    rows.append(
        (
            "Tognon simulation RTF",
            f"{tg['rtf']:.0f}",
            "x real time",
            f"elastic plant (configs/{scale.TOGNON_CONFIG}), no log, {tognon_s:g} s "
            f"({tg['rtf_cpu']:.0f}x by this process's CPU time) (aim: >= 100x)",
        )
    )
    runs = int(sizes.get("mc_runs", 2))
    workers = min(2, os.cpu_count() or 1, runs)
    say("Monte Carlo ...")
    mc = scale.monte_carlo_cost(config, mission, runs, workers)
    aims.append(Aim("Monte Carlo, 1000 runs (from a sample)", mc["for_1000"], "s", "<", 180.0))
    rows.append(
        (
            "Monte Carlo, 1000 runs (from a sample)",
            f"{mc['for_1000']:.0f}",
            "s",
            f"start-up {mc['startup']:.1f} s + 1000 x {mc['per_run']:.3f} s / "
            f"{mc['workers']:.0f} processes; from {runs} runs of the {mission.duration:g} s "
            f"mission in {mc['wall']:.1f} s; by the runs' CPU time {mc['for_1000_cpu']:.0f} s "
            "(aim: < 180 s on 2 cores)",
        )
    )
    rows.append(
        (
            "  Monte Carlo per run: setup + flight",
            f"{1e3 * mc['setup']:.0f} + {1e3 * mc['flight']:.0f}",
            "ms",
            f"setup: draw, linear certificate, assembly; flight: {mc['ticks']:.0f} ticks x "
            f"{mc['tick_us']:.1f} us (1000 runs in 180 s on 2 cores: setup + flight "
            "< 0.35 s per run)",
        )
    )
    say("memory and log size of longer simulations ...")
    short, long = float(sizes.get("mem", 120.0)), float(sizes.get("mem_long", 240.0))
    fp = scale.sim_footprint(config, mission, (short, long))
    how = "measured" if long == 1800.0 else "extended linearly to 1800 s"
    aims.append(Aim("30-min sim peak RSS over a 2-min one", fp["rss_growth"], "MB", "<", 20.0))
    aims.append(Aim("30-min sim log", fp["log_at"], "MB", "<", 200.0))
    span = f"fresh processes flying {short:g} s and {long:g} s with the log"
    rows.append(
        (
            "sim peak RSS growth",
            f"{fp['rss_per_min']:.2f}",
            "MB/min",
            f"{span}: peak RSS {fp['rss_short']:.1f} / {fp['rss_long']:.1f} MB; "
            f"{fp['rss_growth']:.1f} MB more at 30 min than at 2 min ({how}) (aim: < 20 MB)",
        )
    )
    rows.append(
        (
            "sim log size, 30 min",
            f"{fp['log_at']:.0f}",
            "MB",
            f"{span}: {fp['log_short']:.1f} / {fp['log_long']:.1f} MB ({how}) (aim: < 200 MB)",
        )
    )
    return rows
