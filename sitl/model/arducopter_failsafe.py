"""ArduCopter's failsafe events (ArduCopter/events.cpp), as decisions the firmware applies.

Each event says what the vehicle announces (STATUSTEXT) and does: disarm, or LAND with the
pause (``set_mode_RTL_or_land_with_pause``: RTL needs a position these vehicles have not, so
LAND). `sitl.model.arducopter_firmware.CopterFirmware` detects the condition and applies the
`FailsafeAction`; a new failsafe adds its event here.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "MAV_SEVERITY_CRITICAL",
    "MAV_SEVERITY_INFO",
    "MAV_SEVERITY_WARNING",
    "FailsafeAction",
    "radio_failsafe_event",
    "should_disarm_on_failsafe",
]

MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
_RTL_FAILED = "Mode change to RTL failed: requires position"


@dataclass(frozen=True)
class FailsafeAction:
    """texts: STATUSTEXT lines (severity, text) in order.  disarm: disarm now.  land: LAND
    with the failsafe's pause (``set_mode_land_with_pause``)."""

    texts: tuple[tuple[int, str], ...] = ()
    disarm: bool = False
    land: bool = False


def should_disarm_on_failsafe(
    in_arming_delay: bool, mode: str, throttle_zero: bool, land_complete: bool
) -> bool:
    """Copter::should_disarm_on_failsafe."""
    if in_arming_delay:
        return True
    if mode == "STABILIZE":
        return throttle_zero or land_complete
    return land_complete


def radio_failsafe_event(on: bool, fs_thr_enable: float, disarm: bool) -> FailsafeAction:
    """failsafe_radio_on_event / failsafe_radio_off_event: cleared, or disarm (`disarm`:
    `should_disarm_on_failsafe`), or LAND (FS_THR_ENABLE 3, FS_THR_ENABLED_ALWAYS_LAND; RTL,
    SmartRTL and Brake each need a position and fall back to it)."""
    if not on:
        return FailsafeAction(((MAV_SEVERITY_WARNING, "Radio Failsafe Cleared"),))
    if disarm:
        return FailsafeAction(((MAV_SEVERITY_WARNING, "Radio Failsafe - Disarming"),), disarm=True)
    texts = [(MAV_SEVERITY_WARNING, "Radio Failsafe")]
    if fs_thr_enable != 3:
        texts.append((MAV_SEVERITY_WARNING, _RTL_FAILED))
    return FailsafeAction(tuple(texts), land=True)
