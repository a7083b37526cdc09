"""One config, one system: ``python -m sitl`` (the real-time world, from sitl's world config)
and ``groundstation sim`` (from the ground station's config) build the same plant and the
same vehicle models from a file (sitl/model/params.py)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from groundstation.config import load_config, load_mission
from groundstation.sim.elastic import build_elastic_world
from groundstation.sim.rigid import world_params
from sitl.config import load_world_config
from sitl.model.params import rigid_params
from sitl.world.realtime import RealtimeWorld
from tests.support import REPO


@pytest.mark.parametrize("name", ["tognon_table1.yaml", "paper_experiment.yaml"])
def test_python_m_sitl_and_groundstation_sim_build_the_same_elastic_plant(name: str) -> None:
    path = REPO / "configs" / name
    config = load_config(path, ["sim.plant=elastic"])
    mission = load_mission(config.mission_path())
    sim = build_elastic_world(config, mission).params
    realtime = RealtimeWorld(load_world_config(path, ["sim.plant=elastic"]), vehicles=())
    # the real-time world starts on the floor: its plant is the same with the floor on
    assert realtime.params == replace(sim.elastic, ground=True)
    assert realtime.vehicle_params == sim.vehicles
    assert realtime.battery == sim.battery
    if name == "tognon_table1.yaml":  # Table I's J_L, not a scaled system.bar_inertia
        assert realtime.params.load_inertia == (0.112, 5.681, 5.681)
        assert realtime.params.load_mass == 0.9


def test_the_rigid_plant_is_the_configs_in_both_configs() -> None:
    path = REPO / "configs" / "paper_experiment.yaml"
    config = load_config(path, ["sim.bar_mass=0.4"])
    world = world_params(config, load_mission(config.mission_path()))
    assert world.rigid == rigid_params(load_world_config(path, ["sim.bar_mass=0.4"]))
    assert world.rigid.bar_mass == 0.4
    assert world.rigid.bar_inertia == pytest.approx(0.4 * 2.0**2 / 12.0)
