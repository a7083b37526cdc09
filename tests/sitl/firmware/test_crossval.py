"""Cross-validation: the simulated ArduCopter (sitl/model/) and ArduPilot's own firmware fly
the same scenarios over MAVLink (groundstation/sim/crossval.py), and the simulated vehicle
stays within the tolerances docs/firmware-in-the-loop.md states (`crossval.TOLERANCES`):
arming refused without RC and after, arming to lift-off, thrust at hover and 20 % above,
the steady lean and the effective k_theta, the radio failsafe's LAND after the overrides
stop, LAND's pause, descent and disarm, in the vehicles' own words.

Needs ARDUPILOT_ARDUCOPTER (skips without); about 1.5 minutes of wall-clock time."""

from __future__ import annotations

import pytest

from groundstation.sim.crossval import (
    FirmwareBench,
    PythonBench,
    crossval_config,
    differences,
    fly_scenarios,
    format_table,
)
from tests.support.firmware import arducopter_binary, firmware_processes

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("firmware")]


def test_the_simulated_vehicle_flies_the_scenarios_as_the_firmware() -> None:
    binary = arducopter_binary()
    config = crossval_config()
    said: list[str] = []
    with PythonBench(config) as bench:
        model = fly_scenarios(bench, config, echo=said.append)
    with FirmwareBench(config, binary, echo=said.append) as bench:
        firmware = fly_scenarios(bench, config, echo=said.append)
    assert firmware_processes() == []
    print(format_table([model, firmware]))  # the docs' table, with -s
    # the firmware's own words, as docs/firmware-in-the-loop.md quotes them
    assert firmware.refused == "Arm: RC not found" and firmware.armed
    assert firmware.modes == ["STABILIZE", "LAND"]
    assert firmware.texts[0] == "Radio Failsafe" and firmware.texts[-1] == "Disarming motors"
    assert differences(model, firmware) == [], said
