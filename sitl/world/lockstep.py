"""The in-process simulated ends of the loop, in lockstep with a `World`.

`SimMocapSource` is the loop's `MocapSource`: it advances the world itself, frame by frame, so
the simulated clock (``world.t``) is driven by the mocap stream and the loop runs as fast as
the CPU allows. `SimVehicleLinks` hands the loop's RC overrides to the world.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from typing import Protocol

import numpy as np

from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import quat_from_rotvec, quat_multiply
from sitl.world.rigid_world import World

__all__ = ["SimMocapSource", "SimVehicleLinks"]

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
    """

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
        self._closed = False

    def _capture(self, k: int, t: float) -> PoseFrame:
        truth = self.world.truth_floats()
        keys = list(self.body_names)
        sp, sa = self.position_noise, self.angle_noise
        noise = (
            self.rng.standard_normal(6 * len(keys)).tolist()
            if sp > 0.0 or sa > 0.0
            else [0.0] * (6 * len(keys))
        )
        bodies = []
        for j, key in enumerate(keys):
            pos, quat = truth[key]
            e = noise[6 * j : 6 * j + 6]
            if sp > 0.0:
                pos = (pos[0] + sp * e[0], pos[1] + sp * e[1], pos[2] + sp * e[2])
            if sa > 0.0:
                quat = quat_multiply(quat_from_rotvec(sa * e[3], sa * e[4], sa * e[5]), quat)
                if quat[3] < 0.0:
                    quat = (-quat[0], -quat[1], -quat[2], -quat[3])
            bodies.append(
                BodyPose(
                    name=self.body_names[key], position=np.array(pos), orientation=np.array(quat)
                )
            )
        return PoseFrame(
            frame_number=k, capture_time=t, receive_time=t + self.latency, bodies=tuple(bodies)
        )

    def frames(self) -> Iterator[PoseFrame]:
        """Advance the world frame by frame and yield each frame at its delivery time."""
        world = self.world
        k = max(0, math.ceil(world.t * self.rate - _EPS))
        pending: deque[PoseFrame] = deque()
        while not self._closed:
            tc = k / self.rate
            if tc > self.duration + _EPS:
                tc = math.inf
            td = pending[0].receive_time if pending else math.inf
            if tc == math.inf and td == math.inf:
                return
            if tc <= td + _EPS:
                world.advance(max(tc, world.t))
                pending.append(self._capture(k, tc))
                k += 1
            else:
                world.advance(max(td, world.t))
                yield pending.popleft()

    def close(self) -> None:
        """Stop the stream (the generator ends at its next step)."""
        self._closed = True


class SimVehicleLinks:
    """The loop's vehicle links in a simulation: RC overrides go straight into the world."""

    def __init__(self, world: World) -> None:
        self.world = world

    def send(self, commands: Sequence[_HasChannels]) -> None:
        """Hand each vehicle its override: commands[0] to uav1, commands[1] to uav2 (anything
        with a `.channels` sequence of µs values, e.g. groundstation's RcCommand)."""
        for i, cmd in enumerate(commands):
            self.world.set_rc(i, cmd.channels)

    def close(self) -> None:
        """Nothing to release."""
