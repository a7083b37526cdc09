"""Recorder cost per loop tick, and log read / replay speed. Reports numbers only.

Run: ``pytest tests/benchmarks/bench_recorder.py -s -m benchmark`` (or run the file).
A tick writes what the loop writes, in its one `write_tick` call: 3 mocap poses + the frame
side message, 3 truth poses, 2 RC commands, /control/state, /loop/tick, and /scene + /tf at
20 Hz (12 messages, 100 Hz), with each writer (inline, thread, process: the caller's CPU,
this process's, the writer process's). Then the log size of a sim log's messages per chunk
size and zstd level.
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from groundstation.logs.read import read_messages
from groundstation.logs.recorder import Recorder
from groundstation.loop import Decision, Tick
from mocap.mcap_source import McapPoseSource, iter_raw
from tests.support import recorder_synth as syn

NO_WORD = Decision()  # the supervisor's usual word: integrate, the actuation's commands

TICKS = 3000


def _inputs(ticks: int) -> list[tuple]:
    return [
        (
            syn.loop_time(k),
            syn.frame(k),
            syn.truth(k),
            syn.rc(k),
            syn.state(k),
            syn.setpoint(k),
            syn.output(k),
            syn.latency(k),
        )
        for k in range(ticks)
    ]


def recorder_cost(path: Path, writer: str, ticks: int = TICKS) -> dict[str, float]:
    """Per tick (inputs prebuilt), in us: the caller's CPU in the Recorder calls (its thread),
    this process's CPU and a writer process's CPU (close included), and the wall time."""
    data = _inputs(ticks)
    rec = Recorder(path, writer=writer)
    rec.write_config(0.0, syn.CONFIG)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu0, caller0, wall0 = time.process_time(), time.thread_time(), time.perf_counter()
    next_scene = 0.0
    for t, frame, truth, rcs, x, sp, out, lat in data:  # the loop's one call per tick
        scene = t >= next_scene
        if scene:
            next_scene = t + 0.05
        tick = Tick(t, frame, x, sp, out, tuple(rcs), NO_WORD, lat, lat > 0.005)
        rec.write_tick(tick, truth=lambda p=truth: p, scene=scene)
    caller = time.thread_time() - caller0
    rec.close()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    child = after.ru_utime + after.ru_stime - children.ru_utime - children.ru_stime
    return {
        "caller": 1e6 * caller / ticks,
        "process CPU": 1e6 * cpu / ticks,
        "writer process CPU": 1e6 * child / ticks,
        "wall": 1e6 * wall / ticks,
    }


def sizes(log: Path, flush_period: float = 1.0) -> list[tuple[int, int, float, float]]:
    """(chunk size, zstd level, B/tick, us/tick of writing) of `log`'s messages re-written
    with each chunk size and level (chunks also end every `flush_period` of log time)."""
    from groundstation.logs.mcap_writer import McapWriter

    messages = list(iter_raw(log))
    ticks = sum(1 for m in messages if m.topic == "/mocap/frame")
    out = []
    for chunk in (65536, 262144, 1 << 20):
        for level in (1, 2, 3):
            with tempfile.TemporaryFile() as f:
                w = McapWriter(f, chunk_size=chunk, compression="zstd", zstd_level=level)
                w.start("", "bench")
                sid = w.register_schema("s", "jsonschema", b"{}")
                cids: dict[str, int] = {}
                flush_ns, next_flush = round(flush_period * 1e9), 0
                t0 = time.process_time()
                for m in messages:
                    cid = cids.get(m.topic)
                    if cid is None:
                        cid = cids[m.topic] = w.register_channel(m.topic, "json", sid)
                    w.add_message(cid, m.log_time, m.data, m.publish_time, m.sequence)
                    if m.log_time >= next_flush:
                        w.flush()
                        next_flush = m.log_time + flush_ns
                w.finish()
                cost = time.process_time() - t0
                out.append((chunk, level, f.tell() / ticks, 1e6 * cost / ticks))
    return out


def read_speed(path: Path) -> dict[str, float]:
    """Seconds of log per second of wall time: every message decoded; mocap replay frames."""
    duration = syn.loop_time(TICKS - 1)
    a = time.perf_counter()
    n = sum(1 for _ in read_messages(path))
    b = time.perf_counter()
    frames = sum(1 for _ in McapPoseSource(path, syn.BODIES).frames())
    c = time.perf_counter()
    assert frames == TICKS and n > 10 * TICKS
    return {
        "read all (x real time)": duration / (b - a),
        "replay frames (x real time)": duration / (c - b),
    }


def sim_log(path: Path, duration: float = 30.0) -> Path:
    """A `duration` s `groundstation sim` log of the paper experiment (default config)."""
    from groundstation.config import load_config, load_mission
    from groundstation.sim.rigid import run_simulation

    config = load_config(None, [])
    run_simulation(config, load_mission(config.mission_path()), path, duration=duration)
    return path


@pytest.mark.benchmark
def test_bench_recorder(tmp_path: Path) -> None:
    for writer in ("inline", "thread", "process"):
        best = min(
            (recorder_cost(tmp_path / f"bench_{writer}.mcap", writer) for _ in range(3)),
            key=lambda c: c["caller"],
        )
        print(f"\nrecorder {writer:7s}: " + ", ".join(f"{k} {v:.1f} us" for k, v in best.items()))
    size = (tmp_path / "bench_inline.mcap").stat().st_size
    print(f"synthetic log {size / 1e6:.2f} MB for {TICKS / 100:.0f} s ({size / TICKS:.0f} B/tick)")
    for k, v in read_speed(tmp_path / "bench_inline.mcap").items():
        print(f"{k}: {v:.0f}")
    log = sim_log(tmp_path / "sim.mcap")
    ticks = sum(1 for _ in iter_raw(log, ["/mocap/frame"]))
    print(f"sim log (today's recorder): {log.stat().st_size / ticks:.0f} B/tick")
    for chunk, level, per_tick, us in sizes(log):
        print(f"chunk {chunk:8d} B, zstd level {level}: {per_tick:6.0f} B/tick, {us:5.1f} us/tick")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as d:
        test_bench_recorder(Path(d))
