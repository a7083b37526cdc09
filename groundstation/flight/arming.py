"""Arming with the RC overrides streaming: what a real ArduCopter needs before the loop runs.

ArduCopter refuses to arm a vehicle that has never seen RC input, and disarms or lands one
whose input stops (ArduCopter/AP_Arming_Copter.cpp ``rc_throttle_failsafe_checks``: "RC not
found", "Throttle below failsafe"; ``AP_Arming_Copter::arm_checks``: "Throttle too high";
ArduCopter/radio.cpp ``read_radio``: the radio failsafe when no frame arrives for
FS_RADIO_RC_OVERRIDE_TIMEOUT_MS while overrides are active). So before arming, `RcStreamer`
sends level sticks with the throttle at its minimum to every vehicle, and it keeps sending
while the arm commands wait for their COMMAND_ACK (`arm_all` never blocks on one link) and
through the arming delay (ArduCopter/motors.cpp ``motors_output``: the motor interlock stays
off for ARMING_DELAY_SEC = 2 s after arming). See docs/mavlink.md, "Arming".
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from groundstation.flight.links import LinkError, MavlinkVehicleLink

__all__ = ["ARMING_DELAY", "ArmTiming", "RcStreamer", "arm_all", "disarm_all"]

ARMING_DELAY = 2.0
"""s the motors stay stopped after arming (ArduCopter config.h ARMING_DELAY_SEC)."""

_ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
_RETRY_RESULTS = (mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, mavlink2.MAV_RESULT_IN_PROGRESS)
_RESULT_NAMES = {k: v.name for k, v in mavlink2.enums["MAV_RESULT"].items()}


@dataclass(frozen=True)
class ArmTiming:
    """rc_warmup: s of overrides before the arm command (the firmware clears its radio
    failsafe after 3 good throttle frames, radio.cpp set_throttle_and_failsafe).
    arming_delay: s of throttle-minimum overrides after the ack (motors stopped).
    ack_timeout, retries: per arm command.  rate: Hz of the overrides meanwhile."""

    rc_warmup: float = 1.0
    arming_delay: float = ARMING_DELAY + 0.1
    ack_timeout: float = 3.0
    retries: int = 3
    rate: float = 50.0


class RcStreamer:
    """Sends each link its override at `rate` Hz, drains telemetry and keeps heartbeats, for
    as long as the caller waits on it (`run_for`, `run_until`)."""

    def __init__(
        self,
        links: Sequence[MavlinkVehicleLink],
        channels: Sequence[Sequence[int]],
        clock: Callable[[], float],
        rate: float = 50.0,
    ) -> None:
        if len(links) != len(channels):
            raise ValueError(f"{len(channels)} overrides for {len(links)} links")
        self.links = list(links)
        self.channels = [tuple(c) for c in channels]
        self.clock = clock
        self.period = 1.0 / rate
        self.sent = 0
        self._next = -float("inf")

    def service(self) -> None:
        """One round: the overrides if due, then every link polled."""
        now = self.clock()
        if now >= self._next:
            self._next = max(self._next + self.period, now - self.period)
            for link, ch in zip(self.links, self.channels, strict=True):
                link.send_rc(ch)
            self.sent += 1
        for link in self.links:
            link.poll()
            link.send_heartbeat_if_due()

    def run_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Stream until `done()` (True) or `timeout` s have passed (False)."""
        end = self.clock() + timeout
        while True:
            self.service()
            if done():
                return True
            if self.clock() >= end:
                return False
            time.sleep(min(self.period / 2, max(end - self.clock(), 0.0)))

    def run_for(self, seconds: float) -> None:
        """Stream for `seconds`."""
        self.run_until(lambda: False, seconds)


def arm_all(streamer: RcStreamer, timing: ArmTiming = ArmTiming()) -> None:
    """Arm every link's vehicle while `streamer` keeps the overrides going: warm-up, the arm
    commands (all at once, retried on silence or a temporary refusal), then the arming delay.

    Raises LinkError naming the vehicle, the MAV_RESULT and the vehicle's STATUSTEXT reason
    (e.g. "PreArm: RC not found") on a refusal, or the silence after `retries` tries.
    """
    streamer.run_for(timing.rc_warmup)
    pending = list(streamer.links)
    for _ in range(max(timing.retries, 1)):
        asked = tuple(pending)
        for link in asked:
            link.request_arm()
        streamer.run_until(partial(_all_answered, asked), timing.ack_timeout)
        still: list[MavlinkVehicleLink] = []
        for link in pending:
            result = link.ack(_ARM)
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                continue
            if result is None or result in _RETRY_RESULTS:
                still.append(link)
                continue
            streamer.run_for(0.2)  # a STATUSTEXT reason may follow the ack
            texts = link.recent_texts()
            reason = f" ({'; '.join(texts)})" if texts else ""
            raise LinkError(
                f"{link.name} (sysid {link.target_sysid}): arm refused: "
                f"{_RESULT_NAMES.get(result, result)}{reason}"
            )
        pending = still
        if not pending:
            break
    if pending:
        names = ", ".join(k.name for k in pending)
        raise LinkError(
            f"{names}: arm: no COMMAND_ACK after {max(timing.retries, 1)} tries of "
            f"{timing.ack_timeout:g} s"
        )
    streamer.run_for(timing.arming_delay)


def _all_answered(links: Sequence[MavlinkVehicleLink]) -> bool:
    return all(k.ack(_ARM) is not None for k in links)


def disarm_all(streamer: RcStreamer, timeout: float = 3.0) -> bool:
    """Force-disarm every vehicle, streaming until each has acked it (True) or `timeout` s
    pass (False)."""
    for link in streamer.links:
        link.request_disarm(force=True)
    return streamer.run_until(partial(_all_accepted, streamer.links), timeout)


def _all_accepted(links: Sequence[MavlinkVehicleLink]) -> bool:
    return all(k.ack(_ARM) == mavlink2.MAV_RESULT_ACCEPTED for k in links)
