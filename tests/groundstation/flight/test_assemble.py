"""`prepare_flight`: what a flight settles before any link opens (the config as flown, the
mission checked, the pipeline once, with no set-points of its own)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from groundstation.config import ConfigError, MissionTarget, with_overrides
from groundstation.flight.assemble import prepare_flight
from groundstation.pipeline import build_pipeline


def test_the_flight_starts_its_integral_at_zero_and_plans_no_mission(paper) -> None:
    config, mission = paper
    config = with_overrides(config, ["controller.integral_init_bar_mass=0.33"])
    prepared = prepare_flight(config, mission)
    assert prepared.config.controller.integral_init_bar_mass is None
    assert prepared.pipeline.setpoints is None  # the flight's come with its lift-off
    assert np.array_equal(prepared.pipeline.controller.initial_state().xi, np.zeros(2))
    # the sim of the same config starts where the integral holds the bar
    assert build_pipeline(config, mission).controller.initial_state().xi[0] > 1.0
    with pytest.raises(ValueError, match="needs the loop's setpoints"):
        prepared.pipeline.loop(None, None)


def test_a_mission_the_law_cannot_fly_is_refused_before_any_link_opens(paper) -> None:
    config, mission = paper
    tilted = MissionTarget(5.0, None, (1.0, 0.0, 0.5))
    bad = dataclasses.replace(mission, targets=(*mission.targets[:1], tilted))
    with pytest.raises(ConfigError, match=r"targets\.1\.direction: the PID law needs a horizontal"):
        prepare_flight(config, bad)
