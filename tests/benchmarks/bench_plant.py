"""Plant speed: simulated seconds per wall second (reported, never asserted).

Run: ``python tests/benchmarks/bench_plant.py`` or ``pytest tests/benchmarks/bench_plant.py -s``.
Reports 120 s of `World.advance` with hover commands at 100 Hz (step 10 ms and 5 ms), the same
through `SimMocapSource` (truth + noise + PoseFrame, latency on and off the frame grid), the
world's side of the fast simulation's tick (the paper experiment's ticks replayed: CPU µs per
tick of `SimMocapSource.frames` + `SimVehicleLinks.send`, and of the sim's history observer),
and the step-size error against a 0.25 ms reference.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from groundstation.config import load_config, load_mission
from groundstation.sim.rigid import assemble_simulation, run_assembled
from sitl.model.arducopter import BatteryParams, default_arducopter_params
from sitl.model.rigid import RigidParams
from sitl.world.lockstep import SimMocapSource, SimVehicleLinks
from sitl.world.rigid_world import World, WorldParams

HOVER = (1500, 1500, 1500, 1500) + (65535,) * 14
P_STAR = np.array([0.0, 0.0, 0.4])
N_STAR = np.array([0.0, 1.0, 0.0])


def _params(step: float) -> WorldParams:
    vehicle = default_arducopter_params(thrust_max=32.0, hover_throttle=0.5)
    return WorldParams(
        rigid=RigidParams(9.81, 0.33, 0.33 * 4.0 / 12.0, (1.442, 1.442), (1.4, 1.4), (1.0, -1.0)),
        vehicles=(vehicle, vehicle),
        battery=BatteryParams(0.02, 12.6, 10.5, 15.0),
        attitude_gain=8.0,
        headings=(0.0, 0.0),
        step=step,
    )


def bench_advance(step: float, duration: float = 120.0, varying: bool = False) -> float:
    """Simulated s per wall s of World.advance at 100 Hz with hover RC commands (varying:
    sticks that change every frame, so no RC decoding is reused, as in closed loop)."""
    world = World.airborne(_params(step), P_STAR, N_STAR)
    n = round(duration * 100)
    cmds = [HOVER] * n
    if varying:
        cmds = [
            (1485 + (k * 7) % 31, 1486 + (k * 11) % 29, 1489 + (k * 13) % 23, 1500, *HOVER[4:])
            for k in range(n)
        ]
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        world.set_rc(0, cmds[k - 1])
        world.set_rc(1, cmds[k - 1])
        world.advance(k * 0.01)
    return duration / (time.perf_counter() - t0)


def bench_mocap(step: float, latency: float, duration: float = 120.0) -> float:
    """The same through SimMocapSource (truth, noise, PoseFrame) at 100 Hz."""
    world = World.airborne(_params(step), P_STAR, N_STAR)
    src = SimMocapSource(world, 100.0, duration, latency, 0.0005, 0.002, np.random.default_rng(0))
    t0 = time.perf_counter()
    for _ in src.frames():
        world.set_rc(0, HOVER)
        world.set_rc(1, HOVER)
    return duration / (time.perf_counter() - t0)


def record_ticks(duration: float = 120.0) -> list:
    """The ticks of one fast simulation of the paper experiment (no log)."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    a = assemble_simulation(config, mission, None, duration)
    ticks: list = []
    a.loop.observers = (*a.loop.observers, ticks.append)
    run_assembled(a, mission, False)
    return ticks


def bench_world_side(ticks: list, history: bool, duration: float = 120.0) -> float:
    """CPU µs per tick of the world's side of the fast simulation: the recorded ticks'
    commands replayed through `SimMocapSource.frames` and `SimVehicleLinks.send` (the same
    world, frames and noise as the closed loop), plus the sim's history observer on each
    recorded tick if `history`."""
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    a = assemble_simulation(config, mission, None, duration)
    send = SimVehicleLinks(a.world).send
    observe = a.history if history else None
    it = iter(ticks)
    t0 = time.process_time()
    for _frame in a.source.frames():
        tick = next(it)
        send(tick.commands)
        if observe is not None:
            observe(tick)
    return 1e6 * (time.process_time() - t0) / len(ticks)


def step_errors(duration: float = 10.0) -> dict[float, float]:
    """Max position error (m) after `duration` s of open-loop varying sticks, per step."""

    def run(step: float):
        world = World.airborne(_params(step), P_STAR, N_STAR)
        for k in range(1, round(duration * 100) + 1):
            t = k * 0.01
            c1 = (1500 + round(80 * math.sin(1.1 * t)), 1500, 1500, 1500, *HOVER[4:])
            c2 = (1500, 1500 + round(80 * math.sin(0.8 * t)), 1500, 1500, *HOVER[4:])
            world.set_rc(0, c1)
            world.set_rc(1, c2)
            world.advance(t)
        return world.state

    ref = run(0.00025)
    out = {}
    for h in (0.001, 0.0025, 0.005, 0.01):
        s = run(h)
        out[h] = float(max(np.abs(ref.p - s.p).max(), np.abs(ref.p_uav - s.p_uav).max()))
    return out


def report(repeat: int = 3) -> None:
    """Print the best of `repeat` runs of each (the machine may be shared)."""
    for step in (0.01, 0.005):
        r = max(bench_advance(step) for _ in range(repeat))
        print(f"World.advance, step {step * 1e3:.0f} ms: {r:7.0f} x real time")
        r = max(bench_advance(step, varying=True) for _ in range(repeat))
        print(f"World.advance, step {step * 1e3:.0f} ms, changing sticks: {r:7.0f} x real time")
    for step, lat in ((0.01, 0.02), (0.01, 0.015), (0.005, 0.02)):
        r = max(bench_mocap(step, lat) for _ in range(repeat))
        print(
            f"SimMocapSource, step {step * 1e3:.0f} ms, latency {lat * 1e3:.0f} ms: "
            f"{r:7.0f} x real time"
        )
    ticks = record_ticks()
    world = min(bench_world_side(ticks, False) for _ in range(repeat))
    both = min(bench_world_side(ticks, True) for _ in range(repeat))
    print(f"fast sim, world side (frames + send), CPU: {world:6.2f} us/tick")
    print(f"fast sim, history observer, CPU:          {both - world:6.2f} us/tick")
    for h, e in step_errors().items():
        print(f"step {h * 1e3:5.2f} ms: max position error after 10 s {e:.2e} m")


@pytest.mark.benchmark
def test_report_plant_speed():
    report()


if __name__ == "__main__":
    report()
