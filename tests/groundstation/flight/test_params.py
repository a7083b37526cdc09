"""The pre-flight parameter check and the .param file."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink.mavparm import MAVParmDict

from groundstation.config import load_config, with_overrides
from groundstation.flight.params import (
    check_params,
    config_overrides,
    expected_params,
    failsafe_summary,
    format_param_file,
    pair_findings,
    read_param_file,
)
from groundstation.flight.sequence import failsafe_lines, param_checks
from sitl.model.arducopter_params import FIRMWARE_DEFAULTS, params_with

CONFIG = load_config(None)


def _vehicle_as_config(**changes: float) -> dict[str, float]:
    """A vehicle set up exactly as the packaged config describes uav1, then `changes`."""
    values = params_with(dict(expected_params(CONFIG, 0)))
    values.update(changes)
    return values


def _failures(values: dict[str, float], config=CONFIG, k: int = 0) -> list[str]:
    return [f.detail for f in check_params(config, k, values) if not f.passed]


def test_a_vehicle_set_up_as_the_config_passes() -> None:
    found = check_params(CONFIG, 0, _vehicle_as_config())
    assert [f for f in found if not f.passed] == []
    lines = param_checks(CONFIG, [_vehicle_as_config(), _vehicle_as_config()])
    assert [c.name for c in lines] == ["params uav1", "params uav2"]
    assert all(c.passed for c in lines)
    silent = param_checks(CONFIG, [_vehicle_as_config(), {}])
    assert [(c.name, c.passed, c.detail) for c in silent][-1] == (
        "params uav2",
        False,
        "no PARAM_VALUE in 5 s",
    )


def test_hover_throttle_and_rc_range_mismatches_name_both_values() -> None:
    # a vehicle nobody set up: MOT_THST_HOVER 0.35 against the config's 0.5
    fails = _failures(dict(FIRMWARE_DEFAULTS))
    assert "MOT_THST_HOVER: config 0.5, vehicle 0.35 (changes the force map)" in fails
    # a transmitter calibration: 982/1494/2006 on the roll channel
    fails = _failures(_vehicle_as_config(RC1_MIN=982, RC1_TRIM=1494, RC1_MAX=2006))
    assert fails == [
        "RC1_MIN: config 1100, vehicle 982 (changes the force map)",
        "RC1_TRIM: config 1500, vehicle 1494 (changes the force map)",
        "RC1_MAX: config 1900, vehicle 2006 (changes the force map)",
    ]
    # a learned hover within 0.005 is the same map (the integral takes the rest)
    assert _failures(_vehicle_as_config(MOT_THST_HOVER=0.503)) == []


@pytest.mark.parametrize(
    ("changes", "expect"),
    [
        ({"MOT_THST_EXPO": 0.5}, "MOT_THST_EXPO: config 0.65, vehicle 0.5 (changes the force map)"),
        ({"ANGLE_MAX": 4500}, "ANGLE_MAX: config 3000, vehicle 4500 (changes the force map)"),
        ({"ATC_ANGLE_BOOST": 0}, "ATC_ANGLE_BOOST: config 1, vehicle 0 (changes the force map)"),
        ({"SIMPLE": 1}, "SIMPLE: config 0, vehicle 1 (changes the force map)"),
        ({"SYSID_MYGCS": 254}, "SYSID_MYGCS: config 255, vehicle 254 (changes the failsafes)"),
        ({"RC_OVERRIDE_TIME": 0}, "RC_OVERRIDE_TIME: vehicle 0, need > 0 (changes the failsafes)"),
        (
            {"RC_OVERRIDE_TIME": -1},
            "RC_OVERRIDE_TIME: vehicle -1, need > 0 (changes the failsafes)",
        ),
        (
            {"FS_THR_ENABLE": 0},
            "FS_THR_ENABLE: vehicle 0, need the radio failsafe on (1) (changes the failsafes)",
        ),
        (
            {"FS_THR_VALUE": 1095},
            "FS_THR_VALUE: vehicle 1095, need 910 .. RC3_MIN - 10 (1090) (changes the failsafes)",
        ),
        ({"DISARM_DELAY": 2}, "DISARM_DELAY: vehicle 2, need 0 or > 3 s (changes the failsafes)"),
        (
            {"BATT_MONITOR": 0},
            "BATT_MONITOR: vehicle 0, need a battery monitor (the battery failsafe) "
            "(changes the failsafes)",
        ),
        (
            {"BATT_LOW_TIMER": 0},
            "BATT_LOW_TIMER: vehicle 0, need > 0: 0 turns the battery failsafe off "
            "(changes the failsafes)",
        ),
        (
            {"BATT_LOW_VOLT": 0},
            "BATT_LOW_VOLT: vehicle 0, need > 0: the battery failsafe's threshold "
            "(changes the failsafes)",
        ),
    ],
)
def test_force_map_and_failsafe_mismatches_fail(changes: dict, expect: str) -> None:
    assert _failures(_vehicle_as_config(**changes)) == [expect]


def test_warnings_do_not_fail_and_missing_values_do() -> None:
    found = check_params(CONFIG, 0, _vehicle_as_config(RC_FS_TIMEOUT=2.0, ARMING_CHECK=0))
    assert {f.name for f in found} == {"RC_FS_TIMEOUT", "ARMING_CHECK"}
    assert all(f.passed and f.detail.endswith("(warning)") for f in found)
    values = _vehicle_as_config()
    del values["MOT_THST_HOVER"], values["FS_THR_ENABLE"]
    assert _failures(values) == [
        "MOT_THST_HOVER: config 0.5, vehicle missing (changes the force map)",
        "FS_THR_ENABLE: vehicle missing (changes the failsafes)",
    ]


def test_the_gcs_failsafes_settings_and_the_voltage_source_are_warnings() -> None:
    found = check_params(
        CONFIG, 0, _vehicle_as_config(FS_GCS_ENABLE=5, FS_GCS_TIMEOUT=1, BATT_FS_VOLTSRC=1)
    )
    assert [(f.name, f.passed) for f in found] == [
        ("BATT_FS_VOLTSRC", True),
        ("FS_GCS_TIMEOUT", True),
    ]
    assert found[1].detail == (
        "FS_GCS_TIMEOUT: vehicle 1, need >= 2 s, the firmware's range (GCS seen: our "
        "HEARTBEAT or RC override) (warning)"
    )
    assert check_params(CONFIG, 0, _vehicle_as_config(FS_GCS_TIMEOUT=1)) == []  # GCS fs off
    assert [f.name for f in check_params(CONFIG, 0, _vehicle_as_config(FS_GCS_ENABLE=9))] == [
        "FS_GCS_ENABLE"
    ]


def test_the_pair_must_land_at_one_speed() -> None:
    same = [_vehicle_as_config(), _vehicle_as_config(LAND_SPEED=50.5)]
    assert pair_findings(CONFIG, same) == []
    lines = param_checks(CONFIG, [_vehicle_as_config(), _vehicle_as_config(LAND_SPEED=30)])
    assert [(c.name, c.passed, c.detail) for c in lines][-1] == (
        "param pair",
        False,
        "LAND_SPEED: uav1 50, uav2 30 cm/s (the pair lands at one speed: the bar would tilt)",
    )


def test_each_vehicles_own_failsafes_are_said_in_words() -> None:
    assert failsafe_summary(_vehicle_as_config()) == (
        "off (FS_GCS_ENABLE 0)",
        "below BATT_LOW_VOLT 10.5 V for > 10 s: the pair lands; the vehicle itself: nothing "
        "(BATT_FS_LOW_ACT 0)",
    )
    gcs, battery = failsafe_summary(
        _vehicle_as_config(
            FS_GCS_ENABLE=1, FS_GCS_TIMEOUT=3, BATT_FS_LOW_ACT=1, BATT_CRT_VOLT=10.0,
            BATT_FS_CRT_ACT=5,
        )
    )  # fmt: skip
    assert gcs == (
        "RTL -> LAND (no position; 4 s pause) 3 s after our last HEARTBEAT or RC override "
        "(FS_GCS_ENABLE 1)"
    )
    assert battery.endswith(
        "the vehicle itself: LAND (4 s pause) (BATT_FS_LOW_ACT 1); below BATT_CRT_VOLT 10 V: "
        "disarm (terminate)"
    )
    lines = failsafe_lines(CONFIG, [_vehicle_as_config(), {}])
    assert [(c.name, c.passed) for c in lines] == [
        ("gcs failsafe uav1", True),
        ("batt failsafe uav1", True),
    ]


def test_masters_renamed_parameters_are_read() -> None:
    values = _vehicle_as_config()
    del values["ANGLE_MAX"], values["SYSID_MYGCS"]
    values["ATC_ANGLE_MAX"] = 30.0  # degrees on master
    values["MAV_GCS_SYSID"] = 255.0
    assert _failures(values) == []
    values["ATC_ANGLE_MAX"] = 35.0
    assert _failures(values) == ["ANGLE_MAX: config 3000, vehicle 3500 (changes the force map)"]


def test_the_config_can_name_other_expected_values() -> None:
    config = with_overrides(CONFIG, ["preflight.params.MOT_THST_EXPO=0.7"])
    assert _failures(_vehicle_as_config(MOT_THST_EXPO=0.7), config) == []
    assert _failures(_vehicle_as_config(), config) == [
        "MOT_THST_EXPO: config 0.7, vehicle 0.65 (changes the force map)"
    ]


def test_a_config_made_from_the_vehicle_passes_its_check() -> None:
    vehicle = dict(FIRMWARE_DEFAULTS)
    vehicle.update(RC1_MIN=982, RC1_TRIM=1494, RC1_MAX=2006, ANGLE_MAX=3500)
    made = with_overrides(CONFIG, config_overrides(vehicle, 0))
    assert made.vehicles[0].hover_throttle == pytest.approx(0.35)
    assert made.vehicles[0].angle_max == pytest.approx(math.radians(35.0), abs=1e-6)
    assert made.vehicles[0].rc.roll.min == 982
    assert _failures(vehicle, made) == []


def test_param_file_is_read_by_pymavlink_and_by_us(tmp_path: Path) -> None:
    values = {"MOT_THST_HOVER": 0.35, "RC1_MIN": 982.0, "ANGLE_MAX": 3000.0}
    path = tmp_path / "uav1.param"
    path.write_text(format_param_file(values, header="uav1 (sysid 1)"))
    text = path.read_text().splitlines()
    assert text == ["# uav1 (sysid 1)", "ANGLE_MAX,3000", "MOT_THST_HOVER,0.35", "RC1_MIN,982"]
    # MAVProxy's loader (pymavlink mavparm) reads it
    parm = MAVParmDict()
    assert parm.load(str(path), use_excludes=False)
    assert dict(parm) == pytest.approx(values)
    # and we read MAVProxy's own `param save` format ("NAME  VALUE")
    parm.save(str(tmp_path / "saved.param"))
    assert read_param_file(tmp_path / "saved.param") == pytest.approx(values)
    assert read_param_file(path) == pytest.approx(values)
    (tmp_path / "bad.param").write_text("MOT_THST_HOVER,0.35\nRC1_MIN\n")
    with pytest.raises(ValueError, match=r"bad.param:2: expected NAME,VALUE"):
        read_param_file(tmp_path / "bad.param")
