"""sim.vehicles: the simulated firmware's truth apart from the config's belief (what
`groundstation identify` is validated against)."""

from __future__ import annotations

import pytest

from sitl.config import ConfigError, load_world_config
from sitl.model.params import vehicle_params


def test_truth_overrides_the_belief_for_the_plant_only() -> None:
    cfg = load_world_config(
        None,
        [
            "vehicles.0.hover_throttle=0.55",
            "sim.thrust_max=[30.0, 31.0]",
            "sim.vehicles=[{params: {MOT_THST_HOVER: 0.5}, thrust_max: 33.0}, {}]",
        ],
    )
    p1, p2 = vehicle_params(cfg)
    assert (p1.hover_throttle, p1.thrust_max) == (0.5, 33.0)  # sim.vehicles wins
    assert (p2.hover_throttle, p2.thrust_max) == (0.35, 31.0)  # an un-set-up vehicle
    assert cfg.vehicles[0].hover_throttle == 0.55  # the belief the law's actuation uses
    none = load_world_config(None, [])
    q1, _ = vehicle_params(none)
    assert (q1.hover_throttle, q1.thrust_max) == (0.5, 32.0)


def test_a_bad_hover_names_the_key() -> None:
    with pytest.raises(ConfigError, match=r"sim\.vehicles\.0\.params\.MOT_THST_HOVER"):
        load_world_config(None, ["sim.vehicles=[{params: {MOT_THST_HOVER: 0.9}}]"])
    with pytest.raises(ConfigError, match=r"sim\.vehicles\.0\.thrust_max"):
        load_world_config(None, ["sim.vehicles=[{thrust_max: -1}]"])
