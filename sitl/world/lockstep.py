"""The in-process simulated ends of the loop, in lockstep with a `World`.

`SimMocapSource` is the loop's `MocapSource`: it advances the world itself, frame by frame, so
the simulated clock (``world.t``) is driven by the mocap stream and the loop runs as fast as
the CPU allows. `SimVehicleLinks` hands the loop's RC overrides to the world.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Protocol

import numpy as np

from mocap.frames import PoseFrame
from mocap.geometry import quat_from_rotvec, quat_multiply
from sitl.kernels import compiled
from sitl.world.rigid_world import BODIES, World

__all__ = ["SimMocapSource", "SimVehicleLinks", "compiled_pose_noise", "pose_noise"]

_DEFAULT_NAMES = {"bar": "bar", "uav1": "uav1", "uav2": "uav2"}
_EPS = 1e-9  # s: event times this close count as simultaneous


class _HasChannels(Protocol):
    channels: Sequence[int]


class SimMocapSource:
    """Mocap frames of a simulated world (implements `mocap.frames.MocapSource`).

    Frame k is captured at t_k = k / rate_hz (world truth plus noise: Gaussian position noise
    of std `position_noise` m per axis, and a world-frame rotation by a Gaussian rotation
    vector of std `angle_noise` rad per axis) for every t_k >= the world's start time and
    <= `duration`, and is yielded when the world reaches t_k + latency: the world is advanced
    to that time first, so RC commands the loop sends in reply act from then on. Any
    latency >= 0 works (frames in flight are queued). capture_time = t_k,
    receive_time = t_k + latency (the world clock). body_names maps "bar", "uav1", "uav2" to
    the configured names, in the frame's body order.

    The noise of frame k is the k-th block of 6 normals per body from `rng` (position, then
    rotation vector), drawn ahead in batches of up to `NOISE_BATCH` frames (never beyond the
    last frame): the same numbers in the same order as one draw per frame.
    """

    NOISE_BATCH = 256

    def __init__(
        self,
        world: World,
        rate_hz: float,
        duration: float,
        latency: float,
        position_noise: float,
        angle_noise: float,
        rng: np.random.Generator,
        body_names: Mapping[str, str] = _DEFAULT_NAMES,
    ) -> None:
        if rate_hz <= 0.0 or latency < 0.0:
            raise ValueError("need rate_hz > 0 and latency >= 0")
        self.world = world
        self.rate = float(rate_hz)
        self.duration = float(duration)
        self.latency = float(latency)
        self.position_noise = float(position_noise)
        self.angle_noise = float(angle_noise)
        self.rng = rng
        self.body_names = dict(body_names)
        self._keys = list(self.body_names)
        self._names = tuple(self.body_names.values())
        self._closed = False
        self._noise = np.empty(0)
        self._noise_at = 0
        self._add_noise = (
            compiled_pose_noise() if position_noise > 0.0 or angle_noise > 0.0 else None
        )

        fast = getattr(world, "truth_array", None)  # World's, ElasticWorld's: rows in BODIES order
        self._truth: Callable[[], np.ndarray] = (
            fast if fast is not None and self._keys == list(BODIES) else self._truth_rows
        )

    def _truth_rows(self) -> np.ndarray:
        """(bodies, 7) the true poses in body_names order (position, quaternion x y z w)."""
        truth = self.world.truth_floats()
        return np.array([[*truth[key][0], *truth[key][1]] for key in self._keys])

    def _capture(self, k: int, t: float) -> PoseFrame:
        poses = self._truth()
        if self._add_noise is not None:
            at, width = self._noise_at, 6 * len(self._keys)
            if at + width > self._noise.size:
                self._noise, at = self._draw(k, width), 0
            self._add_noise(poses, self._noise, at, self.position_noise, self.angle_noise)
            self._noise_at = at + width
        return PoseFrame.of_poses(k, t, t + self.latency, self._names, poses)

    def _draw(self, k: int, width: int) -> np.ndarray:
        """The normals of frames k, k + 1, ... (up to NOISE_BATCH, none past `duration`)."""
        n = 1
        while n < self.NOISE_BATCH and (k + n) / self.rate <= self.duration + _EPS:
            n += 1
        return self.rng.standard_normal(width * n)

    def frames(self) -> Iterator[PoseFrame]:
        """Advance the world frame by frame and yield each frame at its delivery time."""
        world = self.world
        advance, capture, rate = world.advance, self._capture, self.rate
        end = self.duration + _EPS
        k = max(0, math.ceil(world.t * rate - _EPS))
        pending: deque[PoseFrame] = deque()
        while not self._closed:
            tc = k / rate
            if tc > end:
                tc = math.inf
            td = pending[0].receive_time if pending else math.inf
            if tc == math.inf and td == math.inf:
                return
            if tc <= td + _EPS:
                advance(max(tc, world.t))
                pending.append(capture(k, tc))
                k += 1
            else:
                advance(max(td, world.t))
                yield pending.popleft()

    def close(self) -> None:
        """Stop the stream (the generator ends at its next step)."""
        self._closed = True


def pose_noise(
    poses: np.ndarray, noise: np.ndarray, at: int, position_noise: float, angle_noise: float
) -> None:
    """Mocap noise on poses (n, 7) in place: body j's position plus position_noise times
    noise[at + 6 j : at + 6 j + 3], its quaternion turned (in the world frame) by the rotation
    vector angle_noise times the next three, w kept >= 0 (compiled in `compiled_pose_noise`)."""
    sp, sa = position_noise, angle_noise
    for j in range(poses.shape[0]):
        e = at + 6 * j
        if sp > 0.0:
            poses[j, 0] = poses[j, 0] + sp * noise[e]
            poses[j, 1] = poses[j, 1] + sp * noise[e + 1]
            poses[j, 2] = poses[j, 2] + sp * noise[e + 2]
        if sa > 0.0:
            turn = quat_from_rotvec(sa * noise[e + 3], sa * noise[e + 4], sa * noise[e + 5])
            q = quat_multiply(turn, (poses[j, 3], poses[j, 4], poses[j, 5], poses[j, 6]))
            if q[3] < 0.0:
                q = (-q[0], -q[1], -q[2], -q[3])
            poses[j, 3] = q[0]
            poses[j, 4] = q[1]
            poses[j, 5] = q[2]
            poses[j, 6] = q[3]


@functools.cache
def compiled_pose_noise() -> Callable[..., None]:
    """`pose_noise` compiled (with mocap's quaternion helpers), the mocap source's."""
    return compiled(
        pose_noise,
        quat_from_rotvec=compiled(quat_from_rotvec),
        quat_multiply=compiled(quat_multiply),
    )


class SimVehicleLinks:
    """The loop's vehicle links in a simulation: RC overrides go straight into the world."""

    def __init__(self, world: World) -> None:
        self.world = world
        self._pair = getattr(world, "set_rc_pair", None)  # rigid_world.World's fast path

    def send(self, commands: Sequence[_HasChannels]) -> None:
        """Hand each vehicle its override: commands[0] to uav1, commands[1] to uav2 (anything
        with a `.channels` sequence of µs values, e.g. groundstation's RcCommand)."""
        if self._pair is not None and len(commands) == 2:
            self._pair(commands[0].channels, commands[1].channels)
            return
        for i, cmd in enumerate(commands):
            self.world.set_rc(i, cmd.channels)

    def close(self) -> None:
        """Nothing to release."""
