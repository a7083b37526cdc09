"""ArduPilot's battery failsafe as the firmware decides it, for both ends of the link.

The simulated firmware (sitl/model/arducopter_firmware.py) and the ground station's supervisor
(groundstation/flight/failsafe.py) run the same logic on the same parameters, so the pair
reacts to a sagging pack exactly when the vehicle itself would (ArduPilot
libraries/AP_BattMonitor, read, not copied):

- ``AP_BattMonitor_Analog::read``: the pack voltage is the mean of the ADC samples since the
  last read (``voltage_average``); ``Copter::update_batt_compass`` reads it at 10 Hz, and
  SYS_STATUS reports that reading (``gcs_voltage``).
- ``AP_BattMonitor_Backend::check_failsafe_types``: a reading is low below BATT_LOW_VOLT and
  critical below BATT_CRT_VOLT (each off at 0; BATT_FS_VOLTSRC 0: the raw voltage).
- ``AP_BattMonitor_Backend::update_failsafes``: the first low reading starts a timer, any
  reading at or above the threshold resets it, and the failsafe comes only when the readings
  have stayed low for more than BATT_LOW_TIMER s (0 disables the voltage failsafes): a one-
  sample dip under load never fires it. Critical is checked first, with the same timer.
- ``AP_BattMonitor::check_failsafes`` (armed only): a level fires once, when it rises above
  the one already reported; its action is BATT_FS_LOW_ACT or BATT_FS_CRT_ACT (0 none, 1 LAND,
  2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or LAND, 5 terminate, 6 DO_LAND_START or RTL, 7 brake
  or LAND), taken when it ranks at least as high as the last one taken (ArduCopter's
  ``_failsafe_priorities``: terminate, LAND, RTL, SmartRTL or LAND, SmartRTL, none).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = [
    "CRITICAL",
    "LOW",
    "NONE",
    "BatteryFailsafe",
    "BatteryLimits",
    "action_priority",
]

NONE, LOW, CRITICAL = 0, 1, 2  # AP_BattMonitor::Failsafe, in rising order
LEVEL_NAMES = {LOW: "low", CRITICAL: "critical"}
# ArduCopter Copter.h _failsafe_priorities: FailsafeAction values, the most urgent first
_PRIORITIES = (5, 1, 2, 4, 3, 0)


def action_priority(action: int) -> int:
    """A battery failsafe action's rank (0 most urgent); actions not in the list rank after
    all of them, as the firmware's search for them ends at the list's terminator."""
    return _PRIORITIES.index(action) if action in _PRIORITIES else len(_PRIORITIES)


@dataclass(frozen=True)
class BatteryLimits:
    """A vehicle's battery failsafe parameters (firmware names; ArduCopter 4.5 defaults).

    low_voltage: BATT_LOW_VOLT, V (0: off).  critical_voltage: BATT_CRT_VOLT, V (0: off).
    timer: BATT_LOW_TIMER, s (0: no voltage failsafe at all).  low_action, critical_action:
    BATT_FS_LOW_ACT, BATT_FS_CRT_ACT (0: none; see the module docstring).
    """

    low_voltage: float = 10.5
    critical_voltage: float = 0.0
    timer: float = 10.0
    low_action: int = 0
    critical_action: int = 0

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> BatteryLimits:
        """The limits of a parameter table (missing names: the firmware defaults)."""
        d = cls()
        return cls(
            low_voltage=float(params.get("BATT_LOW_VOLT", d.low_voltage)),
            critical_voltage=float(params.get("BATT_CRT_VOLT", d.critical_voltage)),
            timer=float(params.get("BATT_LOW_TIMER", d.timer)),
            low_action=int(params.get("BATT_FS_LOW_ACT", d.low_action)),
            critical_action=int(params.get("BATT_FS_CRT_ACT", d.critical_action)),
        )

    def action(self, level: int) -> int:
        """The action the firmware takes at a failsafe level (LOW or CRITICAL)."""
        return self.critical_action if level == CRITICAL else self.low_action

    @property
    def enabled(self) -> bool:
        """Some voltage failsafe can fire (a threshold and a timer above 0)."""
        return self.timer > 0 and (self.low_voltage > 0 or self.critical_voltage > 0)


class BatteryFailsafe:
    """One battery's voltage failsafe: `update` with each reading (time s, voltage V or None
    for no reading); it returns a level (LOW, CRITICAL) the first time that level fires, else
    NONE. `level` is the highest fired so far; `low_since` when the current low run began."""

    def __init__(self, limits: BatteryLimits) -> None:
        self.limits = limits
        self.level = NONE
        self.low_since: float | None = None
        self._critical_since: float | None = None
        # the last reading if it was neither low nor critical (NaN: none such), for `update`'s
        # shortcut
        self._good: float | None = math.nan

    def _timed_out(self, since: float | None, now: float) -> bool:
        timer = self.limits.timer
        return since is not None and timer > 0 and now - since > timer

    def update(self, now: float, voltage: float | None) -> int:
        """AP_BattMonitor_Backend::update_failsafes, then check_failsafes' escalation."""
        if voltage == self._good:
            return NONE  # the same good reading again (the supervisor's every tick): no change
        lim = self.limits
        v = 0.0 if voltage is None else voltage  # no reading: neither low nor critical
        if v > 0 and lim.critical_voltage > 0 and v < lim.critical_voltage:
            if self._critical_since is None:
                self._critical_since = now
        else:
            self._critical_since = None
        if v > 0 and lim.low_voltage > 0 and v < lim.low_voltage:
            if self.low_since is None:
                self.low_since = now
        else:
            self.low_since = None
        quiet = self.low_since is None and self._critical_since is None
        self._good = voltage if quiet else math.nan
        if self._timed_out(self._critical_since, now):
            fired = CRITICAL
        elif self._timed_out(self.low_since, now):
            fired = LOW
        else:
            return NONE
        if fired <= self.level:
            return NONE
        self.level = fired
        return fired
