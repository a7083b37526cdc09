"""What the operator's console shows of a flight: a `ConsoleStatus` from the loop's ticks."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from groundstation.console.panel import EVENT_LINES, ConsoleStatus, format_event
from groundstation.flight.supervisor import FlightSupervisor
from groundstation.loop import Tick
from mocap.geometry import cable_angle

__all__ = ["StatusPublisher"]


class StatusPublisher:
    """A tick observer feeding the console a status at most every `period` s of tick time
    (the panel redraws at 5 Hz); latencies and deadline misses are counted on every tick.
    `clock`: the flight's (s), for the mocap and bodies' ages."""

    def __init__(
        self,
        console: Any,
        sup: FlightSupervisor,
        links: Sequence[Any],
        clock: Callable[[], float],
        deadline: float,
        period: float = 0.1,
    ) -> None:
        self.console = console
        self.sup = sup
        self.links = links
        self.clock = clock
        self.deadline = deadline
        self.period = period
        self._lat: deque[float] = deque(maxlen=500)
        self._frames: deque[float] = deque(maxlen=100)
        self._misses = 0
        self._next = -math.inf

    def __call__(self, tick: Tick) -> None:
        self._lat.append(tick.latency)
        self._misses += tick.latency > self.deadline
        if math.isfinite(tick.frame.capture_time):
            self._frames.append(tick.frame.capture_time)
        if tick.t < self._next:
            return
        self._next = tick.t + self.period

        span = self._frames[-1] - self._frames[0] if len(self._frames) > 1 else 0.0
        rate = (len(self._frames) - 1) / span if span > 0 else 0.0
        x, sp = tick.state, tick.setpoint
        now = self.clock()
        links = {}
        for link in self.links:
            h = link.health()
            links[link.name] = {
                "heartbeat_age": h.heartbeat_age,
                "loss_ratio": h.loss_ratio,
                "armed": h.armed,
                "mode": h.mode,
                "battery_voltage": h.battery_voltage,
            }
        lat = np.array(self._lat)
        news = self.sup.events[-EVENT_LINES:]  # the vehicles' news among them (supervisor)
        self.console.publish(
            ConsoleStatus(
                t=tick.t,
                state=self.sup.sup.state,
                mission_phase="manual" if self.sup.setpoints.manual else "mission",
                mocap_rate=rate,
                mocap_age=now - tick.frame.capture_time,
                body_ages=self.sup.sup.body_ages(now),
                links=links,
                bar_position=tuple(map(float, x.p)),
                bar_yaw=math.atan2(x.n[1], x.n[0]),
                bar_pitch=math.asin(max(-1.0, min(1.0, float(x.n[2])))),
                setpoint_position=tuple(map(float, sp.p)),
                setpoint_yaw=math.atan2(sp.n[1], sp.n[0]),
                position_error=float(np.linalg.norm(x.p - sp.p)),
                cable_angles=tuple(cable_angle(c[2]) for c in x.cable_dirs.tolist()),
                integral=tuple(map(float, tick.output.integral)),
                latency_p50=float(np.percentile(lat, 50)),
                latency_p99=float(np.percentile(lat, 99)),
                deadline_misses=self._misses,
                events=tuple(map(format_event, news[-EVENT_LINES:])),
            )
        )
