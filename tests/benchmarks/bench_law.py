"""The law and the actuation per call: compiled kernels against their plain Python (reported,
never asserted).

Run: ``python tests/benchmarks/bench_law.py`` or ``pytest tests/benchmarks/bench_law.py -s``.

- per call, CPU time (`time.process_time`), min of 7 passes over the inputs of a 20 s fast
  simulation (the states the loop really sees): `PidLaw.step`, `PidController.step` (the
  loop's route), `Actuation.command`; and the same numbers from `pid_kernel` and
  `actuation_kernel` run as plain Python (the choice between numba and Python);
- in the loop: CPU time per tick of the controller and the actuation stages in a 120 s
  fast simulation without a log, by difference (`in_the_loop`), and of the whole tick;
- compile time: the first `PidLaw` (with numba's import) and the first `Actuation`, built
  and called once, in a fresh process with an empty NUMBA_CACHE_DIR, and with the cache that
  run left.

Measured on the 2-core development machine, shared (load average 6 to 12), before the
kernels (commit a50fcee) and after:

- per call, one recorded state again and again: PidLaw.step 10.8 -> 3.4 us,
  PidController.step 11.9 -> 3.5 us, Actuation.command (two vehicles) 14.2 -> 3.7 to 4.0 us;
  over 3000 recorded states in turn 13.7 -> 5.9, 14.5 -> 5.6, 15.2 -> 4.2 us. What is left is
  mostly numba's dispatch (about 1.4 and 0.9 us) and building the frozen dataclasses of
  signals.py (ControlOutput and PidState 1.1 us, two RcCommand 1.0 us);
- in the loop (CPU, by difference): controller 17 to 24 -> 2 to 6 us per tick, actuation
  24 to 34 -> 3 to 8 us per tick; the whole tick without a log 130 to 147 -> 103 to 105 us;
- compile time with an empty cache: 2.5 to 3.7 s to the first `PidLaw` step (with numba's
  import, 0.6 s), 3.2 to 4.9 s to the first `Actuation` command; cached, 0.6 to 1.0 s
  (numba's import, which the plant's kernels share) and 0.03 s.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from groundstation.config import load_config, load_mission
from groundstation.control import actuation as act_mod
from groundstation.control import pid_law as law_mod
from groundstation.control.setpoints import SetpointRate
from groundstation.sim.rigid import assemble_simulation, run_assembled

_COMPILE = """
import time
import numpy as np
from groundstation.control.actuation import Actuation
from groundstation.control.pid_law import EXPERIMENT_GAINS, EXPERIMENT_SATURATION, LawModel
from groundstation.control.pid_law import PidLaw
from groundstation.signals import Setpoint, SystemState
from sitl.model.arducopter import default_arducopter_params
z3, z23 = np.zeros(3), np.zeros((2, 3))
x = SystemState(0.0, 0.0, z3, z3, np.array([1.0, 0, 0]), z3, z23, z23, np.zeros(2), z23)
p = default_arducopter_params(32.0, 0.5)
t0 = time.perf_counter()
law = PidLaw(EXPERIMENT_GAINS, EXPERIMENT_SATURATION, LawModel(9.81, (1.4, 1.4), (1.4, 1.4),
             (1.0, -1.0), 0.0))
law.step(law.initial_state(), x, Setpoint(0.0, z3, np.array([1.0, 0, 0]), z3, z3), 0.01)
t1 = time.perf_counter()
act = Actuation([p, p])
act.command(0.0, np.array([[0.0, 0.0, 15.0]] * 2), np.zeros(2))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def _captured(duration: float = 20.0) -> tuple[Any, Any, list, list]:
    """The controller, the actuation and their calls' arguments in a fast simulation."""
    config = load_config()
    mission = load_mission(config.mission_path())
    a = assemble_simulation(config, mission, None, duration)
    controller, actuation = a.loop.controller, a.loop.actuation
    law_calls: list = []
    act_calls: list = []
    step, cmd = controller.step, actuation.command

    def control(*args: Any) -> Any:
        law_calls.append(args)
        return step(*args)

    def command(*args: Any) -> Any:
        act_calls.append(args)
        return cmd(*args)

    controller.step = control
    actuation.command = command
    run_assembled(a, mission, False)
    del controller.step, actuation.command  # the methods again
    return controller, actuation, law_calls, act_calls


def _per_call(fn: Callable[[], None], calls: int, repeat: int = 7) -> float:
    """us per call: the best of `repeat` passes of fn (one pass = `calls` calls)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return 1e6 * best / calls


def per_call() -> dict[str, float]:
    """us per call of each stage, compiled and as plain Python."""
    controller, actuation, law_calls, act_calls = _captured()
    law = controller.law
    rate_calls = [
        (state, x, sp, dt, integrate, SetpointRate(sp.t, sp.v, sp.n_dot))
        for state, x, sp, dt, integrate in law_calls
    ]

    def law_step() -> None:
        step = law.step
        for state, x, sp, dt, integrate, rate in rate_calls:
            step(state, x, sp, dt, integrate, rate)

    def controller_step() -> None:
        step = controller.step
        for state, x, sp, dt, integrate in law_calls:
            step(state, x, sp, dt, integrate)

    def law_plain() -> None:
        kernel, c, empty = law_mod.pid_kernel, law._consts, np.empty
        for state, x, sp, dt, integrate in law_calls:
            out = empty((4, 2, 3))
            kernel(out, c, state.xi, x.p_uav, x.v_uav, sp.p, sp.n, sp.v, sp.n_dot, x.n,
                   x.omega, dt, True, integrate and x.valid)  # fmt: skip

    def command() -> None:
        cmd = actuation.command
        for t, force, headings in act_calls:
            cmd(t, force, headings)

    def command_plain() -> None:
        kernel, c, tables = act_mod.actuation_kernel, actuation._consts, actuation._tables
        ones = actuation._ones
        for _, force, headings in act_calls:
            kernel(np.empty((2, 18), dtype=np.int64), c, tables, force, headings, ones)

    n_law, n_act = len(law_calls), len(act_calls)
    return {
        "PidLaw.step": _per_call(law_step, n_law),
        "PidController.step": _per_call(controller_step, n_law),
        "pid_kernel as plain Python (compute only)": _per_call(law_plain, n_law, 2),
        "Actuation.command": _per_call(command, n_act),
        "actuation_kernel as plain Python (compute only)": _per_call(command_plain, n_act, 2),
    }


def _recording(fn: Callable[..., Any], outputs: list) -> Callable[..., Any]:
    def call(*args: Any) -> Any:
        out = fn(*args)
        outputs.append(out)
        return out

    return call


def _run_cpu(
    duration: float, repeat: int, stage: str | None = None, outputs: dict | None = None
) -> tuple[float, int]:
    """Best CPU s of `repeat` fast simulations without a log, and their ticks; `stage`
    ("controller" or "actuation") answered from `outputs`, tick by tick; `outputs` (without
    a stage) collects each stage's outputs instead."""
    config = load_config()
    mission = load_mission(config.mission_path())
    best, ticks = float("inf"), 0
    for _ in range(repeat):
        a = assemble_simulation(config, mission, None, duration)
        loop = a.loop
        stages = {"controller": (loop.controller, "step"), "actuation": (loop.actuation, "command")}
        if stage is None and outputs is not None:
            for name, (obj, method) in stages.items():
                setattr(obj, method, _recording(getattr(obj, method), outputs.setdefault(name, [])))
        elif stage is not None and outputs is not None:
            obj, method = stages[stage]
            answer = iter(outputs[stage]).__next__
            setattr(obj, method, lambda *args, answer=answer: answer())
        t0 = time.process_time()
        ticks = run_assembled(a, mission, False).ticks
        best = min(best, time.process_time() - t0)
    return best, ticks


def in_the_loop(duration: float = 120.0, repeat: int = 3) -> dict[str, float]:
    """CPU us per tick of the controller and the actuation stages inside a fast simulation
    without a log (no timer in the tick): the best CPU time of whole runs minus the same with
    that stage answered from its recorded outputs (the run is the same, tick for tick; the
    lookup's own ~0.1 us is not taken off). Also the whole tick."""
    outputs: dict = {}
    _run_cpu(duration, 1, outputs=outputs)
    full, ticks = _run_cpu(duration, repeat)
    result = {"whole tick": 1e6 * full / ticks}
    for stage in ("controller", "actuation"):
        result[stage] = 1e6 * (full - _run_cpu(duration, repeat, stage, outputs)[0]) / ticks
    return result


def compile_times() -> tuple[tuple[float, float], tuple[float, float]]:
    """((law, actuation) s to the first call with an empty cache, the same with the cache)."""
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}

        def run() -> tuple[float, float]:
            out = subprocess.run(
                [sys.executable, "-c", _COMPILE],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            law_s, act_s = out.stdout.split()
            return float(law_s), float(act_s)

        return run(), run()


def report() -> None:
    for name, us in per_call().items():
        print(f"{name:<48s} {us:7.2f} us per call")
    for stage, us in in_the_loop().items():
        print(f"in a 120 s fast simulation (no log), {stage:<10s} {us:7.2f} us per tick (CPU)")
    (law_cold, act_cold), (law_warm, act_warm) = compile_times()
    print(f"first call, empty numba cache: law {law_cold:5.2f} s, actuation {act_cold:5.2f} s")
    print(f"first call, cached:            law {law_warm:5.2f} s, actuation {act_warm:5.2f} s")


@pytest.mark.benchmark
def test_report_law_speed():
    report()


if __name__ == "__main__":
    report()
