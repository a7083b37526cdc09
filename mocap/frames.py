"""The data a motion-capture source yields: one `PoseFrame` per mocap frame.

Positions in metres, world frame z up; quaternions (x, y, z, w) body to world.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["BodyPose", "MocapSource", "PoseFrame"]

_new = object.__new__


@dataclass(frozen=True)
class BodyPose:
    """One rigid body in one frame.

    name: the configured body name (``bar``, ``uav1``, ``uav2``).
    position: (3,) m, world frame.  orientation: (4,) quaternion x, y, z, w, body to world.
    valid: False when the mocap system lost the body (position/orientation then NaN).
    """

    name: str
    position: np.ndarray
    orientation: np.ndarray
    valid: bool = True


@dataclass(frozen=True)
class PoseFrame:
    """Every body of one mocap frame.

    frame_number: the mocap system's counter.  capture_time: s, when the cameras exposed
    (the mocap system's clock mapped to the loop clock).  receive_time: s, loop clock, when
    the frame reached us.  bodies: one BodyPose per configured body, in config order.
    """

    frame_number: int
    capture_time: float
    receive_time: float
    bodies: tuple[BodyPose, ...]

    @classmethod
    def of_poses(
        cls,
        frame_number: int,
        capture_time: float,
        receive_time: float,
        names: Sequence[str],
        poses: np.ndarray,
    ) -> PoseFrame:
        """A frame of valid bodies: body j is names[j] with row j of poses (n, 7), position
        then quaternion x, y, z, w (views of `poses`, which the frame then owns). Equal to
        calling the constructors; it fills the frozen fields directly, 3x faster (the fast
        simulation builds one frame per tick)."""
        positions, orientations = poses[:, :3], poses[:, 3:]
        bodies = []
        for j, name in enumerate(names):
            b = _new(BodyPose)
            d = b.__dict__
            d["name"] = name
            d["position"] = positions[j]
            d["orientation"] = orientations[j]
            d["valid"] = True
            bodies.append(b)
        frame = _new(cls)
        d = frame.__dict__
        d["frame_number"] = frame_number
        d["capture_time"] = capture_time
        d["receive_time"] = receive_time
        d["bodies"] = tuple(bodies)
        return frame

    def body(self, name: str) -> BodyPose:
        """The body called `name`; KeyError if the frame does not carry it."""
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)


class MocapSource(Protocol):
    """A swappable loop end that yields pose frames (Qualisys, UDP, MCAP replay, sim)."""

    def frames(self) -> Iterator[PoseFrame]:
        """Yield frames as they arrive; ends when the source is exhausted or closed."""
        ...

    def close(self) -> None:
        """Release sockets and files."""
        ...
