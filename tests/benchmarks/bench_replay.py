"""Replay speed (`groundstation replay`) as a multiple of real time (reported, never asserted).

Run: ``python tests/benchmarks/bench_replay.py [seconds]`` or
``pytest tests/benchmarks/bench_replay.py -s``. Simulates the paper experiment (120 s by
default) to a log, then reports the best of 3 of: reading the frames alone
(`McapPoseSource`), the loop without a log (estimator, law, actuation), and the whole replay
(`replay_log`: the loop, the copy of the original and the new log), and the replay without
the copy and the control state (`commands_only=True`), with us per tick.
"""

from __future__ import annotations

import sys
import tempfile
import time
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


def _read(log: Path) -> float:
    t0 = time.perf_counter()
    for _ in McapPoseSource(log, ("bar", "uav1", "uav2")).frames():
        pass
    return time.perf_counter() - t0


def _loop(log: Path, config, mission) -> float:
    pipe = build_pipeline(config, mission)
    loop = Loop(
        source=McapPoseSource(log, pipe.estimator.body_names),
        estimator=pipe.estimator,
        controller=pipe.controller,
        actuation=pipe.actuation,
        sink=_NoSink(),
        setpoints=pipe.setpoints,
    )
    t0 = time.perf_counter()
    loop.run()
    return time.perf_counter() - t0


def report(duration: float = 120.0, repeat: int = 3) -> None:
    """Print replay speeds of a `duration` s sim log of the paper experiment."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "sim.mcap"
        sim = run_simulation(config, mission, log, duration=duration)
        ticks = sim.ticks
        print(f"log: {duration:.0f} s, {ticks} ticks, {log.stat().st_size / 1e6:.1f} MB")
        rows = [
            ("read frames (McapPoseSource)", min(_read(log) for _ in range(repeat))),
            ("loop, no log", min(_loop(log, config, mission) for _ in range(repeat))),
        ]
        results = [replay_log(log, out=Path(tmp) / "r.mcap", progress=False) for _ in range(repeat)]
        best = min(results, key=lambda r: r.wall_time)
        rows.append(("replay_log (loop, copy, new log)", best.wall_time))
        lean = [
            replay_log(log, out=Path(tmp) / "r.mcap", progress=False, commands_only=True)
            for _ in range(repeat)
        ]
        rows.append(("replay_log, commands_only=True", min(r.wall_time for r in lean)))
        for name, wall in rows:
            print(
                f"{name:36s} {duration / wall:7.1f} x real time  {1e6 * wall / ticks:7.0f} us/tick"
            )
        print(f"replay identical to the recording: {best.identical}")


@pytest.mark.benchmark
def test_report_replay_speed():
    report()


if __name__ == "__main__":
    report(float(sys.argv[1]) if len(sys.argv) > 1 else 120.0)
