"""mocap/frames.py: the frame a simulator builds fast is the frame the constructors build."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np

from mocap.frames import BodyPose, PoseFrame


def test_of_poses_equals_the_constructors():
    poses = np.arange(21, dtype=float).reshape(3, 7)
    names = ("bar", "uav1", "uav2")
    fast = PoseFrame.of_poses(7, 0.07, 0.077, names, poses)
    slow = PoseFrame(
        7,
        0.07,
        0.077,
        tuple(BodyPose(n, poses[j, :3].copy(), poses[j, 3:].copy()) for j, n in enumerate(names)),
    )
    for frame in (fast, pickle.loads(pickle.dumps(fast))):
        assert type(frame) is PoseFrame
        assert (frame.frame_number, frame.capture_time, frame.receive_time) == (7, 0.07, 0.077)
        for a, b in zip(frame.bodies, slow.bodies, strict=True):
            assert type(a) is BodyPose and (a.name, a.valid) == (b.name, True)
            assert a.position.tolist() == b.position.tolist()
            assert a.orientation.tolist() == b.orientation.tolist()
    assert fast.body("uav2").position.tolist() == [14.0, 15.0, 16.0]
    assert dataclasses.replace(fast, frame_number=8).bodies == fast.bodies
    try:
        fast.bodies[0].name = "x"  # type: ignore[misc]
    except dataclasses.FrozenInstanceError:
        pass
    else:
        raise AssertionError("BodyPose of of_poses must stay frozen")
