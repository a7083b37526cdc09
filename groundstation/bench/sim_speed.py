"""How fast the fast simulation runs, and where a tick's time goes (`groundstation bench`).

`measure_sim` flies the mission three times through `groundstation.sim.rigid`'s own assembly:
without a log and with one (plain, for the real-time factors `groundstation sim` sees), then
with the log and every stage wrapped in a timer (for the per-stage split). Stages:

- world: `SimMocapSource` (advancing the plant to each frame, truth, noise, `PoseFrame`)
  and `SimVehicleLinks.send` (the RC override into the world's STABILIZE model);
- estimator, setpoints, controller (the law, including the set-point's rate), actuation;
- recorder: every `write_*` call, the truth tap and closing the file;
- history: `groundstation.sim.rigid`'s per-tick summary bookkeeping;
- loop: what is left of the tick (the loop's own glue), after the timers' own cost.

Numbers are wall time on this machine, reported, never asserted.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from groundstation.bench.table import Aim, Row
from groundstation.config import Config, Mission
from groundstation.sim.rigid import assemble_simulation, run_assembled

__all__ = ["STAGES", "format_measurement", "measure_sim", "sim_rows"]

STAGES = (
    "world",
    "estimator",
    "setpoints",
    "controller",
    "actuation",
    "recorder",
    "history",
    "loop",
)


_RECORDER_METHODS = (
    "write_tick",
    "write_frame",
    "write_truth",
    "write_rc",
    "write_control",
    "write_json",
    "write_scene",
)


class _Timers:
    """Accumulated wall time (s) and call counts per stage."""

    def __init__(self) -> None:
        self.total = dict.fromkeys(STAGES, 0.0)
        self.calls = dict.fromkeys(STAGES, 0)

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        total, calls, clock = self.total, self.calls, time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                total[stage] += clock() - t0
                calls[stage] += 1

        return timed


class _Proxy:
    """An object whose public methods are timed into one stage (others pass through)."""

    def __init__(self, inner: Any, stage: str, timers: _Timers, methods: tuple[str, ...]) -> None:
        self._inner = inner
        for name in methods:
            setattr(self, name, timers.wrap(stage, getattr(inner, name)))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _TimedSource:
    """The mocap source with each `next()` (the world's advance and capture) timed."""

    def __init__(self, inner: Any, timers: _Timers) -> None:
        self._inner = inner
        self._timers = timers

    def frames(self) -> Iterator[Any]:
        it = self._inner.frames()
        total, calls, clock = self._timers.total, self._timers.calls, time.perf_counter
        while True:
            t0 = clock()
            try:
                frame = next(it)
            except StopIteration:
                total["world"] += clock() - t0
                return
            total["world"] += clock() - t0
            calls["world"] += 1
            yield frame

    def close(self) -> None:
        self._inner.close()


def _timer_cost(repeat: int = 20000) -> float:
    """s of one timed call of a no-op, beyond the no-op itself (subtracted from `loop`)."""
    timers = _Timers()
    noop = timers.wrap("loop", lambda: None)
    plain = lambda: None  # noqa: E731
    t0 = time.perf_counter()
    for _ in range(repeat):
        noop()
    t1 = time.perf_counter()
    for _ in range(repeat):
        plain()
    t2 = time.perf_counter()
    return max((t1 - t0) - (t2 - t1), 0.0) / repeat


def _instrumented(config: Config, mission: Mission, log: Path | None, duration: float) -> dict:
    a = assemble_simulation(config, mission, log, duration)
    timers = _Timers()
    loop = a.loop
    loop.source = _TimedSource(loop.source, timers)
    loop.sink = _Proxy(loop.sink, "world", timers, ("send",))
    loop.estimator = _Proxy(loop.estimator, "estimator", timers, ("step",))
    loop.controller = _Proxy(loop.controller, "controller", timers, ("step",))
    loop.actuation = _Proxy(loop.actuation, "actuation", timers, ("command",))
    loop.setpoints = timers.wrap("setpoints", loop.setpoints)
    rec: Any = None
    if loop.recorder is not None:
        rec = loop.recorder
        methods = tuple(m for m in _RECORDER_METHODS if hasattr(rec, m))
        loop.recorder = _Proxy(rec, "recorder", timers, methods)
        if loop.truth is not None:
            loop.truth = timers.wrap("recorder", loop.truth)
    loop.observers = tuple(timers.wrap("history", obs) for obs in loop.observers)
    t0 = time.perf_counter()
    try:
        result = loop.run()
    finally:
        a.source.close()
        if rec is not None:
            timers.wrap("recorder", rec.close)()
    wall = time.perf_counter() - t0
    n_calls = sum(timers.calls.values())
    stages = sum(v for k, v in timers.total.items() if k != "loop")
    timers.total["loop"] = max(wall - stages - n_calls * _timer_cost(), 0.0)
    ticks = max(result.ticks, 1)
    return {
        "ticks": result.ticks,
        "wall": wall,
        "us_per_tick": {k: 1e6 * v / ticks for k, v in timers.total.items()},
    }


def measure_sim(
    config: Config,
    mission: Mission,
    duration: float | None = None,
    split_duration: float | None = None,
) -> dict:
    """Real-time factors of the fast simulation without and with the MCAP log, and the
    per-stage split of a tick (µs) from an instrumented run with the log.

    Returns {"duration": s, "ticks": n, "rtf_nolog": x, "rtf_log": x, "wall_nolog": s,
    "wall_log": s, "cpu_nolog": s, "cpu_log": s (process CPU time, which a busy machine
    inflates less than wall time), "us_per_tick": {stage: µs}, "instrumented_wall": s,
    "split_duration": s};
    stages in `STAGES`.
    duration: simulated s (default: the mission's); split_duration: of the instrumented run
    (default: duration).
    """
    duration = mission.duration if duration is None else float(duration)
    split_duration = duration if split_duration is None else float(split_duration)
    # imports and the compiled kernels' loading outside the timings (a fresh process's cost)
    run_assembled(assemble_simulation(config, mission, None, 0.05), mission, False)
    with tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp:
        cpu0 = time.process_time()
        nolog = run_assembled(assemble_simulation(config, mission, None, duration), mission, False)
        cpu1 = time.process_time()
        log = Path(tmp) / "bench.mcap"
        withlog = run_assembled(assemble_simulation(config, mission, log, duration), mission, False)
        cpu2 = time.process_time()
        log.unlink()
        split = _instrumented(config, mission, Path(tmp) / "split.mcap", split_duration)
    return {
        "duration": duration,
        "ticks": nolog.ticks,
        "rtf_nolog": nolog.real_time_factor,
        "rtf_log": withlog.real_time_factor,
        "wall_nolog": nolog.wall_time,
        "wall_log": withlog.wall_time,
        "cpu_nolog": cpu1 - cpu0,
        "cpu_log": cpu2 - cpu1,
        "us_per_tick": split["us_per_tick"],
        "instrumented_wall": split["wall"],
        "split_duration": split_duration,
    }


def format_measurement(m: dict) -> str:
    """The table `groundstation bench` and tests/benchmarks/bench_sim.py print."""
    ticks = max(m["ticks"], 1)
    lines = [
        f"fast simulation, {m['duration']:.0f} s simulated, {m['ticks']} ticks",
        f"  without log: {m['wall_nolog']:7.2f} s wall  RTF {m['rtf_nolog']:7.1f}x  "
        f"{1e6 * m['wall_nolog'] / ticks:7.1f} us/tick  (CPU {m['cpu_nolog']:.2f} s)",
        f"  with log:    {m['wall_log']:7.2f} s wall  RTF {m['rtf_log']:7.1f}x  "
        f"{1e6 * m['wall_log'] / ticks:7.1f} us/tick  (CPU {m['cpu_log']:.2f} s)",
        f"  per stage (instrumented run with log, {m['split_duration']:.0f} s), us per tick:",
    ]
    us = m["us_per_tick"]
    total = sum(us.values())
    for stage in STAGES:
        share = 100.0 * us[stage] / total if total > 0 else 0.0
        lines.append(f"    {stage:<11s} {us[stage]:8.1f}  {share:5.1f} %")
    lines.append(f"    {'total':<11s} {total:8.1f}")
    return "\n".join(lines)


def sim_rows(
    config: Config,
    mission: Mission,
    duration: float | None,
    split_duration: float,
    aims: list[Aim],
) -> list[Row]:
    """The fast simulation's real-time factors over `duration` s (None: the whole mission,
    as the aims mean) and the per-stage split over `split_duration` s."""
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
