"""`groundstation bench`: what the log costs. The recorder per tick (the loop's writes of
real ticks, for each writer, plain and threaded) and the replay's speed (`replay_log` of a
sim log, and whether it recomputes every command exactly)."""

from __future__ import annotations

import functools
import tempfile
import time
from pathlib import Path
from typing import Any

from groundstation.bench.table import Aim, Row
from groundstation.config import Config, Mission, to_plain, with_overrides

__all__ = ["recorder_cost", "recorder_rows", "replay_rows", "replay_speed"]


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


def replay_rows(config: Config, mission: Mission, duration: float, aims: list[Aim]) -> list[Row]:
    """The replay speed of a `duration` s sim log (its aim appended to `aims`)."""
    rp = replay_speed(config, mission, duration)
    aims.append(Aim(f"replay speed, {duration:g} s log", rp["speed"], "x", ">=", 200.0))
    return [
        (
            "replay speed",
            f"{rp['speed']:.0f}",
            "x real time",
            f"replay_log of a {duration:g} s sim log, opening it included "
            f"({rp['us_per_tick']:.0f} us/tick; "
            f"commands identical: {'yes' if rp['identical'] else 'NO'}; aim: >= 200x)",
        )
    ]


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
            rec.write_tick(tick, truth=functools.partial(dict, truth))
            rec.write_scene(tick.t, tick.state, tick.setpoint)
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


def recorder_rows(config: Config, mission: Mission, duration: float, aims: list[Aim]) -> list[Row]:
    """The recorder per tick for each writer over `duration` s of simulated ticks, and the
    log size of 30 minutes (the caller's CPU aim appended to `aims`)."""
    rows: list[Row] = []
    for writer, threaded in (
        ("inline", False),
        ("thread", True),
        ("process", False),
        ("process", True),
    ):
        rc = recorder_cost(config, mission, duration, threaded, writer)
        default = writer == "process" and not threaded  # the default writer of sim and replay
        if (
            default
        ):  # judged on the caller's CPU time (wall time on a shared machine is mostly others')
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
                f"tick); {_writer_note(writer, threaded, rc)}; this process's CPU "
                f"{rc['cpu_us']:.0f} us/tick; {rc['bytes_per_tick']:.0f} B/tick"
                + (" (aim: < 50 us of the caller's CPU)" if default else ""),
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
    return rows


def _writer_note(writer: str, threaded: bool, rc: dict[str, float]) -> str:
    """What the caller's time of `writer` holds."""
    if writer == "inline":
        return "encoding and writing in the call"
    if writer == "thread":
        return "the caller's share, encoding on a thread (holding the GIL)"
    share = "a thread takes the numbers out" if threaded else "it takes the numbers out"
    return (
        f"the caller's share ({share}), encoding in a writer process ({rc['writer_us']:.0f} "
        f"us/tick of CPU there, its throughput beside the caller's; + "
        f"{rc['writer_start_ms']:.0f} ms to start and finish it)"
    )
