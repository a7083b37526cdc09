"""The flight's set-points: the lift-off prefix of the mission and the operator's moves."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from groundstation.config import Config, Mission, MissionTarget
from groundstation.pipeline import MissionSetpoints, TargetSetpoints
from groundstation.signals import Setpoint
from mocap.geometry import rotate_z


def liftoff_mission(
    mission: Mission, bar_position: np.ndarray, bar_direction: np.ndarray, settle: float = 3.0
) -> tuple[Mission, float]:
    """The mission preceded by a lift-off from where the bar rests.

    The set-point starts at the bar's resting pose (so p_i* = p + d_i n + l_i e3 puts each
    vehicle straight above its attachment with the cable just taut) and rises smoothly to
    the mission's first target; the integral builds while the bar still rests on the floor
    (errata, "properties"). Returns the mission in flight time (its targets and disturbances
    moved by the offset) and the mission's offset.
    """
    n = np.array([bar_direction[0], bar_direction[1], 0.0])
    n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-6 else np.array([1.0, 0.0, 0.0])
    first = mission.targets[0]
    rest = MissionTarget(0.0, _vec3(bar_position), _vec3(n))
    up = MissionTarget(settle, first.position, first.direction)
    # the rise takes at most height / max_speed * 15/8 (setpoints.py); leave 2x that
    rise = float(np.linalg.norm(np.asarray(first.position) - bar_position))
    offset = settle + 2.0 * 15.0 / 8.0 * max(rise, 0.5) / 0.25 + 5.0
    start = MissionTarget(offset, first.position, first.direction)  # marks the mission's start
    later = tuple(replace(t, t=t.t + offset) for t in mission.targets[1:])
    targets = (rest, up, start, *later)
    kicks = tuple(replace(d, t=d.t + offset) for d in mission.disturbances)
    return (
        replace(mission, targets=targets, disturbances=kicks, duration=mission.duration + offset),
        offset,
    )


def admittance_liftoff_mission(
    mission: Mission, transport_time: float, settle: float = 10.0
) -> tuple[Mission, float]:
    """The mission preceded by the admittance law's lift-off: its first target held from the
    start, where the law's own transport (19) carries π_A from the input that holds the
    vehicles at rest on the floor to the target's π̄_A over `transport_time` (s;
    `AdmittanceLaw.initial_state` with `from_rest`), then `settle` s. Returns the mission in
    flight time and its offset (transport_time + settle)."""
    offset = transport_time + settle
    first = mission.targets[0]
    later = tuple(replace(t, t=t.t + offset) for t in mission.targets[1:])
    targets = (replace(first, t=0.0), replace(first, t=offset), *later)
    kicks = tuple(replace(d, t=d.t + offset) for d in mission.disturbances)
    return (
        replace(mission, targets=targets, disturbances=kicks, duration=mission.duration + offset),
        offset,
    )


def flight_mission(
    config: Config, mission: Mission, bar_position: np.ndarray, bar_direction: np.ndarray
) -> tuple[Mission, float]:
    """The mission as `fly` flies it from the bar at rest: `liftoff_mission` for the PID law,
    `admittance_liftoff_mission` for the admittance law; and the mission's offset (s)."""
    if config.controller.type == "admittance":
        return admittance_liftoff_mission(mission, config.controller.admittance.transport_time)
    return liftoff_mission(mission, bar_position, bar_direction)


def _planned(mission: Mission, config: Config) -> MissionSetpoints | TargetSetpoints:
    """The PID law's blended set-points, the admittance law's held targets ((19) blends)."""
    if config.controller.type == "admittance":
        return TargetSetpoints(mission)
    return MissionSetpoints(mission, config)


class FlightSetpoints:
    """The mission's set-points plus the operator's: a step or yaw command appends a target
    now (blended by the same minimum-jerk shaper for the PID law, held for the admittance law,
    whose (19) blends); resume returns to the mission."""

    def __init__(self, mission: Mission, config: Config) -> None:
        self.config = config
        self.mission = _planned(mission, config)
        self.manual: MissionSetpoints | TargetSetpoints | None = None
        self._manual_targets: list[MissionTarget] = []
        self._return_at = math.inf

    def _source(self, t: float) -> MissionSetpoints | TargetSetpoints:
        if self.manual is not None and t >= self._return_at:
            # back on the mission (a target that moved during the blend is joined here)
            self.manual, self._manual_targets, self._return_at = None, [], math.inf
        return self.manual if self.manual is not None else self.mission

    def __call__(self, t: float) -> Setpoint:
        return self._source(t)(t)

    def rate(self, t: float) -> Any:
        return self._source(t).rate(t)

    def _append(self, t: float, position: np.ndarray, direction: np.ndarray) -> None:
        now = self(t)
        if not self._manual_targets:
            self._manual_targets = [MissionTarget(0.0, _vec3(now.p), _vec3(now.n))]
        self._manual_targets.append(
            MissionTarget(
                max(t, self._manual_targets[-1].t),
                _vec3(position),
                _vec3(direction),
            )
        )
        mission = Mission(duration=math.inf, targets=tuple(self._manual_targets))
        self.manual = _planned(mission, self.config)
        self._return_at = math.inf

    def step(self, t: float, delta: Sequence[float]) -> None:
        now = self(t)
        target = self._manual_targets[-1] if self._manual_targets else None
        base = np.asarray(target.position) if target else now.p
        base_n = np.asarray(target.direction) if target else now.n
        self._append(t, base + np.asarray(delta, dtype=float), base_n)

    def yaw(self, t: float, dpsi: float) -> None:
        now = self(t)
        target = self._manual_targets[-1] if self._manual_targets else None
        base = np.asarray(target.position) if target else now.p
        n = np.asarray(target.direction) if target else now.n
        self._append(t, base, np.array(rotate_z(n, dpsi), dtype=float))

    def resume(self, t: float) -> None:
        """Blend from the operator's set-point to the mission's, then follow the mission."""
        if self.manual is None:
            return
        target = self.mission(t)
        self._append(t, target.p, target.n)
        self._return_at = self.manual.settled_at


def _vec3(a: Any) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in a)
    return (x, y, z)
