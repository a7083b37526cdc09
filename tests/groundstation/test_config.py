"""Config loading: the shipped files load, overrides apply, bad values name their key."""

from __future__ import annotations

import subprocess
import sys

import pytest

from groundstation.config import ConfigError, load_config, load_mission
from sitl.config import load_world_config
from sitl.paths import configs_dir


def test_paper_config_has_the_papers_numbers() -> None:
    c = load_config()
    assert c.controller.gains.kp == (2.9, 2.9, 1.0)
    assert c.controller.gains.kd == (2.4, 2.4, 1.2)
    assert c.controller.gains.ki_z == 0.5
    assert c.controller.saturation.i_z == 5.0
    assert c.controller.bar_mass == 0.0
    assert c.sim.bar_mass == 0.33
    assert c.system.cable_lengths == (1.4, 1.4)
    assert c.system.attachments == (1.0, -1.0)


def test_paper_mission() -> None:
    m = load_mission(load_config().mission_path())
    assert m.duration == 120.0
    assert [t.t for t in m.targets] == [0.0, 60.0, 70.0]
    assert m.targets[0].position == (0.0, 0.0, 0.4)
    assert m.targets[0].direction == (0.0, 1.0, 0.0)
    assert m.targets[1].direction == (1.0, 0.0, 0.0)
    assert m.targets[2].position == (0.0, 1.0, 0.5)
    assert [(d.t, d.body) for d in m.disturbances] == [(90.0, "bar"), (100.0, "uav1")]


def test_overrides() -> None:
    c = load_config(None, ["controller.gains.ki_z=0.3", "vehicles.1.sysid=7", "sim.seed=42"])
    assert c.controller.gains.ki_z == 0.3
    assert c.vehicles[1].sysid == 7
    assert c.sim.seed == 42


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("controller.gains.kp=[1, 2]", "controller.gains.kp: expected 3 numbers, got 2"),
        ("controller.gains.ki_z=-1", "controller.gains.ki_z: must be >= 0.0"),
        ("controller.gainz=1", "controller.gainz: unknown key"),
        ("sim.plant=soft", "sim.plant: must be one of"),
        ("system.gravity=abc", "system.gravity: expected a number"),
        ("vehicles.1.sysid=1", "vehicles.1.sysid: both vehicles have the same system id"),
        ("vehicles.0.rc.roll.trim=2000", "vehicles.0.rc.roll.trim: need min < trim < max"),
        ("supervisor.stale_land=0.05", "supervisor.stale_land: must exceed stale_hold"),
        ("vehicles.5.sysid=1", "vehicles.5: no such list item"),
    ],
)
def test_bad_values_name_the_key(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(None, [override])
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_missing_file_and_bad_yaml(tmp_path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("system: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)


def test_cli_reports_bad_config_in_one_line() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "sim", "--set", "controller.gains.kd=[1,1]"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "config error: controller.gains.kd: expected 3 numbers, got 2: [1, 1]"
    )


def test_world_config_reads_only_world_sections() -> None:
    w = load_world_config(None, ["sim.bar_mass=0.4"])
    assert w.sim.bar_mass == 0.4
    assert w.vehicles[0].sysid == 1
    assert (configs_dir() / "paper_experiment.yaml").exists()
