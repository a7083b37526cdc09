"""The plausibility gate: a pose no physical body could have reached is a bad frame for it.

Per body, against the last pose the gate accepted for that body (capture times, s):

- ``arena``: the position lies outside the arena (the geofence grown by `arena_margin`);
- ``jump``: it is farther than a body can get in dt = capture - last capture, from where it
  was going: ``|p - (p_last + v_last dt)| <= a_max dt^2 / 2 + slack`` and
  ``|p - p_last| <= v_max dt + slack``, where v_last is the velocity between the last two
  accepted poses and `slack` covers the mocap's noise;
- ``unconfirmed``: a body seen for the first time, or again after more than
  `reacquire_after` s, is believed only once `confirm_frames` consecutive poses agree with
  each other by the rule above. The same confirmation re-anchors a body whose poses keep
  failing ``jump`` (the confirmed pose was wrong, or the body really was moved): so a
  forger must out-send the mocap system, frame after frame, to be believed; one forged
  frame after a gap is not enough.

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

GATE_REASONS = ("time", "arena", "jump", "unconfirmed")
_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


@dataclass(frozen=True)
class PlausibilityLimits:
    """arena_min, arena_max: m, world frame (z up), the box every body must be in.
    max_speed: m/s, max_acceleration: m/s^2, of any tracked body.  slack: m, allowed on top
    of the motion bound (mocap noise).  max_capture_lead, max_capture_jump: s (see module).
    reacquire_after: s unseen after which a body must be confirmed again; confirm_frames:
    how many consecutive consistent poses confirm it."""

    arena_min: tuple[float, float, float]
    arena_max: tuple[float, float, float]
    max_speed: float = 3.0
    max_acceleration: float = 15.0
    slack: float = 0.05
    max_capture_lead: float = 0.05
    max_capture_jump: float = 0.25
    reacquire_after: float = 0.1
    confirm_frames: int = 3


class _Pose:
    __slots__ = ("count", "t", "vx", "vy", "vz", "x", "y", "z")

    def __init__(self, x: float, y: float, z: float, t: float) -> None:
        self.x, self.y, self.z, self.t = x, y, z, t
        self.vx = self.vy = self.vz = 0.0
        self.count = 1

    def step(self, x: float, y: float, z: float, t: float) -> None:
        dt = t - self.t
        self.vx, self.vy, self.vz = (x - self.x) / dt, (y - self.y) / dt, (z - self.z) / dt
        self.x, self.y, self.z, self.t = x, y, z, t
        self.count += 1


class PlausibilityGate:
    """Checks frames in arrival order (`check`); `counts` holds the verdicts by reason."""

    def __init__(self, limits: PlausibilityLimits, body_names: Sequence[str]) -> None:
        self.limits = limits
        self.body_names = tuple(body_names)
        self.counts = dict.fromkeys(GATE_REASONS, 0)
        self.frames_accepted = 0
        self._lo = tuple(float(v) for v in limits.arena_min)
        self._hi = tuple(float(v) for v in limits.arena_max)
        self._ref: dict[str, _Pose] = {}
        self._candidate: dict[str, _Pose] = {}
        self._capture = -math.inf
        self._receive = -math.inf

    def _reachable(self, ref: _Pose, x: float, y: float, z: float, t: float) -> bool:
        """From `ref`, could a body be at (x, y, z) at t (the jump rule of the module)?"""
        lim = self.limits
        dt = t - ref.t
        if not 0.0 < dt <= lim.reacquire_after:
            return False
        dx, dy, dz = x - ref.x, y - ref.y, z - ref.z
        ex, ey, ez = dx - ref.vx * dt, dy - ref.vy * dt, dz - ref.vz * dt
        return (
            math.sqrt(ex * ex + ey * ey + ez * ez)
            <= 0.5 * lim.max_acceleration * dt * dt + lim.slack
            and math.sqrt(dx * dx + dy * dy + dz * dz) <= lim.max_speed * dt + lim.slack
        )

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
            name = b.name
            ref = self._ref.get(name)
            if ref is not None and self._reachable(ref, x, y, z, tc):
                ref.step(x, y, z, tc)
                self._candidate.pop(name, None)
                continue
            # not reachable from the confirmed pose (or none within reacquire_after): a
            # candidate, confirmed by confirm_frames consecutive mutually reachable poses
            cand = self._candidate.get(name)
            if cand is not None and self._reachable(cand, x, y, z, tc):
                cand.step(x, y, z, tc)
            else:
                cand = self._candidate[name] = _Pose(x, y, z, tc)
            if cand.count >= lim.confirm_frames:
                self._ref[name] = self._candidate.pop(name)
                continue
            fresh = ref is not None and 0.0 < tc - ref.t <= lim.reacquire_after
            self.counts["jump" if fresh else "unconfirmed"] += 1
            bad.append(i)
        if not tracked or len(bad) < tracked:  # a frame of nothing but forgeries keeps no time
            self._capture, self._receive = tc, tr
            self.frames_accepted += 1
        if not bad:
            return frame
        bodies = list(frame.bodies)
        for i in bad:
            bodies[i] = BodyPose(bodies[i].name, _NAN3, _NAN4, False)
        return PoseFrame(frame.frame_number, tc, tr, tuple(bodies))
