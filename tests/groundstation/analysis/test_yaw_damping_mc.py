"""Monte Carlo comparison of the paper's law with and without the bar-yaw damping k_psi
(docs/control.md): `run_monte_carlo`'s success rate, and the attitude judged after the
impulses too (the sweep itself leaves the impulse phases' attitude out, because the paper's
law does not settle it)."""

from __future__ import annotations

import math

import pytest

from groundstation.analysis.montecarlo import run_monte_carlo
from groundstation.config import load_config, load_mission

pytestmark = pytest.mark.slow


def test_success_rate_with_and_without_the_term() -> None:
    results = {}
    for k in (0.0, 0.8):
        config = load_config(None, [f"controller.gains.k_psi={k}"])
        mission = load_mission(config.mission_path())
        results[k] = run_monte_carlo(config, 2, workers=1, progress=False, mission=mission)
    paper, term = results[0.0], results[0.8]
    assert paper.success_rate == term.success_rate == 1.0
    assert paper.certified_rate == term.certified_rate == 1.0
    tol = paper.attitude_tolerance

    def settled(r) -> list[bool]:  # attitude within tolerance at every phase end
        return [s.attitude_error < tol for s in r.samples]

    # sample 1 of the paper's law ends the impulse phase at 3.39 deg; with the term the
    # worst phase end is the turn's tracking error (~2.2 deg)
    assert settled(paper) == [True, False] and settled(term) == [True, True]
    assert math.degrees(paper.samples[1].attitude_error) == pytest.approx(3.39, abs=0.05)
    assert max(math.degrees(s.attitude_error) for s in term.samples) < 2.4
    for a, b in zip(term.samples, paper.samples, strict=True):  # same truths, same seeds
        assert a.truth == b.truth
        assert a.position_error <= b.position_error + 1e-3
