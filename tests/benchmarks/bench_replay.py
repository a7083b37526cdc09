"""Replay speed (`groundstation replay`) as a multiple of real time (reported, never asserted).

Run: ``python tests/benchmarks/bench_replay.py [seconds] [repeat]`` or
``pytest tests/benchmarks/bench_replay.py -s``. Simulates the paper experiment (120 s by
default) to a log, then reports the best of `repeat` (3) of: reading the frames alone
(`McapPoseSource`), the loop without a log (estimator, law, actuation), and the whole replay
(`replay_log`: the loop, the copy of the original and the new log), and the replay without
the copy and the control state (`commands_only=True`), with us per tick of wall time and of
CPU time (this process's `process_time`; the writer process's from `getrusage` of the
children), as the machine may be shared.
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from groundstation.config import load_config, load_mission
from groundstation.logs.replay import replay_log
from groundstation.loop import Loop
from groundstation.pipeline import build_pipeline
from groundstation.sim.rigid import run_simulation
from mocap.mcap_source import McapPoseSource


class _NoSink:
    def send(self, commands) -> None:
        pass


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(run: Callable[[], object]) -> tuple[float, float, float]:
    """(wall, own CPU, children's CPU) s of `run()`."""
    w0, c0, k0 = time.perf_counter(), time.process_time(), _children_cpu()
    run()
    return time.perf_counter() - w0, time.process_time() - c0, _children_cpu() - k0


def _read(log: Path) -> None:
    for _ in McapPoseSource(log, ("bar", "uav1", "uav2")).frames():
        pass


def _loop(log: Path, config, mission) -> Callable[[], object]:
    pipe = build_pipeline(config, mission)
    loop = Loop(
        source=McapPoseSource(log, pipe.estimator.body_names),
        estimator=pipe.estimator,
        controller=pipe.controller,
        actuation=pipe.actuation,
        sink=_NoSink(),
        setpoints=pipe.setpoints,
    )
    return loop.run


def report(duration: float = 120.0, repeat: int = 3) -> None:
    """Print replay speeds of a `duration` s sim log of the paper experiment."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "sim.mcap"
        sim = run_simulation(config, mission, log, duration=duration)
        ticks = sim.ticks
        print(f"log: {duration:.0f} s, {ticks} ticks, {log.stat().st_size / 1e6:.1f} MB")
        out = Path(tmp) / "r.mcap"
        # (name, what builds the run timed: the loop's pipeline is built untimed)
        parts: list[tuple[str, Callable[[], Callable[[], object]]]] = [
            ("read frames (McapPoseSource)", lambda: lambda: _read(log)),
            ("loop, no log", lambda: _loop(log, config, mission)),
            (
                "replay_log (loop, copy, new log)",
                lambda: lambda: replay_log(log, out=out, progress=False),
            ),
            (
                "replay_log, commands_only=True",
                lambda: lambda: replay_log(log, out=out, progress=False, commands_only=True),
            ),
        ]
        print(f"{'':36s} {'x real time':>11s}  {'wall':>6s}  {'CPU':>6s}  {'writer':>6s} us/tick")
        for name, make in parts:
            times = [_timed(make()) for _ in range(repeat)]
            wall, cpu, child = (min(t[i] for t in times) for i in range(3))
            print(
                f"{name:36s} {duration / wall:11.1f}  {1e6 * wall / ticks:6.0f}  "
                f"{1e6 * cpu / ticks:6.0f}  {1e6 * child / ticks:6.0f}"
            )
        result = replay_log(log, out=out, progress=False)
        print(f"replay identical to the recording: {result.identical}")


@pytest.mark.benchmark
def test_report_replay_speed():
    report()


if __name__ == "__main__":
    report(
        float(sys.argv[1]) if len(sys.argv) > 1 else 120.0,
        int(sys.argv[2]) if len(sys.argv) > 2 else 3,
    )
