"""ArduCopter's motor spool logic: AP_MotorsMulticopter::output_logic.

The spool states (AP_Motors::SpoolState) a vehicle's motors pass through from stopped to full
authority and back, integrated over a time step (the firmware steps 1/(MOT_SPOOL_TIME
loop_rate) per loop). `sitl.model.arducopter_firmware.CopterFirmware` calls it every pass.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

__all__ = [
    "GROUND_IDLE",
    "SHUT_DOWN",
    "SPOOLING_DOWN",
    "SPOOLING_UP",
    "UNLIMITED",
    "SpoolState",
    "output_logic",
]

SHUT_DOWN, GROUND_IDLE, SPOOLING_UP, UNLIMITED, SPOOLING_DOWN = (
    "SHUT_DOWN",
    "GROUND_IDLE",
    "SPOOLING_UP",
    "THROTTLE_UNLIMITED",
    "SPOOLING_DOWN",
)


class SpoolState(NamedTuple):
    """spool: the state's name.  spin_up: the spin-up ratio (0..1 of MOT_SPIN_MIN).
    thrust_max: the spool's ceiling on the throttle (0..1)."""

    spool: str
    spin_up: float
    thrust_max: float


def output_logic(
    state: SpoolState,
    desired: str,
    dt: float,
    interlock: bool,
    throttle: float,
    params: Mapping[str, float],
) -> SpoolState:
    """AP_MotorsMulticopter::output_logic over dt (s): the new spool state for the `desired`
    one; interlock: armed and past the arming delay; throttle: the attitude controller's
    throttle demand (0..1); params: MOT_SPOOL_TIME, MOT_SPOOL_TIM_DN, MOT_SPIN_MIN,
    MOT_SPIN_ARM."""
    spool, spin_up, ramp = state
    if not interlock:
        desired, spool = SHUT_DOWN, SHUT_DOWN
    step = dt / max(params["MOT_SPOOL_TIME"], 0.05)
    spin_min = params["MOT_SPIN_MIN"]
    idle_ratio = params["MOT_SPIN_ARM"] / spin_min if spin_min > 0 else 0.0
    if spool == SHUT_DOWN:
        spin_up = 0.0
        ramp = 0.0
        if desired != SHUT_DOWN:
            spool = GROUND_IDLE
    elif spool == GROUND_IDLE:
        if desired == SHUT_DOWN:
            spin_up -= step
            if spin_up <= 0.0:
                spin_up, spool = 0.0, SHUT_DOWN
        elif desired == UNLIMITED:
            spin_up += step
            if spin_up >= 1.0:
                spin_up, spool = 1.0, SPOOLING_UP
        else:
            delta = idle_ratio - spin_up
            spin_up += min(max(delta, -step), step)
        ramp = 0.0
    elif spool == SPOOLING_UP:
        if desired != UNLIMITED:
            spool = SPOOLING_DOWN
        else:
            ramp += step
            if ramp >= min(throttle, 1.0):
                ramp, spool = 1.0, UNLIMITED
    elif spool == UNLIMITED:
        if desired != UNLIMITED:
            spool = SPOOLING_DOWN
        ramp = 1.0
    elif spool == SPOOLING_DOWN:
        if desired == UNLIMITED:
            spool = SPOOLING_UP
        else:
            down = params["MOT_SPOOL_TIM_DN"] or params["MOT_SPOOL_TIME"]
            ramp -= dt / max(down, 0.05)
            if ramp <= 0.0:
                ramp, spool = 0.0, GROUND_IDLE
    return SpoolState(spool, spin_up, ramp)
