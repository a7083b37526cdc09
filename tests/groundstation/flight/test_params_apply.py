"""`groundstation params --apply`: the config's values set on the vehicles with PARAM_SET and
read back, refused while armed and without a confirmation; the config's values as a .param
file beside the vehicle's backup. Against `python -m sitl` (the Python vehicles) and against
ArduPilot's own firmware (ARDUPILOT_ARDUCOPTER)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.config import load_config
from groundstation.control.actuation import level_channels
from groundstation.flight.arming import RcStreamer, arm_all, disarm_all
from groundstation.flight.params import (
    ParamChange,
    apply_config,
    checked_names,
    planned_changes,
    read_param_file,
    read_params,
    run_params_command,
)
from groundstation.pipeline import arducopter_params
from sitl.model.arducopter_params import params_with
from tests.groundstation.flight.test_arming import FAST, pair  # noqa: F401 - the fixture
from tests.support.firmware import resting_firmware
from tests.support.wire import WireSim

CONFIG = load_config(None, [])
MISMATCH = ["sim.vehicles.0.params.MOT_THST_HOVER=0.35", "sim.vehicles.1.params.RC1_MIN=982"]


def test_the_plan_is_every_difference_under_the_vehicles_names() -> None:
    values = params_with({"MOT_THST_HOVER": 0.39, "RC2_MAX": 2000})
    values = {n: x for n, x in values.items() if n != "ANGLE_MAX"} | {"ATC_ANGLE_MAX": 45.0}
    plan = planned_changes(CONFIG, 0, values)
    assert {c.name: (c.before, c.wanted) for c in plan} == {
        "MOT_THST_HOVER": (pytest.approx(0.39), 0.5),
        "RC2_MAX": (2000.0, 1900.0),
        "PILOT_Y_RATE": (202.5, pytest.approx(180.0, rel=1e-5)),  # 3.1416 rad/s, float32
        "ATC_ANGLE_MAX": (45.0, 30.0),  # master's name, in degrees
    }
    # the firmware's answer: as asked, rounded or clamped, or none
    assert ParamChange("uav1", "RC2_MAX", 2000, 1900, 1900).result() == "RC2_MAX 2000 -> 1900"
    assert (
        ParamChange("uav1", "RC2_MAX", 2000, 1900.6, 1900).result()
        == "RC2_MAX 2000 -> 1900.6: the firmware stored 1900"
    )
    assert ParamChange("uav1", "RC2_MAX", 2000, 1900).result().endswith("no answer (not set?)")


@pytest.mark.slow
@pytest.mark.xdist_group("wire")
def test_apply_sets_the_config_on_the_python_vehicles(tmp_path: Path) -> None:
    with WireSim(MISMATCH) as wire:
        config = wire.config()
        asked: list[str] = []
        shown: list[str] = []
        refused = run_params_command(
            config, apply=True, echo=shown.append, confirm=lambda q: asked.append(q) or False
        )
        assert refused == 1 and shown[-1] == "nothing set"
        assert asked == ["set 2 parameter(s) as the config says? [y/N] "]
        assert "uav2: 1 parameter(s) to set" in shown and "  RC1_MIN 982 -> 1100" in shown
        lines: list[str] = []
        code = run_params_command(config, apply=True, yes=True, write=tmp_path, echo=lines.append)
        assert code == 0
        assert "uav1: set MOT_THST_HOVER 0.35 -> 0.5" in lines
        assert "uav2: set RC1_MIN 982 -> 1100" in lines
        # the backup holds what the vehicle had, the config file what the config says
        assert read_param_file(tmp_path / "uav1.param")["MOT_THST_HOVER"] == pytest.approx(0.35)
        assert read_param_file(tmp_path / "uav1.config.param")["MOT_THST_HOVER"] == 0.5
        assert read_param_file(tmp_path / "uav2.config.param")["RC1_MIN"] == 1100
        after: list[str] = []
        assert run_params_command(config, echo=after.append) == 0
        assert not any(line.startswith("FAIL") for line in after)


@pytest.mark.slow
@pytest.mark.xdist_group("firmware")
def test_apply_makes_a_fresh_firmware_match_the_config(tmp_path: Path, capsys) -> None:
    """ArduPilot's SITL defaults differ from the config in RC1-4_MIN/MAX, MOT_THST_HOVER and
    PILOT_Y_RATE; after ``params --apply --yes`` ``params`` finds no difference (exit 0)."""
    with resting_firmware() as (_, link):
        args = ["--vehicle", "uav1", "--set", f"vehicles.0.link={link}", "--timeout", "10"]
        assert main(["params", *args]) == 1
        before = capsys.readouterr().out
        assert "FAIL  MOT_THST_HOVER: config 0.5, vehicle 0.39 (changes the force map)" in before
        assert main(["params", *args, "--apply", "--yes", "--write", str(tmp_path)]) == 0
        out = capsys.readouterr().out
        changed = [line for line in out.splitlines() if line.startswith("uav1: set ")]
        assert len(changed) == 10, out
        assert "uav1: set MOT_THST_HOVER 0.39 -> 0.5" in changed
        assert main(["params", *args]) == 0
        assert "FAIL" not in capsys.readouterr().out
    assert read_param_file(tmp_path / "uav1.param")["RC3_MIN"] == 1000
    assert read_param_file(tmp_path / "uav1.config.param")["RC3_MIN"] == 1100


def test_apply_is_refused_while_a_vehicle_is_armed(pair) -> None:  # noqa: F811
    vehicles, links = pair
    values = read_params(links, [checked_names(v) for v in CONFIG.vehicles], timeout=5.0)
    streamer = RcStreamer(
        links, [level_channels(arducopter_params(v)) for v in CONFIG.vehicles], time.monotonic
    )
    arm_all(streamer, FAST)
    lines: list[str] = []
    try:
        assert streamer.run_until(lambda: all(k.health().armed for k in links), 3.0)
        code = apply_config(CONFIG, [0, 1], links, values, yes=True, echo=lines.append)
    finally:
        assert disarm_all(streamer)
    assert code == 1
    assert lines[-1] == "refused: uav1, uav2 armed (parameters are set on the ground, disarmed)"
    assert "  PILOT_Y_RATE 202.5 -> 180" in lines  # the plan was shown, nothing was set
    assert vehicles[0].firmware.params["PILOT_Y_RATE"] == 202.5
