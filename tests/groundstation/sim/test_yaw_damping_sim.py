"""The bar-yaw damping (beyond P&D, docs/control.md) flown in the fast simulation: the
paper's mission with k_psi = 0 (the paper's law) and with `check --suggest k_psi`'s 0.8 1/s.
Both runs are shared by the module's tests (one fixture, one worker)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.config import load_config, load_mission
from groundstation.logs.plot import load_series, plot_logs
from groundstation.sim.rigid import SimResult, run_simulation

pytestmark = pytest.mark.xdist_group("yaw_damping_sim")

SUGGESTED = 0.8  # 1/s, `groundstation check --suggest k_psi` for the paper's setup
IMPULSE = 100.0  # s, the impulse on uav1 the bar swings after


@pytest.fixture(scope="module")
def runs() -> dict[float, SimResult]:
    """The whole mission with each gain (no log: the history has what the tests need)."""
    out = {}
    for k in (0.0, SUGGESTED):
        config = load_config(None, [f"controller.gains.k_psi={k}"])
        out[k] = run_simulation(config, load_mission(config.mission_path()), keep_history=True)
    return out


@pytest.fixture(scope="module")
def hover_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[float, Path]:
    """The mission's first 60 s (the hover) with each gain, logged (RC commands, plot)."""
    out = {}
    folder = tmp_path_factory.mktemp("yaw")
    for k in (0.0, SUGGESTED):
        config = load_config(None, [f"controller.gains.k_psi={k}"])
        out[k] = folder / f"k_psi_{k}.mcap"
        run_simulation(config, load_mission(config.mission_path()), out[k], duration=60.0)
    return out


def _attitude_error_deg(result: SimResult) -> tuple[np.ndarray, np.ndarray]:
    h = result.history
    cos = np.clip(np.einsum("ij,ij->i", h["n"], h["sp_n"]), -1.0, 1.0)
    return h["t"], np.degrees(np.arccos(cos))


def _settled_at(result: SimResult, bound_deg: float = 0.5) -> float:
    """The time from which |n, n*| stays below bound_deg after the impulse (inf: never)."""
    t, err = _attitude_error_deg(result)
    late = t >= IMPULSE
    over = t[late][err[late] >= bound_deg]
    if len(over) and over[-1] >= t[-1] - 0.5:
        return math.inf
    return float(over[-1]) if len(over) else IMPULSE


def test_default_gain_is_the_papers_law_bit_for_bit(runs) -> None:
    """k_psi = 0 leaves the README's dry run as it was."""
    result = runs[0.0]
    first = result.phases[0]
    assert (round(first.sampled_at, 2), round(100 * first.position_error, 2)) == (59.01, 0.74)
    assert round(math.degrees(first.attitude_error), 2) == 0.03
    last = result.phases[-1]
    assert round(math.degrees(last.attitude_error), 2) == 2.80
    assert (last.pwm_min, last.pwm_max) == (1457, 1629)


def test_bar_yaw_settles_within_8_s_of_the_impulse(runs) -> None:
    with_term, paper = runs[SUGGESTED], runs[0.0]
    settled = _settled_at(with_term)
    assert settled < IMPULSE + 8.0  # measured 107.57 s
    t, err = _attitude_error_deg(with_term)
    assert np.max(err[t >= IMPULSE + 8.0]) < 0.5  # measured 0.41 deg
    # the paper's law still rings at the end of the mission (2.81 deg at 119 s)
    assert _settled_at(paper) == math.inf
    t, err = _attitude_error_deg(paper)
    assert np.max(err[t >= 119.0]) > 2.0
    assert math.degrees(paper.phases[-1].attitude_error) > 2.5
    assert math.degrees(with_term.phases[-1].attitude_error) < 0.1


def test_other_phases_no_worse(runs) -> None:
    """Every phase's error 1 s before its end, within the noise floor of the phase-end
    sample (1 mm, 0.1 deg: the spread of these numbers over seeds 1-4 with either law is
    0.2 cm and 0.05 deg); the peak cable angle after the impulse is lower."""
    with_term, paper = runs[SUGGESTED], runs[0.0]
    for a, b in zip(with_term.phases, paper.phases, strict=True):
        assert a.position_error <= b.position_error + 1e-3, (a.start, a.position_error)
        assert math.degrees(a.attitude_error) <= math.degrees(b.attitude_error) + 0.1
        assert a.max_cable_angle <= b.max_cable_angle + math.radians(0.1)
    after = math.degrees(with_term.phases[-1].max_cable_angle)
    assert after < math.degrees(paper.phases[-1].max_cable_angle) - 1.5  # 9.28 vs 11.14 deg
    assert after == pytest.approx(9.28, abs=0.05)


def _hover_pwm_std(log: Path) -> np.ndarray:
    """(2 vehicles, roll/pitch/throttle) PWM standard deviation (us) at hover, 30-59 s."""
    s = load_series(log)
    rows = []
    for v in ("uav1", "uav2"):
        sel = (s.rc_t[v] >= 30.0) & (s.rc_t[v] < 59.0)
        rows.append(s.rc[v][sel][:, :3].std(axis=0))
    return np.array(rows)


def test_rc_noise_at_hover(hover_logs) -> None:
    """The term adds the bar's yaw-rate noise to the stick along e3 x n (pitch for the first
    target n* = e2 and heading 0), nothing to roll and throttle."""
    paper, term = _hover_pwm_std(hover_logs[0.0]), _hover_pwm_std(hover_logs[SUGGESTED])
    assert paper[:, :2] == pytest.approx(21.6, abs=0.3)  # us: roll, pitch without the term
    assert term[:, 0] == pytest.approx(paper[:, 0], abs=0.1)  # roll unchanged
    assert term[:, 1] == pytest.approx(23.9, abs=0.2)  # pitch with it
    added = np.sqrt(term[:, 1] ** 2 - paper[:, 1] ** 2)
    assert added == pytest.approx(10.3, abs=0.5)  # us, the term's share in quadrature
    assert term[:, 2] == pytest.approx(paper[:, 2], abs=0.05)  # throttle: ~1.4 us


def test_both_runs_overlaid_in_one_plot(hover_logs, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = plot_logs([hover_logs[0.0], hover_logs[SUGGESTED]], tmp_path / "yaw.png")
    assert out.is_file() and out.stat().st_size > 20_000
