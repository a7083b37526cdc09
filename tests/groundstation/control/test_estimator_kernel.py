"""The estimator's compiled kernel against its uncompiled self on frames that take every
branch: noise and jitter, lost and invalid bodies, repeated and out-of-order frames,
non-finite values, a zero quaternion, a frame in another body order or lacking a body, loop
times before and after capture; and inputs that are not float64 arrays (the kernels' rule).

Tolerance: the kernel is the same IEEE operations compiled and uncompiled; exp and atan2 come
from the C library in both, sqrt is correctly rounded. 1e-12 relative (1e-15 absolute) leaves
room for a library's last bit, compounded over 400 frames of the filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.control.estimator import (
    STATE_ROWS,
    Estimator,
    EstimatorParams,
    compiled_estimate,
    estimator_constants,
)
from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import quat_from_axis_yaw
from sitl.kernels import uncompiled

RTOL, ATOL = 1e-12, 1e-15

NAMES = ("bar", "uav1", "uav2")


def _frames(seed: int, n: int = 400) -> list[tuple[PoseFrame, float]]:
    """(frame, loop time) pairs of a moving system with every fault the estimator handles."""
    rng = np.random.default_rng(seed)
    out = []
    tc = 0.0
    for k in range(n):
        step = rng.uniform()
        if step < 0.03:
            tc -= 0.003  # an older frame (or, 4 %, the same capture time again)
        elif step < 0.06:
            tc += 0.25  # after a gap
        elif step >= 0.1:
            tc += rng.uniform(0.002, 0.02)  # a frame period with jitter
        yaw = 0.3 * tc + rng.normal(0.0, 0.01)
        n_bar = np.array([math.cos(yaw), math.sin(yaw), 0.05 * math.sin(tc)])
        bodies = []
        for i, name in enumerate(NAMES):
            p = np.array([0.1 * tc, 1.0 - i, 0.4 + 1.4 * (i > 0)]) + rng.normal(0, 1e-3, 3)
            q = quat_from_axis_yaw(n_bar if i == 0 else np.array([1.0, 0.2 * i, 0.0]))
            q = q * rng.uniform(0.5, 2.0)  # not unit: the estimator normalises
            valid = True
            fault = rng.uniform()
            if fault < 0.03:
                p[rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf])
            elif fault < 0.05:
                q = np.zeros(4)
            elif fault < 0.08:
                valid = False
            elif fault < 0.09:
                q[rng.integers(4)] = np.nan
            if (name == "uav2" and k < 5) or (name == "bar" and 150 <= k < 240):
                valid = False  # never seen yet; lost longer than max_gap
            bodies.append(BodyPose(name, p, q, valid))
        if rng.uniform() < 0.03:
            bodies.reverse()  # another order: found by name
        if rng.uniform() < 0.03:
            bodies.pop(rng.integers(3))  # a body the frame lacks
        t = tc + rng.choice([0.0, 0.02, -0.001])
        out.append((PoseFrame(k, tc, t, tuple(bodies)), t))
    return out


def _plain_step(c: np.ndarray, state: np.ndarray, frame: PoseFrame, t: float) -> np.ndarray:
    """`estimate` run uncompiled, with the poses found as `Estimator.step` finds them."""
    poses = []
    for name in NAMES:
        found = [b for b in frame.bodies if b.name == name]
        poses.append(found[0] if found else BodyPose(name, np.zeros(3), np.zeros(4), False))
    seen = sum(1 << k for k, b in enumerate(poses) if b.valid)
    arrays = [a for b in poses for a in (b.position, b.orientation)]
    return uncompiled(compiled_estimate())(state, c, *arrays, seen, frame.capture_time, t)


@pytest.mark.parametrize(
    "params",
    [
        EstimatorParams(attachments=(1.0, -1.0)),
        EstimatorParams((0.7, -1.2), "-y", 10.0, latency_compensation=False, max_gap=0.2),
        EstimatorParams((1.0, -1.0), "z", 25.0),
    ],
)
@pytest.mark.parametrize("seed", [1, 2])
def test_compiled_kernel_equals_its_uncompiled_self(params: EstimatorParams, seed: int):
    est = Estimator(params, NAMES)
    c = estimator_constants(params)
    compiled_state, plain_state = est.initial_state(), np.zeros((STATE_ROWS, 3))
    valid = 0
    for frame, t in _frames(seed):
        compiled_state, x = est.step(compiled_state, frame, t)
        plain_state = _plain_step(c, plain_state, frame, t)
        np.testing.assert_allclose(compiled_state, plain_state, RTOL, ATOL, equal_nan=True)
        assert x.valid == (plain_state[10, 2] == 1.0) and type(x.valid) is bool
        a = compiled_state  # the SystemState is views of the kernel's array
        for field, row in (("p", 0), ("v", 1), ("n", 2), ("omega", 3)):
            assert getattr(x, field).tobytes() == a[row].tobytes()
        assert x.p_uav.tobytes() == a[4:6].tobytes()
        assert x.v_uav.tobytes() == a[6:8].tobytes()
        assert x.cable_dirs.tobytes() == a[8:10].tobytes()
        assert x.yaw_uav.tobytes() == a[10, :2].tobytes()
        assert x.t == t and x.capture_time == frame.capture_time
        valid += x.valid
    assert 100 < valid < 400  # both branches ran


def test_step_is_pure_and_other_inputs_give_the_same_numbers():
    """float32, read-only, list and tuple poses: read-only arrays have their own compiled
    version, the others are converted to float64 arrays first (`sitl.kernels.FrozenKernel`):
    the same bits as float64 arrays; the state passed in is never changed."""
    est = Estimator(EstimatorParams(attachments=(1.0, -1.0)))
    frames = _frames(3, 60)
    st = est.initial_state()
    for frame, t in frames:
        kept = st.copy()
        new, _ = est.step(st, frame, t)
        assert st.tobytes() == kept.tobytes()
        st = new
    reference = st

    def as_(kind: str, a: np.ndarray) -> object:
        if kind == "list":
            return a.tolist()
        if kind == "tuple":
            return tuple(a.tolist())
        b = a.copy()
        b.flags.writeable = False
        return b

    for kind in ("list", "tuple", "readonly"):
        st = est.initial_state()
        for frame, t in frames:
            bodies = tuple(
                BodyPose(b.name, as_(kind, b.position), as_(kind, b.orientation), b.valid)
                for b in frame.bodies
            )
            st, _ = est.step(st, PoseFrame(frame.frame_number, frame.capture_time, t, bodies), t)
        assert st.tobytes() == reference.tobytes(), kind
    # float32 poses: the numbers of the same poses rounded to float32 and passed as float64
    st32, st64 = est.initial_state(), est.initial_state()
    for frame, t in frames:
        b32 = tuple(
            BodyPose(
                b.name, b.position.astype(np.float32), b.orientation.astype(np.float32), b.valid
            )
            for b in frame.bodies
        )
        b64 = tuple(
            BodyPose(
                b.name, p.position.astype(np.float64), p.orientation.astype(np.float64), b.valid
            )
            for b, p in zip(frame.bodies, b32, strict=True)
        )
        st32, _ = est.step(st32, PoseFrame(0, frame.capture_time, t, b32), t)
        st64, _ = est.step(st64, PoseFrame(0, frame.capture_time, t, b64), t)
    assert st32.tobytes() == st64.tobytes()
