"""The Monte-Carlo sweep (groundstation/analysis/montecarlo.py): reproducible draws within the
ranges, the same results on any number of workers."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.analysis.montecarlo import draw_truth, format_monte_carlo, run_monte_carlo
from groundstation.config import load_config


def test_draws_stay_in_the_ranges() -> None:
    config = load_config()
    u = config.sim.uncertainty
    seqs = np.random.SeedSequence(1).spawn(50)
    for seq in seqs:
        t = draw_truth(config, u, np.random.default_rng(seq))
        assert u.bar_mass[0] <= t["bar_mass"] <= u.bar_mass[1]
        assert u.attitude_gain[0] <= t["attitude_gain"] <= u.attitude_gain[1]
        for v in t["cable_lengths"]:
            assert abs(v / 1.4 - 1) <= u.cable_length_rel
        for v in t["vehicle_masses"]:
            assert abs(v / 1.442 - 1) <= u.vehicle_mass_rel
        assert u.mocap_latency[0] <= t["mocap_latency"] <= u.mocap_latency[1]
    again = draw_truth(config, u, np.random.default_rng(seqs[3]))
    assert again == draw_truth(config, u, np.random.default_rng(seqs[3]))


@pytest.mark.slow
def test_sweep_is_deterministic_across_workers() -> None:
    config = load_config()
    two = run_monte_carlo(config, 2, workers=2, progress=False, duration=15.0)
    one = run_monte_carlo(config, 2, workers=1, progress=False, duration=15.0)
    assert [s.position_error for s in two.samples] == [s.position_error for s in one.samples]
    assert [s.truth for s in two.samples] == [s.truth for s in one.samples]
    assert two.success_rate == 1.0 and two.certified_rate == 1.0
    assert max(s.position_error for s in two.samples) < 0.05
    text = format_monte_carlo(two)
    assert "2/2 succeeded (100.0 %)" in text
