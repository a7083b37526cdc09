"""The plausibility gate: a pose no physical body could have reached is a bad frame for it.

Per body, against the last pose the gate accepted for that body (capture times, s):

- ``arena``: the position lies outside the arena (the geofence grown by `arena_margin`);
- ``jump``: it is farther than a body can get in dt = capture - last capture, from where it
  was going: ``|p - (p_last + v_last dt)| <= a_max dt^2 / 2 + slack`` and
  ``|p - p_last| <= v_max dt + slack``, where v_last is the velocity between the last two
  accepted poses and `slack` covers the mocap's noise; a body seen again after a gap is
  bounded by the same rule with the gap's dt (so a forged pose can pass only after a gap
  long enough for a real body to have got there).

Per frame: ``time``: its capture time does not advance on the last accepted frame, lies
more than `max_capture_lead` s ahead of its receipt (a clock cannot see the future), or
jumps ahead of the receipt clock by more than `max_capture_jump` s beyond the receipt gap.
A bad frame is dropped whole; a bad body is marked lost in its frame (so the supervisor
holds at T1 and lands at T2, as for a body the cameras lost), never fed to the estimator;
a frame whose every tracked body is bad does not move the gate's clock either.
Every verdict is counted. All checks are O(1) in plain floats (no numpy per frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mocap.frames import BodyPose, PoseFrame

__all__ = ["GATE_REASONS", "PlausibilityGate", "PlausibilityLimits"]

GATE_REASONS = ("time", "arena", "jump")
_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


@dataclass(frozen=True)
class PlausibilityLimits:
    """arena_min, arena_max: m, world frame (z up), the box every body must be in.
    max_speed: m/s, max_acceleration: m/s^2, of any tracked body.  slack: m, allowed on top
    of the motion bound (mocap noise).  max_capture_lead, max_capture_jump: s (see module)."""

    arena_min: tuple[float, float, float]
    arena_max: tuple[float, float, float]
    max_speed: float = 3.0
    max_acceleration: float = 15.0
    slack: float = 0.05
    max_capture_lead: float = 0.05
    max_capture_jump: float = 0.25


class _Last:
    __slots__ = ("t", "vx", "vy", "vz", "x", "y", "z")

    def __init__(self, x: float, y: float, z: float, t: float) -> None:
        self.x, self.y, self.z, self.t = x, y, z, t
        self.vx = self.vy = self.vz = 0.0


class PlausibilityGate:
    """Checks frames in arrival order (`check`); `counts` holds the verdicts by reason."""

    def __init__(self, limits: PlausibilityLimits, body_names: Sequence[str]) -> None:
        self.limits = limits
        self.body_names = tuple(body_names)
        self.counts = dict.fromkeys(GATE_REASONS, 0)
        self.frames_accepted = 0
        self._lo = tuple(float(v) for v in limits.arena_min)
        self._hi = tuple(float(v) for v in limits.arena_max)
        self._last: dict[str, _Last] = {}
        self._capture = -math.inf
        self._receive = -math.inf

    def check(self, frame: PoseFrame) -> PoseFrame | None:
        """`frame` with implausible bodies marked lost, or None for a bad frame (counted)."""
        lim = self.limits
        tc, tr = frame.capture_time, frame.receive_time
        if not (
            tc > self._capture
            and tc <= tr + lim.max_capture_lead
            and (
                self._capture == -math.inf
                or tc - self._capture <= max(tr - self._receive, 0.0) + lim.max_capture_jump
            )
        ):
            self.counts["time"] += 1
            return None
        bad: list[int] = []
        tracked = 0
        lo, hi = self._lo, self._hi
        v_max, a_max, slack = lim.max_speed, lim.max_acceleration, lim.slack
        for i, b in enumerate(frame.bodies):
            if not b.valid:
                continue
            tracked += 1
            p = b.position
            x, y, z = float(p[0]), float(p[1]), float(p[2])
            if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]):
                self.counts["arena"] += 1
                bad.append(i)
                continue
            last = self._last.get(b.name)
            if last is None:
                self._last[b.name] = _Last(x, y, z, tc)
                continue
            dt = tc - last.t
            dx, dy, dz = x - last.x, y - last.y, z - last.z
            ex, ey, ez = dx - last.vx * dt, dy - last.vy * dt, dz - last.vz * dt
            moved = math.sqrt(dx * dx + dy * dy + dz * dz)
            if (
                math.sqrt(ex * ex + ey * ey + ez * ez) > 0.5 * a_max * dt * dt + slack
                or moved > v_max * dt + slack
            ):
                self.counts["jump"] += 1
                bad.append(i)
                continue
            if dt > 0.0:
                last.vx, last.vy, last.vz = dx / dt, dy / dt, dz / dt
            last.x, last.y, last.z, last.t = x, y, z, tc
        if not tracked or len(bad) < tracked:  # a frame of nothing but forgeries keeps no time
            self._capture, self._receive = tc, tr
            self.frames_accepted += 1
        if not bad:
            return frame
        bodies = list(frame.bodies)
        for i in bad:
            bodies[i] = BodyPose(bodies[i].name, _NAN3, _NAN4, False)
        return PoseFrame(frame.frame_number, tc, tr, tuple(bodies))
