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
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from groundstation.bench.loop_wire import measure_loop_wire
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


def _timed_stages(loop: Loop, timer: _Timed) -> Loop:
    """`loop` (the flight's, as it will run) with each stage of its tick timed."""
    loop.supervisor.decide = timer.wrap("supervisor", loop.supervisor.decide)  # type: ignore[union-attr]
    return replace(
        loop,
        setpoints=timer.wrap("setpoint", loop.setpoints),
        estimator=_Stage(loop.estimator, "step", timer.wrap("estimator", loop.estimator.step)),
        controller=_Stage(loop.controller, "step", timer.wrap("law", loop.controller.step)),
        actuation=_Stage(
            loop.actuation, "command", timer.wrap("actuation", loop.actuation.command)
        ),
    )


def stage_row(config: Config, mission: Mission, rate: float, duration: float) -> str:
    """One rate: item 1's compute p50 and each stage's p50 (us; the first fifth not counted)."""
    timer = _Timed()
    r = measure_loop_wire(
        config, mission, rate, duration, instrument=lambda loop: _timed_stages(loop, timer)
    )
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
