"""The parts of ArduCopter's firmware a ground station meets, as a clocked state machine.

`CopterFirmware` is one vehicle's flight code between its inputs (RC overrides from a GCS, an
optional RC receiver, arm / mode commands, the physics' "resting on the ground" and altitude)
and its outputs (attitude and throttle targets for the motors, STATUSTEXT lines). It owns no
sockets (sitl/wire/mavlink_vehicle.py serves it on MAVLink) and no physics
(sitl/world/realtime.py turns its targets into thrust). Each behaviour follows the firmware
(ArduCopter 4.5; files and functions named where they are used):

- RC input: ``RC_Channels::read_input`` / ``RC_Channel::update`` (an override while
  ``has_override``; else the receiver if one was ever seen; else ``radio_in`` is left as it
  was: the last sticks are held), ``RC_Channel::has_override`` (RC_OVERRIDE_TIME per
  channel), ``GCS_MAVLINK::handle_rc_channels_override`` (0 / UINT16_MAX / UINT16_MAX-1).
- Radio failsafe: ``Copter::read_radio`` (RC_FS_TIMEOUT after the last frame, armed or once
  RC was seen), ``set_throttle_and_failsafe`` (3 frames below FS_THR_VALUE),
  ``failsafe_radio_on_event`` / ``should_disarm_on_failsafe`` / ``announce_failsafe``
  (events.cpp), ``set_mode_RTL_or_land_with_pause`` (RTL needs a position: LAND with
  ``set_mode_land_with_pause``).
- Arming: ``AP_Arming::arm`` ("Arm: " prefix while arming), ``AP_Arming_Copter::
  rc_throttle_failsafe_checks`` ("RC not found", "Throttle below failsafe"),
  ``AP_Arming_Copter::arm_checks`` ("Throttle too high"), ``AP_Arming::rc_arm_checks``
  ("Roll (RC1) is not neutral"); ARMING_DELAY_SEC with the motor interlock off
  (``Copter::motors_output``); GCS disarm only when landed (``AP_Arming_Copter::disarm``).
- Motors: ``AP_MotorsMulticopter::output_logic`` (SHUT_DOWN, GROUND_IDLE, SPOOLING_UP over
  MOT_SPOOL_TIME, THROTTLEUNLIMITED, SPOOLING_DOWN), ``output_armed_stabilizing`` (throttle
  times ``get_compensation_gain``, capped by the spool's ``_throttle_thrust_max``).
- Modes: STABILIZE (``ModeStabilize::run``: spool desired from ``throttle_zero``, the
  model's ``stabilize_targets``), LAND without a position source (``ModeLand::nogps_run``:
  level attitude plus the pilot's lean unless in radio failsafe, the 4 s pause, then
  ``land_run_vertical_control``'s descent at LAND_SPEED; no horizontal damping).
- GCS failsafe: ``Copter::failsafe_gcs_check`` (events.cpp, in the 3.3 Hz
  ``three_hz_loop``): FS_GCS_ENABLE != 0, the GCS seen once, then FS_GCS_TIMEOUT s without it;
  "seen" is a HEARTBEAT or an RC_CHANNELS_OVERRIDE from SYSID_MYGCS (GCS_Common.cpp
  ``handle_heartbeat``, ``handle_rc_channels_override``: ``sysid_mygcs_seen``), given by the
  endpoint through `gcs_seen`. ``failsafe_gcs_on_event`` clears the overrides and takes the
  FS_GCS_ENABLE action; "GCS Failsafe Cleared" when the GCS is back.
- Battery failsafe: the pack voltage (`battery_sample`, every physics step) is read at 10 Hz
  as the mean of its samples (``Copter::update_batt_compass``, ``AP_BattMonitor_Analog::read``
  ``voltage_average``; what SYS_STATUS reports), judged by `sitl.model.battery_monitor`
  (BATT_LOW_VOLT, BATT_CRT_VOLT, BATT_LOW_TIMER) while armed, and acted on as
  ``Copter::handle_battery_failsafe`` does (BATT_FS_LOW_ACT / BATT_FS_CRT_ACT); the pre-arm
  check refuses a low pack (``AP_BattMonitor_Backend::arming_checks``).
- ``set_throttle_zero_flag`` (radio.cpp, 400 ms debounce), ``update_land_detector``
  (land_detector.cpp, 1 s at the lower throttle limit at rest), ``auto_disarm_check``
  (motors.cpp, DISARM_DELAY), ``update_auto_armed``.

Beside it: what it reads and the failsafes on that (sitl/model/arducopter_inputs.py: RC, radio,
GCS and battery failsafes), the failsafe events (sitl/model/arducopter_failsafe.py), the
battery failsafe's rule (sitl/model/battery_monitor.py), the motors' spool logic
(sitl/model/arducopter_motors.py), the parameter table (sitl/model/arducopter_params.py) and a
simulated vehicle's truth from a config (sitl/model/arducopter_vehicle.py).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sitl.model.arducopter import (
    ArduCopterParams,
    angle_boost,
    lean_angles,
    pilot_desired_throttle,
)
from sitl.model.arducopter_failsafe import (
    LAND_PRIORITY,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    FailsafeAction,
    should_disarm_on_failsafe,
)
from sitl.model.arducopter_inputs import FirmwareInputs
from sitl.model.arducopter_motors import (
    GROUND_IDLE,
    SHUT_DOWN,
    UNLIMITED,
    SpoolState,
    output_logic,
)
from sitl.model.arducopter_params import (
    air_density_ratio,
    density_compensation_gain,
    params_with,
    stored_value,
    vehicle_params,
)
from sitl.model.arducopter_vehicle import RC_CHANNEL_COUNT
from sitl.model.battery_monitor import (
    NONE,
    BatteryFailsafe,
    BatteryLimits,
)

__all__ = [
    "ARMING_DELAY_SEC",
    "BATTERY_READ_PERIOD",
    "GCS_CHECK_PERIOD",
    "LAND_WITH_DELAY",
    "MODES",
    "CopterFirmware",
    "FirmwareOutput",
]

ARMING_DELAY_SEC = 2.0  # ArduCopter/config.h ARMING_DELAY_SEC: motors held after arming
LAND_WITH_DELAY = 4.0  # ArduCopter/config.h LAND_WITH_DELAY_MS: the failsafe LAND's pause
LAND_DETECTOR_TRIGGER = 1.0  # land_detector.cpp LAND_DETECTOR_TRIGGER_SEC
GCS_CHECK_PERIOD = 1.0 / 3.3  # s: Copter::three_hz_loop runs failsafe_gcs_check
BATTERY_READ_PERIOD = 0.1  # s: Copter::update_batt_compass, 10 Hz
MODES = {"STABILIZE": 0, "RTL": 6, "LAND": 9}


@dataclass(frozen=True)
class FirmwareOutput:
    """What the firmware asks of the motors now.

    armed, mode.  spool: the motors' spool state (AP_Motors::SpoolState name).
    roll, pitch: rad, NED body attitude targets.  yaw_rate: rad/s, NED.
    throttle: motor throttle 0..1 (STABILIZE: pilot throttle, angle boost, density
    compensation, capped by the spool), valid when climb_rate is None.
    climb_rate: m/s (up) the altitude controller tracks (LAND descending or paused), or None.
    throttle_limit: the spool's ceiling on the motor throttle (0 while stopped or idling).
    compensation: the density compensation gain the altitude controller's throttle gets.
    """

    armed: bool
    mode: str
    spool: str
    roll: float
    pitch: float
    yaw_rate: float
    throttle: float
    climb_rate: float | None
    throttle_limit: float
    compensation: float


class CopterFirmware(FirmwareInputs):
    """One vehicle's ArduCopter flight code (see the module docstring).

    params: parameter overrides (firmware names and units; unset = FIRMWARE_DEFAULTS).
    receiver: the 18 PWM values a fitted RC receiver delivers (`receiver_channels`), or None
        for no receiver (the default).
    thrust_max: N, the true full-throttle thrust (only for the STABILIZE model's table).
    field_elevation: m AMSL, sets the barometer's air density ratio.
    now: the boot time, s.
    """

    def __init__(
        self,
        params: Mapping[str, float] | None = None,
        receiver: Sequence[int] | None = None,
        *,
        thrust_max: float = 32.0,
        field_elevation: float = 0.0,
        now: float = 0.0,
    ) -> None:
        self.params = params_with(params)
        self._thrust_max = thrust_max
        self._vp = vehicle_params(self.params, thrust_max)
        if receiver is not None and len(receiver) != RC_CHANNEL_COUNT:
            raise ValueError(f"receiver: expected {RC_CHANNEL_COUNT} PWM values")
        self.receiver = None if receiver is None else tuple(int(v) for v in receiver)
        self.compensation = density_compensation_gain(air_density_ratio(field_elevation))
        self.texts: list[tuple[int, str]] = []
        self._now = now
        self.radio_in = [0] * RC_CHANNEL_COUNT
        self._ovr_value = [0] * RC_CHANNEL_COUNT
        self._ovr_time = [-math.inf] * RC_CHANNEL_COUNT
        self._new_overrides = False
        self.has_had_override = False
        self._rc_present = False  # ap.rc_receiver_present: any RC input seen (radio.cpp)
        self._last_radio_update = now
        self.failsafe_radio = False
        self._fs_counter = 0
        self.throttle_zero = True
        self._last_nonzero_throttle = -math.inf
        self.armed = False
        self._arm_time = -math.inf
        self.in_arming_delay = False
        self.auto_armed = False
        self.mode = "STABILIZE"
        self.land_pause = False
        self._land_start = now
        self._descent_start = now  # when LAND's descent began (after its pause)
        self.land_complete = True
        self._landed_since: float | None = None
        self._auto_disarm_begin = now
        self.spool = SHUT_DOWN
        self._spin_up_ratio = 0.0
        self._thrust_max_ramp = 0.0
        self._throttle = 0.0  # the attitude controller's throttle demand (pre-compensation)
        self._on_ground = True
        self._altitude = 0.0
        self._home_altitude = 0.0
        self._targets = (0.0, 0.0, 0.0)
        self.failsafe_gcs = False
        self._gcs_last_seen: float | None = None  # sysid_myggcs_last_seen_time_ms (0: never)
        self._next_gcs_check = now
        self.battery = BatteryFailsafe(BatteryLimits.from_params(self.params))
        self.battery_voltage = 0.0  # V, the last 10 Hz reading (0: none yet)
        self._volt_sum, self._volt_count = 0.0, 0
        self._volt_last = 0.0  # V, the last sample (the pack's voltage while no new one came)
        self._next_battery_read = now
        self._battery_priority = math.inf  # AP_BattMonitor::_highest_failsafe_priority

    # --- parameters -------------------------------------------------------------------------
    def set_param(self, name: str, value: float) -> float | None:
        """PARAM_SET: store `value` as the firmware stores it; returns the stored value, or
        None for a name the vehicle does not have or a value the model rejects."""
        if name not in self.params or not math.isfinite(value):
            return None
        trial = dict(self.params)
        trial[name] = stored_value(name, value)
        try:
            vp = vehicle_params(trial, self._thrust_max)
        except ValueError:
            return None
        self.params, self._vp = trial, vp
        if name.startswith("BATT_"):
            self.battery.limits = BatteryLimits.from_params(trial)
        return trial[name]

    @property
    def model(self) -> ArduCopterParams:
        """The STABILIZE model of the current parameters (sitl/model/arducopter.py)."""
        return self._vp

    def param(self, name: str) -> float:
        """A parameter's current value."""
        return self.params[name]

    def _should_disarm(self) -> bool:
        return should_disarm_on_failsafe(
            self.in_arming_delay, self.mode, self.throttle_zero, self.land_complete
        )

    def _landing(self) -> dict[str, Any]:
        """What a failsafe event reads of a landing in progress (`failsafe_event`)."""
        return {
            "landing": self.mode == "LAND",  # flightmode->is_landing()
            "battery_lands": self.battery.level != NONE and self._battery_priority <= LAND_PRIORITY,
            "options": int(self.params["FS_OPTIONS"]),
        }

    def _apply(self, action: FailsafeAction, now: float) -> None:
        """A failsafe event's announcement and action (sitl/model/arducopter_failsafe.py)."""
        for severity, text in action.texts:
            self._text(severity, text)
        if action.disarm:
            self._disarm()
        if action.land:
            self._set_mode_land_with_pause(now)

    # --- modes and arming -------------------------------------------------------------------
    def _set_mode_land_with_pause(self, now: float) -> None:
        """Copter::set_mode_land_with_pause: LAND, descent held for LAND_WITH_DELAY."""
        self._enter_mode("LAND", now)
        self.land_pause = True

    def _enter_mode(self, name: str, now: float) -> None:
        if name == "LAND" and self.mode != "LAND":  # ModeLand::init
            self._land_start = self._descent_start = now
            self.land_pause = False
        self.mode = name

    def set_mode(self, name: str, now: float) -> bool:
        """A GCS mode change (Copter::set_mode): STABILIZE and LAND; RTL needs a position."""
        if name == "RTL":
            self._text(MAV_SEVERITY_WARNING, "Mode change to RTL failed: requires position")
            return False
        if name not in ("STABILIZE", "LAND"):
            return False
        self._enter_mode(name, now)
        return True

    def arm(self, now: float, checks: bool = True) -> bool:
        """AP_Arming_Copter::arm (MAVLink method): the pre-arm and arm checks unless forced,
        their failures as "Arm: ..." STATUSTEXT; then the arming delay starts."""
        if self.armed:
            return True
        if checks and self.params["ARMING_CHECK"] != 0:
            failures = self._arm_failures()
            for reason in failures:
                self._text(MAV_SEVERITY_CRITICAL, f"Arm: {reason}")
            if failures:
                return False
        self.armed = True
        self._arm_time = now
        self.in_arming_delay = True
        self.auto_armed = False
        self._home_altitude = self._altitude
        self._auto_disarm_begin = now
        self._text(MAV_SEVERITY_INFO, "Arming motors")
        return True

    def _arm_failures(self) -> list[str]:
        """The failing checks as the firmware reports them: every failing pre-arm check
        (AP_Arming_Copter::pre_arm_checks ANDs them all), else the arm checks (copter's
        throttle checks stop at the first, AP_Arming::rc_arm_checks lists every stick)."""
        if self.mode == "LAND":
            return ["LAND mode not armable"]  # ModeLand::allows_arming is false
        pre = []
        thr_min = self._vp.throttle.min
        fs_value = self.params["FS_THR_VALUE"]
        if self.params["FS_THR_ENABLE"]:
            # AP_Arming_Copter::parameter_checks: RC3_MIN above FS_THR_VALUE + 10, >= 910
            if thr_min <= fs_value + 10 or fs_value < 910:
                pre.append("Check FS_THR_VALUE")
            # AP_Arming_Copter::rc_throttle_failsafe_checks
            if self.receiver is None and not self.has_had_override:
                pre.append("RC not found")
            elif self._channel_pwm("throttle") < fs_value:
                pre.append("Throttle below failsafe")
        battery = self._battery_arming_failure()
        if battery:
            pre.append(battery)
        if pre:
            return pre
        # AP_Arming_Copter::arm_checks: in manual-throttle modes the throttle must be zero
        if self._control_in("throttle") > 0:
            return ["Throttle too high"]
        # AP_Arming::rc_arm_checks (only with input in the last second)
        failed = []
        if self._now - self._last_radio_update <= 1.0 and self._rc_present:
            for stick, name in (("roll", "Roll"), ("pitch", "Pitch"), ("yaw", "Yaw")):
                if self._control_in(stick) != 0.0:
                    failed.append(f"{name} (RC{getattr(self._vp, stick).channel}) is not neutral")
        return failed

    def _battery_arming_failure(self) -> str:
        """AP_BattMonitor_Backend::arming_checks, voltage part (the first failing one, as
        its chain of update_check reports it), or "" when the pack may arm."""
        if not self.params["BATT_MONITOR"]:
            return ""
        v, lim = self.battery_voltage, self.battery.limits
        arm_volt = self.params["BATT_ARM_VOLT"]
        for failed, text in (
            (arm_volt > 0 and v < arm_volt, "below minimum arming voltage"),
            (0 < v < lim.low_voltage, "low voltage failsafe"),
            (0 < v < lim.critical_voltage, "critical voltage failsafe"),
            (0 < lim.low_voltage < lim.critical_voltage, "voltage failsafe critical > low"),
        ):
            if failed:
                return f"Battery 1 {text}"
        return ""

    def disarm(self, forced: bool = False) -> bool:
        """A GCS disarm (AP_Arming_Copter::disarm): refused while not landed unless forced."""
        if not self.armed:
            return True
        if not forced and not self.land_complete:
            return False
        self._disarm()
        return True

    def _disarm(self) -> None:
        if self.armed:
            self._text(MAV_SEVERITY_INFO, "Disarming motors")
        self.armed = False
        self.in_arming_delay = False
        self.auto_armed = False

    # --- the main loop ----------------------------------------------------------------------
    def update(self, now: float, on_ground: bool, altitude: float) -> None:
        """One pass of the scheduler at `now` (s): read the radio, update the arming delay,
        run the mode, the motors' spool logic, the land detector and auto-disarm.
        on_ground: the vehicle rests on the ground (the land detector's sensors);
        altitude: m, up (the barometer)."""
        dt = max(now - self._now, 0.0)
        self._now = now
        self._on_ground = bool(on_ground)
        self._altitude = float(altitude)
        self._read_radio(now)
        if now >= self._next_battery_read:
            self._next_battery_read = max(self._next_battery_read + BATTERY_READ_PERIOD, now)
            self._read_battery(now)
        if now >= self._next_gcs_check:
            self._next_gcs_check = max(self._next_gcs_check + GCS_CHECK_PERIOD, now)
            self._failsafe_gcs_check(now)
        if self.in_arming_delay and (not self.armed or now - self._arm_time > ARMING_DELAY_SEC):
            self.in_arming_delay = False
        self._update_auto_armed()
        self._targets = self._mode_targets()
        desired = self._desired_spool()
        self._output_logic(desired, dt)
        if self.mode == "LAND" and self.land_pause and now - self._land_start >= LAND_WITH_DELAY:
            self.land_pause = False
            self._descent_start = now
        self._update_land_detector(now)
        if self.mode == "LAND" and self.land_complete and self.spool == GROUND_IDLE:
            self._disarm()  # ModeLand::nogps_run: disarm once landed and idling
        self._auto_disarm_check(now)

    def _update_auto_armed(self) -> None:
        """Copter::update_auto_armed (manual-throttle rules)."""
        if self.auto_armed:
            if not self.armed or (
                self.mode == "STABILIZE" and self.throttle_zero and not self.failsafe_radio
            ):
                self.auto_armed = False
        elif self.armed and not self.throttle_zero:
            self.auto_armed = True

    def _desired_spool(self) -> str:
        if not self.armed:
            return SHUT_DOWN
        if self.mode == "STABILIZE":  # ModeStabilize::run
            return GROUND_IDLE if self.throttle_zero else UNLIMITED
        # ModeLand::nogps_run
        if not self.auto_armed or self.land_complete:
            return GROUND_IDLE
        return UNLIMITED

    def _output_logic(self, desired: str, dt: float) -> None:
        """The motors' spool logic over dt (`arducopter_motors.output_logic`)."""
        interlock = self.armed and not self.in_arming_delay
        self.spool, self._spin_up_ratio, self._thrust_max_ramp = output_logic(
            SpoolState(self.spool, self._spin_up_ratio, self._thrust_max_ramp),
            desired, dt, interlock, self._throttle, self.params,
        )  # fmt: skip

    def _throttle_lower_limit(self) -> bool:
        """limit.throttle_lower: motors idle or stopped, or no throttle asked for; LAND on
        the ground counts (its altitude controller drives the throttle to its minimum)."""
        if self.spool in (SHUT_DOWN, GROUND_IDLE):
            return True
        if self.mode == "LAND":
            return self._on_ground and not self.land_pause
        return self._throttle <= 0.0

    def _update_land_detector(self, now: float) -> None:
        """Copter::update_land_detector, with the physics' resting flag standing in for the
        accelerometer and vertical speed tests; STABILIZE clears the flag as in
        ModeStabilize::run (THROTTLEUNLIMITED and not at the lower limit)."""
        if not self.armed:
            self.land_complete, self._landed_since = True, None
            return
        lower = self._throttle_lower_limit()
        if self.land_complete:
            if self.mode == "STABILIZE" and self.spool == UNLIMITED and not lower:
                self.land_complete = False
            self._landed_since = None
            return
        if lower and self._on_ground:
            if self._landed_since is None:
                self._landed_since = now
            if now - self._landed_since >= LAND_DETECTOR_TRIGGER:
                self.land_complete = True
        else:
            self._landed_since = None

    def _auto_disarm_check(self, now: float) -> None:
        """Copter::auto_disarm_check: DISARM_DELAY s landed with the throttle at zero."""
        delay = min(max(int(self.params["DISARM_DELAY"]), 0), 127)
        if not self.armed or delay == 0:
            self._auto_disarm_begin = now
            return
        if not self.throttle_zero or not self.land_complete:
            self._auto_disarm_begin = now
        if now - self._auto_disarm_begin >= delay:
            self._disarm()
            self._auto_disarm_begin = now

    # --- outputs ----------------------------------------------------------------------------
    def _mode_targets(self) -> tuple[float, float, float]:
        """The mode's roll, pitch (rad) and yaw-rate (rad/s) targets; STABILIZE also sets
        the throttle demand (ModeStabilize::run: pilot throttle with angle boost, zero while
        the motors are stopped or idling)."""
        roll = pitch = yaw_rate = 0.0
        lean = self.mode == "STABILIZE" or (
            not self.failsafe_radio and self.params["LAND_REPOSITION"] != 0
        )  # ModeLand::nogps_run: pilot lean unless in radio failsafe
        if lean:
            roll, pitch = lean_angles(
                self._control_in("roll"), self._control_in("pitch"), self._vp.angle_max
            )
            yaw_rate = self._vp.pilot_yaw_rate * self._control_in("yaw")
        if self.mode == "STABILIZE":
            pilot = pilot_desired_throttle(int(self._control_in("throttle")), self._vp)
            if self.spool in (SHUT_DOWN, GROUND_IDLE):
                pilot = 0.0
            if self._vp.angle_boost:
                pilot = angle_boost(pilot, roll, pitch)
            self._throttle = min(max(pilot, 0.0), 1.0)
        elif self._desired_spool() != UNLIMITED:
            self._throttle = 0.0
        return roll, pitch, yaw_rate

    def output(self) -> FirmwareOutput:
        """The motors' targets after the last `update`."""
        spool_limit = 0.0 if self.spool in (SHUT_DOWN, GROUND_IDLE) else self._thrust_max_ramp
        limit = min(spool_limit * self.compensation, 1.0)
        roll, pitch, yaw_rate = self._targets
        climb: float | None = None
        throttle = 0.0
        if self.mode == "STABILIZE":
            throttle = min(self._throttle * self.compensation, limit)
        elif self.armed and self._desired_spool() == UNLIMITED:
            climb = 0.0 if self.land_pause else -self._land_descent_ramp()
        return FirmwareOutput(
            armed=self.armed,
            mode=self.mode,
            spool=self.spool,
            roll=roll,
            pitch=pitch,
            yaw_rate=yaw_rate,
            throttle=max(throttle, 0.0),
            climb_rate=climb,
            throttle_limit=limit,
            compensation=self.compensation,
        )

    def note_throttle(self, throttle: float) -> None:
        """The altitude controller's throttle (LAND), for the spool-up and land detector."""
        self._throttle = min(max(throttle, 0.0), 1.0)

    def _land_descent_ramp(self) -> float:
        """LAND's descent speed target (m/s) as the vertical position controller shapes it
        from rest: ModeLand::init limits it to WPNAV_ACCEL_Z (``set_max_speed_accel_U_cm``
        with ``get_accel_U_cmss``) and AC_PosControl's ``shape_vel_accel`` ramps the
        acceleration at PSC_JERK_Z, so the speed rises as j t^2 / 2 until the acceleration
        reaches its limit a, then as a t, up to `_land_descent_speed`."""
        t = max(self._now - self._descent_start, 0.0)
        a = max(self.params["WPNAV_ACCEL_Z"], 1.0) / 100.0
        j = max(self.params["PSC_JERK_Z"], 0.1)
        ramp = 0.5 * j * t * t if t < a / j else a * (t - 0.5 * a / j)
        return min(ramp, self._land_descent_speed())

    def _land_descent_speed(self) -> float:
        """Mode::land_run_vertical_control: LAND_SPEED below LAND_ALT_LOW (m/s), above it
        LAND_SPEED_HIGH (or WPNAV_SPEED_DN when 0), never slower than LAND_SPEED."""
        slow = abs(self.params["LAND_SPEED"]) / 100.0
        if (self._altitude - self._home_altitude) * 100.0 < max(self.params["LAND_ALT_LOW"], 100):
            return slow
        fast = self.params["LAND_SPEED_HIGH"] or self.params["WPNAV_SPEED_DN"]
        return max(abs(fast) / 100.0, slow)

    def drain_texts(self) -> list[tuple[int, str]]:
        """STATUSTEXT lines (severity, text) since the last call."""
        out, self.texts = self.texts, []
        return out

    def _text(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))
