"""What ArduCopter reads, and the failsafes on it (a mixin of `CopterFirmware`,
sitl/model/arducopter_firmware.py, whose state it shares): the RC input (``RC_Channels::
read_input``, ``RC_Channel::has_override``, ``GCS_MAVLINK::handle_rc_channels_override``), the
radio failsafe (radio.cpp ``Copter::read_radio``, ``set_throttle_and_failsafe``,
``set_throttle_zero_flag``, ``set_failsafe_radio``), the GCS failsafe (events.cpp
``Copter::failsafe_gcs_check``) and the battery's reading and failsafe
(``AP_BattMonitor::read``, ``Copter::handle_battery_failsafe``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sitl.model.arducopter import (
    ArduCopterParams,
    is_overridden,
    norm_input_dz,
    throttle_control_in,
)
from sitl.model.arducopter_failsafe import (
    FailsafeAction,
    battery_failsafe_event,
    failsafe_event,
)
from sitl.model.arducopter_vehicle import RC_CHANNEL_COUNT
from sitl.model.battery_monitor import LEVEL_NAMES, NONE, BatteryFailsafe, action_priority

__all__ = ["FS_COUNTER", "THROTTLE_ZERO_DEBOUNCE", "FirmwareInputs"]

THROTTLE_ZERO_DEBOUNCE = 0.4  # radio.cpp THROTTLE_ZERO_DEBOUNCE_TIME_MS
FS_COUNTER = 3  # radio.cpp: low-throttle frames before the failsafe
_UINT16_MAX = 65535


class FirmwareInputs:
    """The inputs' half of `CopterFirmware` (the module docstring): its state is the
    firmware's, set in `CopterFirmware.__init__`."""

    params: dict[str, float]
    receiver: tuple[int, ...] | None
    radio_in: list[int]
    has_had_override: bool
    failsafe_radio: bool
    failsafe_gcs: bool
    throttle_zero: bool
    armed: bool
    mode: str
    battery: BatteryFailsafe
    battery_voltage: float
    _vp: ArduCopterParams
    _now: float
    _ovr_value: list[int]
    _ovr_time: list[float]
    _new_overrides: bool
    _rc_present: bool
    _last_radio_update: float
    _fs_counter: int
    _last_nonzero_throttle: float
    _gcs_last_seen: float | None
    _volt_sum: float
    _volt_count: int
    _volt_last: float
    _battery_priority: float

    def _should_disarm(self) -> bool:
        raise NotImplementedError

    def _landing(self) -> dict[str, Any]:
        raise NotImplementedError

    def _apply(self, action: FailsafeAction, now: float) -> None:
        raise NotImplementedError

    # --- RC ---------------------------------------------------------------------------------
    def rc_override(self, values: Sequence[int], now: float) -> None:
        """An accepted RC_CHANNELS_OVERRIDE (GCS_MAVLINK::handle_rc_channels_override, after
        its SYSID_MYGCS check): channels 1-8 take every value but UINT16_MAX (0 releases),
        9-18 ignore 0 and UINT16_MAX and release on UINT16_MAX-1."""
        for i, v in enumerate(values[:RC_CHANNEL_COUNT]):
            v = int(v)
            if i < 8:
                if v == _UINT16_MAX:
                    continue
            elif not is_overridden(v, i + 1) and v != _UINT16_MAX - 1:
                continue
            elif v == _UINT16_MAX - 1:
                v = 0
            # RC_Channel::set_override, RC_Channels::new_override_received
            self._ovr_time[i] = now
            self._ovr_value[i] = v
            self._new_overrides = True
            self.has_had_override = True

    def has_override(self, i: int, now: float) -> bool:
        """RC_Channel::has_override: a value > 0 younger than RC_OVERRIDE_TIME (s; negative:
        never times out; 0: overrides disabled)."""
        if self._ovr_value[i] <= 0:
            return False
        timeout = self.params["RC_OVERRIDE_TIME"]
        return timeout < 0 or (timeout > 0 and now - self._ovr_time[i] < timeout)

    def _read_input(self, now: float) -> bool:
        """RC_Channels::read_input + RC_Channel::update: True when some channel got a value."""
        if self.receiver is None and not self._new_overrides:
            return False
        self._new_overrides = False
        success = False
        for i in range(RC_CHANNEL_COUNT):
            if self.has_override(i, now):
                self.radio_in[i] = self._ovr_value[i]
                success = True
            elif self.receiver is not None:
                self.radio_in[i] = self.receiver[i]
                success = True
        return success

    def _channel_pwm(self, stick: str) -> int:
        return self.radio_in[getattr(self._vp, stick).channel - 1]

    def _control_in(self, stick: str) -> float:
        """control_in of a stick (angle channels as -1..1, throttle 0..1000); a channel that
        never had a value reads 0 (control_in is only computed by a successful update)."""
        ch = getattr(self._vp, stick)
        pwm = self.radio_in[ch.channel - 1]
        if pwm == 0:
            return 0.0
        if stick == "throttle":
            return float(throttle_control_in(pwm, ch))
        return norm_input_dz(pwm, ch)

    def _read_radio(self, now: float) -> None:
        """Copter::read_radio."""
        if self._read_input(now):
            self._set_throttle_and_failsafe(self._channel_pwm("throttle"))
            self._set_throttle_zero_flag(self._control_in("throttle"), now)
            self._rc_present = True
            self._last_radio_update = now
            return
        if self.failsafe_radio:
            return
        if now - self._last_radio_update < self.params["RC_FS_TIMEOUT"]:
            return
        if not self.params["FS_THR_ENABLE"]:
            return
        if not self._rc_present and not self.armed:
            return
        self._set_failsafe_radio(True, now)

    def _set_throttle_and_failsafe(self, pwm: int) -> None:
        """Copter::set_throttle_and_failsafe: FS_COUNTER frames below FS_THR_VALUE."""
        if not self.params["FS_THR_ENABLE"]:
            return
        if pwm < self.params["FS_THR_VALUE"]:
            if self.failsafe_radio or not (self._rc_present or self.armed):
                return
            self._fs_counter += 1
            if self._fs_counter >= FS_COUNTER:
                self._fs_counter = FS_COUNTER
                self._set_failsafe_radio(True, self._now)
        else:
            self._fs_counter -= 1
            if self._fs_counter <= 0:
                self._fs_counter = 0
                if self.failsafe_radio:
                    self._set_failsafe_radio(False, self._now)

    def _set_throttle_zero_flag(self, control: float, now: float) -> None:
        """Copter::set_throttle_zero_flag (no interlock switch, no air mode)."""
        if control > 0:
            self._last_nonzero_throttle = now
            self.throttle_zero = False
        elif now - self._last_nonzero_throttle > THROTTLE_ZERO_DEBOUNCE:
            self.throttle_zero = True

    def _set_failsafe_radio(self, on: bool, now: float) -> None:
        """Copter::set_failsafe_radio -> failsafe_radio_on_event / off_event."""
        if self.failsafe_radio == on:
            return
        self.failsafe_radio = on
        disarm = on and self._should_disarm()
        event = failsafe_event(
            "Radio", on, self.params["FS_THR_ENABLE"], disarm=disarm, **self._landing()
        )
        self._apply(event, now)

    # --- GCS and battery failsafes ------------------------------------------------------------
    def gcs_seen(self, now: float) -> None:
        """GCS::sysid_mygcs_seen: a HEARTBEAT or an RC override from SYSID_MYGCS arrived."""
        self._gcs_last_seen = now

    def _failsafe_gcs_check(self, now: float) -> None:
        """Copter::failsafe_gcs_check: FS_GCS_ENABLE off or the GCS never seen -> nothing;
        FS_GCS_TIMEOUT s without it -> failsafe_gcs_on_event (the overrides cleared, then its
        action); seen again -> cleared."""
        if not self.params["FS_GCS_ENABLE"] or self._gcs_last_seen is None:
            return
        quiet = now - self._gcs_last_seen
        timeout = max(self.params["FS_GCS_TIMEOUT"], 0.0)
        on = quiet > timeout
        if on == self.failsafe_gcs or (not on and quiet >= timeout):
            return
        self.failsafe_gcs = on
        if on:
            self._ovr_value = [0] * RC_CHANNEL_COUNT  # RC_Channels::clear_overrides
        disarm = on and self._should_disarm()
        event = failsafe_event(
            "GCS",
            on,
            self.params["FS_GCS_ENABLE"],
            disarm=disarm,
            armed=self.armed,
            **self._landing(),
        )
        self._apply(event, now)

    def battery_sample(self, voltage: float) -> None:
        """One sample of the pack voltage (V) for the next 10 Hz reading (its mean)."""
        self._volt_sum += voltage
        self._volt_count += 1
        self._volt_last = voltage

    def _read_battery(self, now: float) -> None:
        """AP_BattMonitor::read: the reading (the samples' mean, AP_BattMonitor_Analog::read),
        then check_failsafes (armed only) and Copter::handle_battery_failsafe."""
        if self._volt_count:
            self.battery_voltage = self._volt_sum / self._volt_count
            self._volt_sum, self._volt_count = 0.0, 0
        else:  # no physics step since the last read: the ADC still reads the pack
            self.battery_voltage = self._volt_last
        if not self.params["BATT_MONITOR"] or not self.armed:
            return
        level = self.battery.update(now, self.battery_voltage)
        if level == NONE:
            return
        action = self.battery.limits.action(level)
        priority = action_priority(action)
        take = priority <= self._battery_priority  # as urgent as any taken before
        if take:
            self._battery_priority = priority
        event = battery_failsafe_event(
            LEVEL_NAMES[level],
            self.battery_voltage,
            action,
            take=take,
            disarm=self._should_disarm(),
            landing=self.mode == "LAND",
            options=int(self.params["FS_OPTIONS"]),
        )
        self._apply(event, now)

    @property
    def failsafe_battery(self) -> bool:
        """A battery failsafe has fired (AP_BattMonitor::has_failsafed)."""
        return self.battery.level != NONE

    def channels(self, now: float) -> tuple[int, ...]:
        """radio_in of every channel (what RC_CHANNELS reports)."""
        return tuple(self.radio_in)

    def override_active(self, now: float) -> bool:
        """Any of the flight sticks' channels currently overridden."""
        chans = {getattr(self._vp, s).channel - 1 for s in ("roll", "pitch", "throttle", "yaw")}
        return any(self.has_override(i, now) for i in chans)
