"""The paper's experiment end to end in the fast simulation (issue: foundation).

The true bar is 0.33 kg, the law assumes 0 kg (P&D Section X), battery drain is on.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.config import load_config, load_mission
from groundstation.logs.read import read_messages
from groundstation.sim.rigid import run_simulation


def _run(overrides=(), duration=None, log=None):
    config = load_config(None, list(overrides))
    mission = load_mission(config.mission_path())
    return config, run_simulation(
        config, mission, log_path=log, duration=duration, keep_history=True
    )


@pytest.mark.slow
def test_paper_experiment_holds_the_bar(tmp_path: Path) -> None:
    _, res = _run(log=tmp_path / "sim.mcap")
    by_time = {round(ph.sampled_at): ph for ph in res.phases}
    for t in (59, 69, 89):
        ph = by_time[t]
        assert ph.position_error < 0.05, (t, ph)
        assert math.degrees(ph.attitude_error) < 3.0, (t, ph)
    # the disturbances at 90 s (bar) and 100 s (uav1) are rejected
    assert by_time[99].position_error < 0.05
    assert by_time[119].position_error < 0.05
    # the integral carries the bar: Theorem 5's gamma/k_iz = 2.3038 plus the drain's share
    assert 2.3 < res.final_integral[0] < 4.0
    assert (tmp_path / "sim.mcap").stat().st_size > 100_000


def test_pd_alone_cannot_hold_the_bar_with_law_mass_zero() -> None:
    config, res = _run(["controller.gains.ki_z=0"], duration=30.0)
    s, c = config.system, config.controller
    m_vehicle = s.vehicle_masses[0]
    authority = m_vehicle * (c.gains.kp[2] * c.saturation.p[2] + c.gains.kd[2] * c.saturation.d[2])
    half_weight = config.sim.bar_mass * s.gravity / 2
    assert authority == pytest.approx(1.586, abs=1e-3)
    assert half_weight == pytest.approx(1.619, abs=1e-3)
    h = res.history
    z = h["p"][:, 2]
    t = h["t"]
    # the bar sinks to the floor, and the vehicles can never lift it again: it lies there
    # until the supervisor's "bar down" lands both
    assert res.floor is not None and res.floor.resting and res.floor.count == 1
    assert res.floor.first < 5.0 and res.failsafe is not None
    assert res.failsafe.reason.startswith("bar down: on the floor")
    assert np.all(z[t > res.floor.first] == 0.0) and z.min() >= -1e-3


def test_known_bar_mass_without_integral_has_the_drain_offset() -> None:
    config, res = _run(
        [
            "controller.gains.ki_z=0",
            "controller.bar_mass=0.33",
            "controller.integral_init_bar_mass=null",
        ],
        duration=60.0,
    )
    h = res.history
    k = np.searchsorted(h["t"], 59.0)
    ez = h["sp_p"][k, 2] - h["p"][k, 2]
    # steady state: (M + m/2) k_pz sigma(e) = drain * (M + m/2) g  ->  sigma(e, 0.5) = g a t / k_pz
    loss = config.sim.battery.thrust_loss_per_minute * h["t"][k] / 60.0
    need = config.system.gravity * loss / (1 - loss) / config.controller.gains.kp[2]
    sp = config.controller.saturation.p[2]
    predicted = sp * need / math.sqrt(sp**2 - need**2)
    assert ez > 0.1
    assert ez == pytest.approx(predicted, rel=0.15)
    # x, y and the attitude are unaffected
    assert np.linalg.norm(h["sp_p"][k, :2] - h["p"][k, :2]) < 0.02


def test_same_seed_same_log(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    _run(["sim.seed=7"], duration=5.0, log=a)
    _run(["sim.seed=7"], duration=5.0, log=b)
    _run(["sim.seed=8"], duration=5.0, log=c)

    def content(p):
        return [(topic, lt, msg) for topic, lt, _, msg in read_messages(p) if topic != "/config"]

    assert content(a) == content(b)
    assert content(a) != content(c)


def test_running_phase_statistics_equal_the_summary_of_the_whole_history() -> None:
    """The summary kept as running statistics (constant memory) is `summarise` of the
    per-tick history, phase for phase, also for a run cut inside a phase."""
    from tests.support.summary import summarise

    for duration in (21.0, 65.5):
        config = load_config(None)
        mission = load_mission(config.mission_path())
        res = run_simulation(config, mission, duration=duration, keep_history=True)
        assert list(res.phases) == summarise(res.history, mission, duration)
        assert res.final_integral == tuple(float(v) for v in res.history["xi"][-1])


def test_cable_angle_kernel_equals_its_plain_python() -> None:
    """The history's compiled per-tick kernel (cable angles from vertical, bar p and n)."""
    from groundstation.sim.rigid import bar_and_cable_angle
    from mocap.geometry import cable_angle
    from sitl.kernels import compiled

    kernel = compiled(bar_and_cable_angle, cable_angle=compiled(cable_angle))
    rng = np.random.default_rng(8)
    d = np.array([1.0, -1.0])
    for _ in range(2000):
        x = rng.standard_normal(24)
        p, n, p2, n2 = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        assert kernel(x, d, p, n) == bar_and_cable_angle(x, d, p2, n2)
        assert np.array_equal(p, x[:3]) and np.array_equal(n, x[6:9])
        assert np.array_equal(p, p2) and np.array_equal(n, n2)
    x = np.zeros(24)
    x[12:18] = [1.0, 0.0, 1.0, -1.0, 0.0, 1.0]  # both cables vertical above p +- n
    x[6] = 1.0
    assert kernel(x, d, np.zeros(3), np.zeros(3)) == 0.0
