"""The flight tick's compute besides the law and actuation, per stage: the estimator, the
mission's set-point, the loop's own glue and the flight supervisor's `decide` (reported,
never asserted).

Inputs are real: the frames, states and set-points of the fast simulation of the paper
experiment (120 s, 12001 ticks, the packaged config); the supervisor decides on two
`MavlinkVehicleLink`s talking to ``python -m sitl --freeze`` on loopback, as in flight. Each
stage runs over every tick, the best of `repeat` passes, in CPU time (`time.process_time`:
the machine is shared). The loop's glue is `Loop.run` with ends that hand back the recorded
values (so it is the loop's own work plus five trivial calls), with one observer as the
fast simulation has (its summary bookkeeping).

Run: ``python tests/benchmarks/bench_estimator.py [seconds]`` or
``pytest tests/benchmarks/bench_estimator.py -s -m benchmark``.

Issue 14, on this 2-core machine shared with other jobs (load 2 to 7), CPU us per tick, best
of 5, the same session before -> after:

    estimator (Estimator.step)             22.3 -> 4.9   one compiled kernel, views as SystemState
    set-point, all ticks                    5.1 -> 0.95  settled 5.1 -> 0.83, moving 5.9 -> 2.8
    loop glue (Loop.run, trivial ends)      3.2 -> 2.5
    supervisor (FlightSupervisor.decide)   34.4 -> 12.0  of which both links' health 5.2 -> 2.5

The estimator's kernel compiles in about 2 s of CPU on a fresh numba cache (0.2 s to load it
from the cache after, plus 0.3 s for importing numba), when groundstation.control.estimator
is imported.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import pytest

from groundstation.config import load_config, load_mission
from groundstation.loop import Decision, Loop, Tick
from groundstation.pipeline import build_pipeline
from groundstation.sim.rigid import assemble_simulation, run_assembled


def _best(run: Callable[[], object], n: int, repeat: int) -> float:
    """us per item of the best of `repeat` runs of `run` over n items (CPU time)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        run()
        best = min(best, time.process_time() - t0)
    return best / n * 1e6 if n else float("nan")


def sim_ticks(duration: float) -> list[Tick]:
    """Every tick of the fast simulation of the paper experiment (no log)."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    assembly = assemble_simulation(config, mission, None, duration)
    ticks: list[Tick] = []
    assembly.loop.observers = (*assembly.loop.observers, ticks.append)
    run_assembled(assembly, mission, keep_history=False)
    return ticks


class _Replayed:
    """The loop's source, set-points, actuation and sink handing back one recorded run's
    values, tick by tick (`estimator` and `controller` likewise)."""

    def __init__(self, ticks: Sequence[Tick]) -> None:
        self.ticks = ticks
        self.tick = ticks[0]
        self.estimator = _Recorded(self, "state")
        self.controller = _Recorded(self, "output")

    def frames(self) -> Iterator[Any]:
        for tick in self.ticks:
            self.tick = tick
            yield tick.frame

    def close(self) -> None:
        pass

    def setpoint(self, t: float) -> Any:
        return self.tick.setpoint

    def command(self, t: float, force: np.ndarray, headings: np.ndarray) -> tuple:
        return self.tick.commands

    def send(self, commands: Sequence[Any]) -> None:
        pass


class _Recorded:
    """An estimator or controller whose `step` hands back the tick's recorded `field`."""

    def __init__(self, ends: _Replayed, field: str) -> None:
        self.ends, self.field = ends, field

    def initial_state(self) -> None:
        return None

    def step(self, state: Any, *args: Any) -> tuple[None, Any]:
        return None, getattr(self.ends.tick, self.field)


def loop_glue_cost(ticks: Sequence[Tick], repeat: int) -> float:
    """us per tick of `Loop.run` itself (see the module docstring)."""
    ends = _Replayed(ticks)

    def run() -> None:
        Loop(
            source=ends,
            estimator=ends.estimator,
            controller=ends.controller,
            actuation=ends,
            sink=ends,
            setpoints=ends.setpoint,
            observers=(lambda tick: None,),
        ).run()

    return _best(run, len(ticks), repeat)


def estimator_cost(ticks: Sequence[Tick], repeat: int) -> float:
    config = load_config(None, [])
    est = build_pipeline(config, load_mission(config.mission_path())).estimator
    frames = [(tick.frame, tick.t) for tick in ticks]

    def run() -> None:
        st = est.initial_state()
        step = est.step
        for frame, t in frames:
            st, _ = step(st, frame, t)

    return _best(run, len(frames), repeat)


def setpoint_costs(ticks: Sequence[Tick], repeat: int) -> tuple[float, float, float]:
    """us per call of the mission's set-point: over all ticks, settled ticks, moving ticks."""
    config = load_config(None, [])
    sp = build_pipeline(config, load_mission(config.mission_path())).setpoints
    ts = [tick.t for tick in ticks]
    moving = [t for t, tick in zip(ts, ticks, strict=True) if np.any(tick.setpoint.v != 0.0)]
    still = [t for t, tick in zip(ts, ticks, strict=True) if not np.any(tick.setpoint.v != 0.0)]

    def over(times: list[float]) -> float:
        def run() -> None:
            for t in times:
                sp(t)

        return _best(run, len(times), repeat)

    return over(ts), over(still), over(moving)


def supervisor_cost(ticks: Sequence[Tick], repeat: int) -> float:
    """us per `FlightSupervisor.decide` on the recorded ticks (state 'fly' throughout), its
    links to ``python -m sitl --freeze`` polled before each pass."""
    from groundstation.flight.failsafe import FailsafeMachine
    from groundstation.flight.links import MavlinkVehicleLink
    from groundstation.flight.setpoints import FlightSetpoints
    from groundstation.flight.supervisor import FlightSupervisor
    from groundstation.sim.sitl_process import LOOPBACK, SitlProcess

    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    with SitlProcess(config, ["--freeze"]) as sitl:
        links = [
            MavlinkVehicleLink(
                f"udpout:{LOOPBACK}:{sitl.ports.vehicles[v.name]}",
                v.sysid,
                gcs_sysid=config.gcs.sysid,
                clock=lambda: 0.0,  # every tick at the same age: a fresh link throughout
                name=v.name,
            )
            for v in config.vehicles
        ]
        try:
            for link in links:
                if not link.wait_heartbeat(10.0):
                    raise RuntimeError(f"{link.name}: no heartbeat in 10 s")
                link.request_streams()
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                for link in links:
                    link.poll()
                time.sleep(0.01)
            rows = [(tick.t, tick.frame, tick.state, tick.setpoint) for tick in ticks]

            def run() -> None:
                sup = FlightSupervisor(
                    FailsafeMachine(config.supervisor),
                    links,
                    FlightSetpoints(mission, config),
                    config,
                )
                decide = sup.decide
                for t, frame, x, sp in rows:
                    decision = decide(t, frame, x, sp)
                assert isinstance(decision, Decision) and sup.sup.state == "fly", sup.events

            return _best(run, len(rows), repeat)
        finally:
            for link in links:
                link.close()


def report(duration: float = 120.0, repeat: int = 5) -> str:
    ticks = sim_ticks(duration)
    n = len(ticks)
    rows = [("estimator (Estimator.step)", estimator_cost(ticks, repeat))]
    every, still, moving = setpoint_costs(ticks, repeat)
    rows += [
        ("set-point (MissionSetpoints), all ticks", every),
        ("  settled ticks", still),
        ("  moving ticks", moving),
        ("loop glue (Loop.run, trivial ends)", loop_glue_cost(ticks, repeat)),
        ("supervisor (FlightSupervisor.decide)", supervisor_cost(ticks, repeat)),
    ]
    width = max(len(name) for name, _ in rows)
    lines = [f"{n} ticks of the fast simulation, best of {repeat}, CPU time, us per tick"]
    lines += [f"{name:<{width}}  {us:7.2f}" for name, us in rows]
    return "\n".join(lines)


@pytest.mark.benchmark
def test_bench_estimator(capsys: pytest.CaptureFixture[str]) -> None:
    text = report(repeat=3)
    with capsys.disabled():
        print("\n" + text)


if __name__ == "__main__":
    print(report(float(sys.argv[1]) if len(sys.argv) > 1 else 120.0))
