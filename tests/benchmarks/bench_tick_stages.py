"""The flight tick's compute per stage over loopback: p50 of the estimator, the set-point,
the supervisor, the law and the actuation inside the ticks of `measure_loop_wire` (item 1
of `groundstation bench`) at 100, 200 and 500 Hz (reported, never asserted).

Each stage is timed by a thin wrapper (about 1 us of its own per stage), so the stages'
sum sits a little above item 1's compute. At 100 Hz a tick starts cold after a 10 ms wait
(caches evicted by the simulator child, the mocap and recorder threads): a stage costs
several times its warm cost, and fewer calls, objects and attribute chases is what pays.
Run: ``python tests/benchmarks/bench_tick_stages.py [seconds] [rate ...]`` or
``pytest tests/benchmarks/bench_tick_stages.py -s -m benchmark``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import groundstation.pipeline as pipeline
from groundstation.bench.measure import measure_loop_wire
from groundstation.config import Config, Mission, load_config, load_mission
from groundstation.loop import Loop


class _Timed:
    """Times `name`d stages: `wrap` returns the callable timed into `times[name]`."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {}

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        record = self.times.setdefault(name, []).append
        clock = time.perf_counter

        def timed(*args: Any) -> Any:
            t0 = clock()
            out = fn(*args)
            record(clock() - t0)
            return out

        return timed


class _Stage:
    """A pipeline part with its per-tick method (`method`) timed."""

    def __init__(self, inner: Any, method: str, timed: Callable[..., Any]) -> None:
        self.inner = inner
        setattr(self, method, timed)

    def initial_state(self) -> Any:
        return self.inner.initial_state()


class _TimedPipeline:
    """`Pipeline` whose `loop` times each stage of the tick."""

    def __init__(self, pipe: Any, timer: _Timed) -> None:
        self.pipe, self.timer = pipe, timer
        self.setpoints = pipe.setpoints

    def loop(self, source: Any, sink: Any, **ends: Any) -> Loop:
        t, p = self.timer, self.pipe
        ends.setdefault("setpoints", t.wrap("setpoint", p.setpoints))
        sup = ends["supervisor"]
        sup.decide = t.wrap("supervisor", sup.decide)
        return Loop(
            source=source,
            estimator=_Stage(p.estimator, "step", t.wrap("estimator", p.estimator.step)),
            controller=_Stage(p.controller, "step", t.wrap("law", p.controller.step)),
            actuation=_Stage(p.actuation, "command", t.wrap("actuation", p.actuation.command)),
            sink=sink,
            **ends,
        )


def stage_row(config: Config, mission: Mission, rate: float, duration: float) -> str:
    """One rate: item 1's compute p50 and each stage's p50 (us; the first fifth not counted)."""
    timer = _Timed()
    build = pipeline.build_pipeline
    pipeline.build_pipeline = lambda c, m: _TimedPipeline(build(c, m), timer)  # type: ignore[assignment]
    try:
        r = measure_loop_wire(config, mission, rate, duration)
    finally:
        pipeline.build_pipeline = build
    p50 = {k: float(np.median(v[len(v) // 5 :])) * 1e6 for k, v in timer.times.items() if v}
    stages = ", ".join(f"{k} {v:.1f}" for k, v in p50.items())
    return (
        f"{rate:.0f} Hz: compute p50 {r.compute_p50 * 1e6:.0f} us ({r.ticks} ticks); "
        f"stages p50 (us): {stages}; sum {sum(p50.values()):.0f}"
    )


def report(duration: float = 3.0, rates: tuple[float, ...] = (100, 200, 500)) -> str:
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    return "\n".join(stage_row(config, mission, rate, duration) for rate in rates)


@pytest.mark.benchmark
def test_bench_tick_stages(capsys: pytest.CaptureFixture[str]) -> None:
    text = report()
    with capsys.disabled():
        print("\n" + text)


if __name__ == "__main__":
    args = sys.argv[1:]
    rates = tuple(float(a) for a in args[1:]) or (100, 200, 500)
    print(report(float(args[0]) if args else 3.0, rates))
