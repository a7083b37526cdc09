"""The elastic (Tognon) simulation's speed and where its tick goes (reported, never asserted).

Run: ``python tests/benchmarks/bench_elastic.py`` (or with ``pytest -s``).
Reports, on configs/tognon_table1.yaml (elastic plant, admittance law, no log):

- one plant step (T (1)-(2), RK4 at 10 ms): the structured `elastic.step` (a wrapper over
  the kernels) against `elastic.step_flat`, split into its compiled RK4 and numpy's SVD
  projection of R_L;
- one tick of the admittance law: the array functions against `AdmittanceLaw.step`
  (the compiled `admittance_tick`);
- the whole simulation's real-time factor (min-of-3 wall and process CPU);
- the per-stage split of a tick (µs of CPU time, no log): plant step (`ElasticWorld.advance`:
  the compiled thrust model, RK4 and headings, numpy's SVD projection), RC model (`set_rc`),
  truth read-out (the mocap source's `truth_array`), the rest of the mocap source, estimator,
  law, actuation, the summary's bookkeeping and the loop's glue;
- the first-run compile time of the kernels (a fresh numba cache) and the cached load.

Times are min-of-N wall or process CPU time (which a shared, busy machine inflates less).
The aim: the Tognon simulation at >= 100x real time.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from groundstation.config import load_config, load_mission
from groundstation.control import admittance as adm
from groundstation.signals import Setpoint, SystemState
from groundstation.sim.rigid import assemble_simulation, run_assembled
from mocap.geometry import rotation_zyx
from sitl.model import elastic as el
from sitl.model import elastic_kernels
from sitl.paths import configs_dir
from sitl.world import elastic_world

CONFIG = configs_dir() / "tognon_table1.yaml"


def _best(fn: Callable[[], Any], n: int, repeat: int = 5) -> float:
    """Min over `repeat` of the mean µs (process CPU time) of `n` calls of fn."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        best = min(best, (time.process_time() - t0) / n)
    return 1e6 * best


def bench_plant_step(n: int = 2000) -> dict[str, float]:
    """µs per RK4 step of the Table I plant, attitude-loop robots, off equilibrium."""
    p = el.table1_params(robot_model="attitude_loop")
    x = el.hover_state(p, np.array([0.5, 0.1, 0.3]), rotation_zyx(0.0, 0.6, 0.85))
    u = el.ElasticInputs(thrust=np.array([15.0, 14.0]), direction=np.array([[0.1, 0, 1.0]] * 2))
    xf, uf, c = el.to_flat(x), el.inputs_flat(u), el.plant_constants(p)
    rk4 = elastic_kernels.compiled_step()
    rk4(xf, uf, uf, uf, 0.01, c)
    y = rk4(xf, uf, uf, uf, 0.01, c)
    return {
        "structured step": _best(lambda: el.step(x, u, 0.01, p), n // 4),
        "step_flat": _best(lambda: el.step_flat(xf, uf, 0.01, c), n),
        "  compiled RK4": _best(lambda: rk4(xf, uf, uf, uf, 0.01, c), n),
        "  SVD projection": _best(lambda: el.project_rotation(y.copy()), n),
    }


def _array_law_step(law: adm.AdmittanceLaw, s: adm.AdmittanceState, x: SystemState) -> Any:
    """The law's tick composed of the batched functions (each a kernel call)."""
    prm = law.params
    f = adm.measured_cable_forces(prm, x.p, x.n, x.p_uav)
    a = adm.admittance_acceleration(prm, s.p_ref, s.v_ref, f, law.forcing(s, x.t))
    v_ref = s.v_ref + 0.01 * a
    m = np.asarray(prm.robot_masses)[:, None]
    e_p, e_v = x.p_uav - s.p_ref, x.v_uav - s.v_ref
    force = m * (a + prm.gravity * np.array([0.0, 0.0, 1.0])) + f - m * (16.0 * e_p + 8.0 * e_v)
    return force, s.p_ref + 0.01 * v_ref, v_ref


def bench_law(n: int = 5000) -> dict[str, float]:
    """µs per tick of the admittance law (Table I), the set-point held."""
    law = adm.AdmittanceLaw(adm.admittance_params(load_config(CONFIG)))
    x = SystemState(
        t=0.5,
        capture_time=0.5,
        p=np.array([0.5, 0.1, 0.3]),
        v=np.zeros(3),
        n=np.array([0.543, 0.619, -0.567]),
        omega=np.zeros(3),
        p_uav=np.array([[1.09, 0.66, 1.18], [0.07, -0.19, 1.78]]),
        v_uav=np.full((2, 3), 0.01),
        yaw_uav=np.zeros(2),
        cable_dirs=np.zeros((2, 3)),
    )
    sp = Setpoint(0.0, np.array([0.3, 0.3, 0.2]), np.array([0.832, 0.401, -0.383]))
    s = law.initial_state(x, sp)
    law.step(s, x, sp, 0.01)
    return {
        "array functions": _best(lambda: _array_law_step(law, s, x), n),
        "AdmittanceLaw.step": _best(lambda: law.step(s, x, sp, 0.01), n),
    }


def bench_rtf(duration: float = 20.0, repeat: int = 3) -> dict[str, float]:
    """The Tognon simulation without a log: RTF by min-of-`repeat` wall and by CPU."""
    config = load_config(CONFIG)
    mission = load_mission(config.mission_path())
    run_assembled(assemble_simulation(config, mission, None, 0.05), mission, False)
    wall, cpu = float("inf"), float("inf")
    for _ in range(repeat):
        c0 = time.process_time()
        r = run_assembled(assemble_simulation(config, mission, None, duration), mission, False)
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, r.wall_time)
    return {"rtf_wall": duration / wall, "rtf_cpu": duration / cpu}


STAGES = (
    "plant step",
    "RC model",
    "truth read-out",
    "mocap rest",
    "estimator",
    "law",
    "actuation",
    "summary",
    "loop glue",
)


class _Timers:
    def __init__(self, clock: Callable[[], float]) -> None:
        self.total = dict.fromkeys((*STAGES, "source"), 0.0)
        self.clock = clock

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        total, clock = self.total, self.clock

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                total[stage] += clock() - t0

        return timed


class _Timed:
    """`inner` with its method `name` timed into `stage` (everything else passes through)."""

    def __init__(self, inner: Any, name: str, stage: str, timers: _Timers) -> None:
        self._inner = inner
        setattr(self, name, timers.wrap(stage, getattr(inner, name)))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def bench_stages(
    duration: float = 20.0, repeat: int = 3, clock: Callable[[], float] = time.process_time
) -> dict[str, float]:
    """µs per tick by stage, each the min over `repeat` instrumented runs without a log, by
    `clock` (default this process's CPU time, which a busy machine inflates less than wall
    time; the timers' own cost lands in the stages they wrap)."""
    config = load_config(CONFIG)
    mission = load_mission(config.mission_path())
    run_assembled(assemble_simulation(config, mission, None, 0.05), mission, False)
    runs = [_instrumented(config, mission, duration, clock) for _ in range(repeat)]
    return {k: min(r[k] for r in runs) for k in STAGES}


def _instrumented(
    config: Any, mission: Any, duration: float, clock: Callable[[], float]
) -> dict[str, float]:
    timers = _Timers(clock)
    saved = elastic_world.ElasticWorld.truth_array  # bound by the mocap source when built
    elastic_world.ElasticWorld.truth_array = timers.wrap("truth read-out", saved)  # type: ignore[method-assign]
    try:
        return _run_stages(assemble_simulation(config, mission, None, duration), timers)
    finally:
        elastic_world.ElasticWorld.truth_array = saved  # type: ignore[method-assign]


def _run_stages(a: Any, timers: _Timers) -> dict[str, float]:
    world, loop = a.world, a.loop
    world.set_rc = timers.wrap("RC model", world.set_rc)
    inner = loop.source
    world.advance = timers.wrap("plant step", world.advance)  # bound when frames() starts

    class Source:
        def frames(self) -> Iterator[Any]:
            it = inner.frames()
            while True:
                t0 = timers.clock()
                try:
                    frame = next(it)
                except StopIteration:
                    return
                finally:
                    timers.total["source"] += timers.clock() - t0
                yield frame

        def close(self) -> None:
            inner.close()

    loop.source = Source()
    loop.estimator = _Timed(loop.estimator, "step", "estimator", timers)
    loop.controller = _Timed(loop.controller, "step", "law", timers)
    loop.actuation = _Timed(loop.actuation, "command", "actuation", timers)
    loop.observers = tuple(timers.wrap("summary", obs) for obs in loop.observers)
    t0 = timers.clock()
    result = loop.run()
    spent = timers.clock() - t0
    tt = timers.total
    in_source = ("plant step", "truth read-out")  # inside the source's next()
    outside = ("RC model", "estimator", "law", "actuation", "summary")
    tt["mocap rest"] = tt["source"] - sum(tt[k] for k in in_source)
    tt["loop glue"] = spent - tt["source"] - sum(tt[k] for k in outside)
    ticks = max(result.ticks, 1)
    return {k: 1e6 * tt[k] / ticks for k in STAGES}


_FIRST_RUN = (
    "import time\n"
    "t = time.perf_counter()\n"
    "from groundstation.config import load_config, load_mission\n"
    "from groundstation.sim.rigid import run_simulation\n"
    "from sitl.paths import configs_dir\n"
    "c = load_config(configs_dir() / 'tognon_table1.yaml')\n"
    "run_simulation(c, load_mission(c.mission_path()), duration=0.05)\n"
    "print(time.perf_counter() - t)\n"
)


def bench_compile() -> dict[str, float]:
    """s of a fresh process's first 0.05 s Tognon simulation (imports included) with an
    empty numba cache ("cold": the kernels compiled) and with that cache ("cached")."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="bench-elastic-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for key in ("cold", "cached"):
            run = subprocess.run(
                [sys.executable, "-c", _FIRST_RUN], env=env, capture_output=True, text=True
            )
            out[key] = float(run.stdout.split()[-1]) if run.returncode == 0 else float("nan")
    return out


def report() -> None:
    for k, v in bench_plant_step().items():
        print(f"plant step  {k:<20s} {v:8.2f} us")
    for k, v in bench_law().items():
        print(f"law tick    {k:<20s} {v:8.2f} us")
    r = bench_rtf()
    print(
        f"Tognon simulation, no log: RTF {r['rtf_wall']:.1f}x (wall), {r['rtf_cpu']:.1f}x (CPU)"
        "  (aim >= 100x)"
    )
    stages = bench_stages()
    total = sum(stages.values())
    print(f"per stage, us per tick (CPU time, no log), total {total:.1f}:")
    for k, v in stages.items():
        print(f"  {k:<15s} {v:8.1f}  {100.0 * v / total:5.1f} %")
    c = bench_compile()
    print(f"first run (fresh numba cache) {c['cold']:.2f} s, cached {c['cached']:.2f} s")


@pytest.mark.benchmark
def test_report_elastic_speed() -> None:
    report()


if __name__ == "__main__":
    report()
