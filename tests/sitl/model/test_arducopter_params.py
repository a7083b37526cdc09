"""The simulated firmware's parameter table (sitl/model/arducopter_params.py), the config's
sim.vehicles section and the truth the worlds build from it."""

from __future__ import annotations

import math

import pytest

from sitl.config import ConfigError, load_world_config
from sitl.model.arducopter import stabilize_targets
from sitl.model.arducopter_firmware import CopterFirmware
from sitl.model.arducopter_params import (
    FIRMWARE_DEFAULTS,
    FORCE_MAP_PARAMS,
    PARAM_TYPES,
    PARAM_UNITS,
    ParamError,
    air_density_ratio,
    config_params,
    density_compensation_gain,
    params_with,
    stored_value,
    vehicle_params,
)
from sitl.model.arducopter_vehicle import simulated_vehicle


def test_defaults_are_arducopters():
    d = FIRMWARE_DEFAULTS
    assert d["MOT_THST_HOVER"] == 0.35 and d["MOT_THST_EXPO"] == 0.65
    assert (d["MOT_SPIN_ARM"], d["MOT_SPIN_MIN"], d["MOT_SPIN_MAX"]) == (0.10, 0.15, 0.95)
    assert d["MOT_SPOOL_TIME"] == 0.5 and d["ANGLE_MAX"] == 3000 and d["ATC_ANGLE_BOOST"] == 1
    assert (d["RC3_MIN"], d["RC3_TRIM"], d["RC3_MAX"], d["RC3_DZ"]) == (1100, 1500, 1900, 30)
    assert d["RC1_DZ"] == d["RC2_DZ"] == d["RC4_DZ"] == 20 and d["RC5_DZ"] == 0
    assert (d["FS_THR_ENABLE"], d["FS_THR_VALUE"], d["RC_FS_TIMEOUT"]) == (1, 975, 1.0)
    assert (d["RC_OVERRIDE_TIME"], d["SYSID_MYGCS"], d["DISARM_DELAY"]) == (3.0, 255, 10)
    assert (d["LAND_SPEED"], d["LAND_REPOSITION"], d["SIMPLE"], d["ARMING_CHECK"]) == (50, 1, 0, 1)
    assert set(PARAM_UNITS) == set(PARAM_TYPES) == set(d)
    assert set(FORCE_MAP_PARAMS) <= set(d)
    assert PARAM_UNITS["ANGLE_MAX"] == "cdeg" and PARAM_TYPES["ANGLE_MAX"] == "INT16"


def test_stored_values_follow_the_parameter_types():
    assert stored_value("ANGLE_MAX", 4500.9) == 4500.0  # AP_Int16: truncated
    assert stored_value("DISARM_DELAY", 300) == 127.0  # AP_Int8 range
    assert stored_value("MOT_THST_HOVER", 0.1) == pytest.approx(0.1, abs=1e-8)
    assert stored_value("MOT_THST_HOVER", 0.1) != 0.1  # float32
    with pytest.raises(ValueError, match=r"^NO_SUCH: not an ArduCopter parameter"):
        params_with({"NO_SUCH": 1.0})
    with pytest.raises(ValueError, match=r"^ANGLE_MAX: must be finite"):
        params_with({"ANGLE_MAX": math.inf})


def test_values_beyond_a_parameter_type_are_refused_and_stored_values_never_raise():
    """A value the type cannot hold is a config error (quoted as given), never an
    OverflowError; the firmware's own store (PARAM_SET) clamps, float32 overflows to inf."""
    with pytest.raises(ParamError, match=r"^PILOT_Y_RATE: must fit its type REAL32 .*1e\+300$"):
        params_with({"PILOT_Y_RATE": 1e300})
    with pytest.raises(ParamError, match=r"^RC1_TRIM: must fit its type INT16 .*, got 40000$"):
        params_with({"RC1_TRIM": 40000})
    assert stored_value("PILOT_Y_RATE", 1e300) == math.inf
    assert stored_value("PILOT_Y_RATE", -1e300) == -math.inf
    assert stored_value("RC1_TRIM", 1e300) == 32767.0
    fw = CopterFirmware({"MOT_THST_HOVER": 0.5})
    assert fw.set_param("PILOT_Y_RATE", 1e300) == math.inf  # stored as the C cast gives


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("RC1_TRIM", -1500, "RC1_TRIM: need RC1_MIN < RC1_TRIM < RC1_MAX, got 1100 < -1500 < 1900"),
        ("RC1_MAX", 1000, "RC1_MAX: need RC1_MIN < RC1_TRIM < RC1_MAX, got 1100 < 1500 < 1000"),
        ("RC2_MIN", 1600, "RC2_MIN: need RC2_MIN < RC2_TRIM < RC2_MAX, got 1600 < 1500 < 1900"),
        ("RC3_DZ", 450, "RC3_DZ: 450 us does not fit the range 1100..1500..1900"),
        ("RCMAP_YAW", 9, "RCMAP_YAW: channel must be one of 1..8, got 9"),
        ("RCMAP_YAW", 2, "RCMAP_YAW: channel 2 is already another stick's"),
        ("ANGLE_MAX", 9000, "ANGLE_MAX: must be 1000..8000 cdeg (10..80 deg), got 9000"),
    ],
)
def test_the_model_names_the_parameter_that_breaks_it(name: str, value: float, message: str):
    with pytest.raises(ParamError) as err:
        vehicle_params(params_with({name: value}), 32.0, {name: value})
    assert str(err.value) == message and err.value.name == name
    with pytest.raises(ConfigError) as cerr:
        load_world_config(None, [f"sim.vehicles.1.params.{name}={value}"])
    assert str(cerr.value) == f"sim.vehicles.1.params.{message}"


def test_an_unset_vehicle_gives_30_percent_less_thrust_at_mid_stick():
    """The issue's point 5: MOT_THST_HOVER left at 0.35 while the config assumes 0.5."""
    mid = (1500, 1500, 1500, 1500)
    unset = stabilize_targets(mid, vehicle_params(params_with(), 32.0)).throttle
    setup = stabilize_targets(mid, vehicle_params(params_with({"MOT_THST_HOVER": 0.5}), 32.0))
    assert unset == pytest.approx(0.35) and setup.throttle == pytest.approx(0.5)
    assert 1.0 - unset / setup.throttle == pytest.approx(0.30)


def test_a_transmitter_calibration_cuts_the_lean_gain():
    """RC ranges 982/1494/2006 instead of 1100/1500/1900: a 100 us stick beyond trim leans
    (100 - 20) / (2006 - 1514) instead of (100 - 20) / (1900 - 1520) of ANGLE_MAX: 23 % less
    (norm_input_dz; the issue's "21 %" is the ratio of the half ranges, 400 / 512)."""
    cal = {
        f"RC{n}_{k}": v for n in (1, 2) for k, v in (("MIN", 982), ("TRIM", 1494), ("MAX", 2006))
    }
    stick = (1500, 1600, 1500, 1500)
    default = stabilize_targets(stick, vehicle_params(params_with(), 32.0)).pitch
    calibrated = stabilize_targets(
        (1500, 1594, 1500, 1500), vehicle_params(params_with(cal), 32.0)
    ).pitch
    assert calibrated / default == pytest.approx(380 / 492, rel=1e-3)


def test_config_params_round_trip_through_vehicle_params():
    cfg = load_world_config(None)
    for k, v in enumerate(cfg.vehicles):
        assumed = config_params(v)
        truth = simulated_vehicle(cfg, k)
        for name, value in assumed.items():
            assert truth.params[name] == pytest.approx(value, abs=1e-3), name
        model = vehicle_params(params_with(assumed), v.thrust_max)
        assert model.hover_throttle == v.hover_throttle
        assert model.angle_max == pytest.approx(v.angle_max, abs=1e-5)
        assert model.roll.dead_zone == v.rc.roll.dead_zone == 20


def test_air_density_compensation_raises_thrust_at_altitude():
    """AP_MotorsMulticopter::get_compensation_gain: +3 % at 300 m, +10 % at 1000 m."""
    assert 1.0 / air_density_ratio(300.0) == pytest.approx(1.03, abs=0.005)
    assert 1.0 / air_density_ratio(1000.0) == pytest.approx(1.10, abs=0.005)
    assert density_compensation_gain(air_density_ratio(0.0)) == 1.0
    assert density_compensation_gain(0.4) == 2.0 and density_compensation_gain(0.2) == 1.0
    cfg = load_world_config(None, ["sim.field_elevation=300"])
    high = simulated_vehicle(cfg, 0)
    low = simulated_vehicle(load_world_config(None), 0)
    mid = (1500, 1500, 1500, 1500)
    ratio = stabilize_targets(mid, high.model).throttle / stabilize_targets(mid, low.model).throttle
    assert ratio == pytest.approx(1.03, abs=0.005)
    fw = CopterFirmware({"MOT_THST_HOVER": 0.5}, field_elevation=1000.0)
    assert fw.output().compensation == pytest.approx(1.10, abs=0.005)


def test_sim_vehicles_config_is_validated_with_one_line_errors():
    with pytest.raises(ConfigError) as err:
        load_world_config(None, ["sim.vehicles.0.params.MOT_THST_HOVR=0.5"])
    assert str(err.value) == (
        "sim.vehicles.0.params.MOT_THST_HOVR: not an ArduCopter parameter this vehicle has"
    )
    with pytest.raises(ConfigError, match=r"^sim\.vehicles\.1\.params\.RC1_TRIM: need RC1_MIN <"):
        load_world_config(None, ["sim.vehicles.1.params.RC1_TRIM=2000"])
    with pytest.raises(ConfigError, match=r"^sim\.vehicles\.0\.receiver\.throttle: must be >="):
        load_world_config(None, ["sim.vehicles.0.receiver={throttle: 100}"])


def test_a_missing_entry_is_a_vehicle_nobody_set_up():
    cfg = load_world_config(None, ["sim.vehicles=[]", "sim.thrust_max=[30.0, 31.0]"])
    truth = simulated_vehicle(cfg, 1)
    assert truth.params["MOT_THST_HOVER"] == 0.35 and truth.receiver is None
    assert truth.params["SYSID_THISMAV"] == 2 and truth.thrust_max == 31.0
    cfg = load_world_config(
        None, ["sim.vehicles.0.receiver={throttle: 1000}", "sim.vehicles.0.thrust_max=28.0"]
    )
    truth = simulated_vehicle(cfg, 0)
    assert truth.receiver is not None and truth.receiver[:5] == (1500, 1500, 1000, 1500, 1500)
    assert truth.thrust_max == 28.0


def test_a_thrust_expo_mismatch_bends_thrust_against_throttle():
    """AP_Motors_Thrust_Linearization linearises with MOT_THST_EXPO; propulsion with another
    curve (sim.vehicles[k].thrust_expo) no longer gives thrust proportional to throttle."""
    from sitl.model.arducopter import (
        BatteryParams,
        actuator_thrust,
        delivered_thrust,
        thrust_actuator,
    )

    for e in (-0.5, 0.0, 0.3, 0.65, 1.0):
        for thrust in (0.0, 0.1, 0.35, 0.5, 1.0):
            assert actuator_thrust(thrust_actuator(thrust, e), e) == pytest.approx(thrust)
    battery = BatteryParams(0.0, 12.6, 10.5, 12.0)
    matched = simulated_vehicle(load_world_config(None), 0)
    assert matched.model.true_thrust_expo is None  # 0.65 motors, MOT_THST_EXPO 0.65
    assert delivered_thrust(0.5, 0.0, matched.model, battery) == 16.0
    cfg = load_world_config(None, ["sim.vehicles.0.params.MOT_THST_EXPO=0.5"])
    wrong = simulated_vehicle(cfg, 0)
    assert wrong.model.true_thrust_expo == 0.65
    # the firmware takes the curve for flatter than it is: the actuator is set too low
    a = thrust_actuator(0.5, 0.5)
    assert delivered_thrust(0.5, 0.0, wrong.model, battery) == pytest.approx(
        32.0 * (0.35 * a + 0.65 * a * a)
    )
    assert delivered_thrust(0.5, 0.0, wrong.model, battery) < 16.0
    assert delivered_thrust(1.0, 0.0, wrong.model, battery) == pytest.approx(32.0)
