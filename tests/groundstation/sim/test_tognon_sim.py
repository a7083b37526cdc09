"""Tognon et al. Section VI through the product: `run_simulation` with
configs/tognon_table1.yaml -- the same loop, simulated mocap (noise, latency), estimator,
force -> RC PWM actuation and ArduCopter-like attitude-loop vehicles as the PID law, on the
elastic-cable plant (sitl/world/elastic_world.py); and the admittance `check` report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.analysis.tognon import admittance_check_report
from groundstation.config import load_config, load_mission
from groundstation.logs.read import read_messages
from groundstation.sim.rigid import run_simulation

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "configs" / "tognon_table1.yaml"
DESIRED_P = np.array([0.3, 0.3, 0.2])
DESIRED_N = np.array(
    [
        math.cos(math.pi / 7) * math.cos(math.pi / 8),
        math.sin(math.pi / 7) * math.cos(math.pi / 8),
        -math.sin(math.pi / 8),
    ]
)
# initial load pose (position m, ZYX Euler rad) and robot offsets (m), all at rest
INITIAL = {
    "shipped": None,  # the config's own: 0.3 m off, pitch and yaw each 23 deg off
    "yawed": ([0.0, 0.5, 0.0], [0.2, 0.1, 0.2], [[0.0, 0.1, 0.0], [0.1, 0.0, 0.0]]),
    "pitched": ([0.4, 0.6, 0.5], [-0.2, 0.75, 0.45], [[0.0, 0.0, 0.1], [-0.2, 0.0, 0.0]]),
    "yaw_only": ([0.3, 0.3, 0.2], [0.0, math.pi / 8, 0.0], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def _run(name: str, t_L: float, duration: float, mission: str = "tognon_table1", log=None):
    overrides = [f"controller.admittance.internal_force={t_L}"]
    ini = INITIAL[name]
    if ini is not None:
        p, e, o = ini
        overrides += [
            f"sim.elastic.initial.position={p}",
            f"sim.elastic.initial.euler_zyx={e}",
            f"sim.elastic.initial.robot_offsets={o}",
        ]
    config = load_config(CONFIG, overrides)
    m = load_mission(ROOT / "configs" / "missions" / f"{mission}.yaml")
    return run_simulation(config, m, log_path=log, duration=duration, keep_history=True)


def _at(h: dict, t: float) -> int:
    return min(int(np.searchsorted(h["t"], t)), len(h["t"]) - 1)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(INITIAL))
def test_positive_internal_force_converges_through_the_product(name: str) -> None:
    """t_L = 1.5 N: from four initial conditions (axis 20 deg to 26 deg off, load up to
    0.45 m off) the load reaches Table I's pose through mocap, PWM and attitude-loop
    vehicles: position < 3 mm and axis < 0.2 deg at 27 s and 29.9 s (measured: 0.5 mm,
    0.04 deg at 29 s, the mocap-noise floor)."""
    res = _run(name, 1.5, 30.0)
    h = res.history
    k0 = _at(h, 0.05)
    assert _angle_deg(h["n"][k0], DESIRED_N) > 20.0
    for t in (27.0, 29.9):
        k = _at(h, t)
        assert np.linalg.norm(h["p"][k] - DESIRED_P) < 3e-3, (name, t, h["p"][k])
        assert _angle_deg(h["n"][k], DESIRED_N) < 0.2, (name, t, h["n"][k])
    ph = res.phases[0]
    assert ph.position_error < 3e-3 and math.degrees(ph.attitude_error) < 0.2
    assert ph.pwm_min > 1100 and ph.pwm_max < 1900  # never saturated


@pytest.mark.slow
def test_zero_internal_force_does_not_restore_the_attitude() -> None:
    """t_L = 0 (vertical cables at the desired pose): from two attitudes 22 deg and 24 deg
    off, the load stops (axis moves < 0.5 deg from 25 s to 30 s) with its axis still > 15 deg
    off the desired one (measured 26 and 20 deg), at two attitudes > 10 deg apart (Remark 3:
    the final attitude depends on the start)."""
    finals = []
    for name in ("yawed", "yaw_only"):
        h = _run(name, 0.0, 30.0).history
        k, k2 = _at(h, 25.0), _at(h, 29.9)
        assert _angle_deg(h["n"][k2], DESIRED_N) > 15.0, name
        assert _angle_deg(h["n"][k], h["n"][k2]) < 0.5, name  # at rest
        finals.append(h["n"][k2])
    assert _angle_deg(finals[0], finals[1]) > 10.0


@pytest.mark.slow
def test_transport_with_smooth_master_input_settles(tmp_path: Path) -> None:
    """Transport (19) from Table I's pose to p'_L = (4.5, 4.5, 5) m over t_f = 10 s from
    t = 10 s: bounded (true load speed < 2 m/s; measured 1.3), settled at the new pose
    (< 2 cm, < 1 deg at 45 s; measured 1 mm, 0.1 deg at 40 s). The log's /tognon channel
    carries the storage function V (18): with constant input (t > 20 s) it never rises by
    more than 1e-3 J (measured 1e-4: mocap noise) and ends < 1e-3 J; the measured internal
    force ends at t_L = 1.5 N."""
    log = tmp_path / "transport.mcap"
    res = _run("yaw_only", 1.5, 50.0, mission="tognon_transport", log=log)
    h = res.history
    target = np.array([4.5, 4.5, 5.0])
    k = _at(h, 45.0)
    assert np.linalg.norm(h["p"][k] - target) < 0.02
    assert _angle_deg(h["n"][k], DESIRED_N) < 1.0
    rows = list(read_messages(log, ["/tognon"]))
    assert len(rows) > 4000
    t = np.array([r[1] * 1e-9 for r in rows])
    msgs = [r[3] for r in rows]
    speed = [np.linalg.norm([m["load"]["velocity"][c] for c in "xyz"]) for m in msgs]
    assert max(speed) < 2.0
    storage = np.array([m["storage"] for m in msgs])
    late = storage[t > 20.0]
    rise = np.max(late - np.minimum.accumulate(late))
    assert rise < 1e-3
    assert storage[-1] < 1e-3 < storage[0]
    assert abs(msgs[-1]["internal_force"] - 1.5) < 0.05


def test_check_report_names_the_equilibria_and_their_stability() -> None:
    """`check` on the Table I config: the desired equilibrium stable with slowest Re = -0.25,
    the mirrored one unstable (+0.29); t_L = 0 and -1 N fail."""
    text, ok = admittance_check_report(load_config(CONFIG))
    assert ok
    assert "desired" in text and "mirrored" in text
    lines = {ln.split()[0]: ln for ln in text.splitlines() if ln.startswith(("desired", "mirr"))}
    assert "-0.25" in lines["desired"] and " yes " in lines["desired"]
    assert "0.28" in lines["mirrored"] and " no " in lines["mirrored"]
    for t_L in (0.0, -1.0):
        _, ok = admittance_check_report(
            load_config(CONFIG, [f"controller.admittance.internal_force={t_L}"])
        )
        assert not ok


def test_tognon_record_with_a_kept_target_is_the_same_message() -> None:
    """`TognonRecorder` computes a set-point's terms once (`tognon_target`); the record made
    with them is the record made from scratch, number for number, away from equilibrium."""
    from groundstation.control.admittance import admittance_params
    from groundstation.signals import Setpoint
    from groundstation.sim.elastic import build_elastic_world, tognon_record, tognon_target

    config = load_config(CONFIG)
    world = build_elastic_world(config, load_mission(config.mission_path()))
    world.advance(0.37)
    law = admittance_params(config)
    sp = Setpoint(0.0, DESIRED_P, DESIRED_N)
    target = tognon_target(sp, world.params.elastic, law)
    kept = tognon_record(world, sp, law, target)
    assert kept == tognon_record(world, sp, law)
    assert kept["storage"] > 0.0 and kept["tensions"][0] > 0.0
