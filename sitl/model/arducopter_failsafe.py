"""ArduCopter's failsafe events (ArduCopter/events.cpp), as decisions the firmware applies.

Each event says what the vehicle announces (STATUSTEXT) and does: disarm, or LAND with the
pause (``do_failsafe_action``: RTL, SmartRTL, brake and DO_LAND_START need a position these
vehicles have not, so LAND through ``set_mode_*_or_land_with_pause``; terminate disarms).
`sitl.model.arducopter_firmware.CopterFirmware` detects the condition and applies the
`FailsafeAction`; a new failsafe adds its event here. The radio (``failsafe_radio_on_event``)
and GCS (``failsafe_gcs_on_event``) failsafes are `failsafe_event`; the battery's is
``Copter::handle_battery_failsafe`` (`battery_failsafe_event`).
"""

from __future__ import annotations

from dataclasses import dataclass

from sitl.model.battery_monitor import action_priority

__all__ = [
    "CONTINUE_IF_LANDING",
    "FS_LAND",
    "FS_NONE",
    "FS_RTL",
    "GCS_CONTINUE_IF_PILOT_CONTROL",
    "MAV_SEVERITY_CRITICAL",
    "MAV_SEVERITY_INFO",
    "MAV_SEVERITY_WARNING",
    "FailsafeAction",
    "battery_failsafe_event",
    "do_failsafe_action",
    "failsafe_event",
    "should_disarm_on_failsafe",
]

MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
# Copter.h FailsafeAction
(FS_NONE, FS_LAND, FS_RTL, FS_SMARTRTL, FS_SMARTRTL_LAND, FS_TERMINATE,
 FS_AUTO_DO_LAND_START, FS_BRAKE_LAND) = range(8)  # fmt: skip
# events.cpp: a parameter's value -> FailsafeAction (a value not listed: the fallback);
# FS_THR_ENABLE 3 and FS_GCS_ENABLE 5 are "always LAND"
_RADIO_ACTIONS = (FS_NONE, FS_RTL, FS_RTL, FS_LAND, FS_SMARTRTL, FS_SMARTRTL_LAND,
                  FS_AUTO_DO_LAND_START, FS_BRAKE_LAND)  # fmt: skip
_GCS_ACTIONS = (FS_NONE, FS_RTL, FS_RTL, FS_SMARTRTL, FS_SMARTRTL_LAND, FS_LAND,
                FS_AUTO_DO_LAND_START, FS_BRAKE_LAND)  # fmt: skip
CONTINUE_IF_LANDING = 1 << 3  # FS_OPTIONS bits (Copter.h FailsafeOption)
GCS_CONTINUE_IF_PILOT_CONTROL = 1 << 4
LAND_PRIORITY = action_priority(FS_LAND)  # Copter.h FAILSAFE_LAND_PRIORITY
# do_failsafe_action without a position: the modes tried (upper case: "Mode change to X
# failed: requires position") and the texts on the way, before LAND with the pause
_FALLBACKS = {
    FS_RTL: ("RTL",),
    FS_SMARTRTL: ("SMARTRTL", "SmartRTL Unavailable, Trying RTL Mode", "RTL"),
    FS_SMARTRTL_LAND: ("SMARTRTL", "SmartRTL Unavailable, Using Land Mode"),
    FS_AUTO_DO_LAND_START: ("AUTO RTL", "Trying RTL Mode", "RTL"),
    FS_BRAKE_LAND: ("BRAKE", "Trying Land Mode"),
}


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


def do_failsafe_action(action: int) -> FailsafeAction:
    """Copter::do_failsafe_action for a vehicle without a position estimate: none, disarm
    (terminate), or LAND with the pause after the modes that need a position fail."""
    if action == FS_NONE:
        return FailsafeAction()
    if action == FS_TERMINATE:
        return FailsafeAction(disarm=True)
    texts = tuple(
        (MAV_SEVERITY_WARNING, f"Mode change to {step} failed: requires position")
        if step.isupper()
        else (MAV_SEVERITY_WARNING, step)
        for step in _FALLBACKS.get(action, ())
    )
    return FailsafeAction(texts, land=True)


def failsafe_event(
    kind: str,
    on: bool,
    value: float,
    *,
    disarm: bool = False,
    armed: bool = True,
    landing: bool = False,
    battery_lands: bool = False,
    options: int = 0,
) -> FailsafeAction:
    """failsafe_radio_on_event / off_event (`kind` "Radio", `value` FS_THR_ENABLE: 3 LAND,
    an unknown value LAND) and failsafe_gcs_on_event / off_event ("GCS", FS_GCS_ENABLE: 5
    LAND, an unknown value RTL): cleared (`on` False); a GCS failsafe while disarmed only says
    so; `disarm` (`should_disarm_on_failsafe`) disarms; `landing` (LAND) goes on landing when
    the battery failsafe took LAND or terminate (`battery_lands`) or FS_OPTIONS has
    CONTINUE_IF_LANDING; a GCS failsafe with GCS_CONTINUE_IF_PILOT_CONTROL leaves a pilot-flown
    mode alone; else "<kind> Failsafe" and the value's `do_failsafe_action`."""

    def say(text: str) -> tuple[tuple[int, str], ...]:
        return ((MAV_SEVERITY_WARNING, text),)

    if not on:
        return FailsafeAction(say(f"{kind} Failsafe Cleared"))
    if kind == "GCS" and not armed:
        return FailsafeAction(say("GCS Failsafe"))
    if disarm:
        return FailsafeAction(say(f"{kind} Failsafe - Disarming"), disarm=True)
    if landing and battery_lands:
        return FailsafeAction(say(f"{kind} + Battery Failsafe - Continuing Landing"), land=True)
    if landing and options & CONTINUE_IF_LANDING:
        return FailsafeAction(say(f"{kind} Failsafe - Continuing Landing"), land=True)
    if kind == "GCS" and options & GCS_CONTINUE_IF_PILOT_CONTROL and not landing:
        return FailsafeAction(say("GCS Failsafe - Continuing Pilot Control"))
    table, fallback = (_GCS_ACTIONS, FS_RTL) if kind == "GCS" else (_RADIO_ACTIONS, FS_LAND)
    k = int(value)
    then = do_failsafe_action(table[k] if 0 <= k < len(table) else fallback)
    return FailsafeAction(say(f"{kind} Failsafe") + then.texts, then.disarm, then.land)


def battery_failsafe_event(
    level: str,
    voltage: float,
    action: int,
    *,
    take: bool,
    disarm: bool,
    landing: bool,
    options: int,
) -> FailsafeAction:
    """AP_BattMonitor::check_failsafes' warning ("Battery 1 is low 10.20V used 0 mAh": no
    current sensor here) and, when its action ranks high enough to be taken (`take`),
    Copter::handle_battery_failsafe: landed (`disarm`) disarm; landing with FS_OPTIONS'
    CONTINUE_IF_LANDING and an action, keep landing; else "Battery Failsafe" and `action`."""
    texts: tuple[tuple[int, str], ...] = (
        (MAV_SEVERITY_WARNING, f"Battery 1 is {level} {voltage:.2f}V used 0 mAh"),
    )
    if not take:
        return FailsafeAction(texts)
    if disarm:
        return FailsafeAction(
            (*texts, (MAV_SEVERITY_WARNING, "Battery Failsafe - Disarming")), disarm=True
        )
    if landing and options & CONTINUE_IF_LANDING and action != FS_NONE:
        return FailsafeAction(
            (*texts, (MAV_SEVERITY_WARNING, "Battery Failsafe - Continuing Landing")), land=True
        )
    then = do_failsafe_action(action)
    texts += ((MAV_SEVERITY_WARNING, "Battery Failsafe"),)
    return FailsafeAction(texts + then.texts, then.disarm, then.land)
