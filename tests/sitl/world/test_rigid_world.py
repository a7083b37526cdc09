"""The simulated world: plant + attitude inner loop (P&D (35)-(36)) + STABILIZE RC handling,
thrust curve and battery, impulses, truth poses; and its in-process loop ends."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from mocap.geometry import quat_from_axis_yaw, quat_to_matrix, yaw_of_quat
from sitl.model.arducopter import (
    BatteryParams,
    default_arducopter_params,
    delivered_thrust,
    stabilize_targets,
    thrust_direction,
)
from sitl.model.rigid import equilibrium
from sitl.world.lockstep import SimMocapSource, SimVehicleLinks
from sitl.world.rigid_world import Impulse, World, WorldParams
from tests.support import paper_rigid_params

G = 9.81
RIGID = paper_rigid_params()
VEHICLE = default_arducopter_params(thrust_max=32.0, hover_throttle=0.5)
NO_DRAIN = BatteryParams(0.0, 12.6, 10.5, 15.0)
DRAIN = BatteryParams(0.05, 12.6, 10.5, 15.0)
PARAMS = WorldParams(
    rigid=RIGID,
    vehicles=(VEHICLE, VEHICLE),
    battery=NO_DRAIN,
    attitude_gain=8.0,
    headings=(0.0, 0.0),
    step=0.005,
)
P_STAR = np.array([0.0, 0.0, 0.4])
N_STAR = np.array([0.0, 1.0, 0.0])
E3 = np.array([0.0, 0.0, 1.0])
TRIM = (1500, 1500, 1500, 1500) + (65535,) * 14


def _sticks(roll=1500, pitch=1500, throttle=1500, yaw=1500) -> tuple[int, ...]:
    return (roll, pitch, throttle, yaw) + (65535,) * 14


def _momentum(world: World) -> np.ndarray:
    s, rp = world.state, world.params.rigid
    m1, m2 = rp.vehicle_masses
    return rp.bar_mass * s.v + m1 * s.v_uav[0] + m2 * s.v_uav[1]


def _residual(world: World) -> float:
    s, rp = world.state, world.params.rigid
    res = [abs(np.linalg.norm(s.n) - 1.0), abs(s.n @ s.omega)]
    for i, (d, L) in enumerate(zip(rp.attachments, rp.cable_lengths, strict=True)):
        q = s.p_uav[i] - (s.p + d * s.n)
        qd = s.v_uav[i] - (s.v + d * np.cross(s.omega, s.n))
        res += [abs(np.linalg.norm(q) - L), abs(q @ qd)]
    return max(res)


def test_airborne_world_holds_the_equilibrium():
    world = World.airborne(PARAMS, P_STAR, N_STAR)
    state0, forces = equilibrium(RIGID, P_STAR, N_STAR)
    np.testing.assert_allclose(world.forces(), forces, atol=1e-12)
    np.testing.assert_allclose(world.tensions(), [0.33 * G / 2] * 2, rtol=1e-12)
    world.advance(5.0)
    assert world.t == 5.0
    s = world.state
    np.testing.assert_allclose(s.p, state0.p, atol=1e-12)
    np.testing.assert_allclose(s.p_uav, state0.p_uav, atol=1e-12)
    np.testing.assert_allclose(world.thrust_dirs, [E3, E3], atol=1e-15)


def test_battery_drain_lowers_thrust_and_momentum_follows():
    """With r_i = e3 held, the total momentum obeys Σ u_i - M g e3 exactly: thrust falling
    linearly at rate a of full per minute gives Δp_z = -F0 a t² / 120."""
    world = World.airborne(replace(PARAMS, battery=DRAIN), P_STAR, N_STAR)
    F0 = world.forces()[:, 2].sum()
    world.advance(4.0)
    F4 = world.forces()[:, 2].sum()
    np.testing.assert_allclose(F4, F0 * (1.0 - 0.05 * 4.0 / 60.0), rtol=1e-12)
    thr = world.throttles[0]
    assert delivered_thrust(thr, 4.0, VEHICLE, DRAIN) < delivered_thrust(thr, 0.0, VEHICLE, DRAIN)
    np.testing.assert_allclose(_momentum(world), [0.0, 0.0, -F0 * 0.05 * 16.0 / 120.0], atol=1e-10)
    assert world.state.p[2] < P_STAR[2] - 1e-3  # the bar sinks


def test_impulses_change_momentum_by_the_impulse():
    imps = (
        Impulse(t=1.0, body="bar", impulse=(0.0, 0.5, 0.0)),
        Impulse(t=1.5, body="uav1", impulse=(0.3, -0.2, 0.1)),
        Impulse(t=2.25, body="uav2", impulse=(-0.1, 0.0, 0.4)),
    )
    world = World.airborne(replace(PARAMS, impulses=imps), P_STAR, N_STAR)
    world.advance(0.999)
    np.testing.assert_allclose(_momentum(world), 0.0, atol=1e-12)
    world.advance(1.0)  # the impulse at t_end is applied
    np.testing.assert_allclose(_momentum(world), [0.0, 0.5, 0.0], atol=1e-12)
    # along the bar, perpendicular to the (vertical) cables: no impulsive tension, the bar
    # takes the whole Δv = J/m
    np.testing.assert_allclose(world.state.v, [0.0, 0.5 / 0.33, 0.0], atol=1e-12)
    np.testing.assert_allclose(world.state.v_uav, 0.0, atol=1e-12)
    world.advance(1.4999)
    world.advance(1.4999 + 1e-13)  # a negligible span is a no-op that lands on t_end
    assert world.t == 1.4999 + 1e-13
    v_before = world.state.v_uav[0].copy()
    p_before = _momentum(world)
    world.advance(1.5)  # the uav1 impulse: its vertical part pulls the bar through the cable
    np.testing.assert_allclose(_momentum(world) - p_before, [0.3, -0.2, 0.1], atol=1e-12)
    dv = world.state.v_uav[0] - v_before
    assert 0.0 < dv[2] < 0.1 / 1.442 - 1e-3
    assert _residual(world) < 1e-12
    world.advance(3.0)
    # thrust balances gravity with r_i = e3, so only the impulses change the momentum
    np.testing.assert_allclose(_momentum(world), [0.2, 0.3, 0.5], atol=1e-11)
    assert _residual(world) < 1e-12
    world.advance(4.0)
    np.testing.assert_allclose(_momentum(world), [0.2, 0.3, 0.5], atol=1e-11)


def test_attitude_inner_loop_follows_36():
    """(36): the angle θ between r and r_d obeys θ' = -k_θ sin θ, tan(θ/2) = tan(θ0/2) e^{-k t}."""
    world = World.airborne(PARAMS, P_STAR, N_STAR)
    chans = _sticks(roll=1700, pitch=1350)
    world.set_rc(0, chans)
    tg = stabilize_targets(chans, VEHICLE)
    rd = thrust_direction(tg.roll, tg.pitch, 0.0)
    th0 = math.acos(rd @ E3)
    assert th0 > 0.2
    for t in (0.05, 0.1, 0.3):
        world.advance(t)
        th = math.acos(min(1.0, world.thrust_dirs[0] @ rd))
        expected = 2.0 * math.atan(math.tan(th0 / 2) * math.exp(-8.0 * t))
        assert abs(th - expected) < 1e-12  # closed form in the world
    np.testing.assert_allclose(world.thrust_dirs[1], E3, atol=1e-15)  # uav2 untouched


@pytest.mark.parametrize("headings", [(0.7, -2.0), (math.pi / 2, math.pi / 2)])
def test_headings_respected(headings):
    world = World.airborne(replace(PARAMS, headings=headings), P_STAR, N_STAR)
    chans = _sticks(pitch=1380)  # nose down: thrust tilts forward along the heading
    for i in (0, 1):
        world.set_rc(i, chans)
    world.advance(3.0)
    tg = stabilize_targets(chans, VEHICLE)
    truth = world.truth()
    for i, h in enumerate(headings):
        r = world.thrust_dirs[i]
        np.testing.assert_allclose(r, thrust_direction(tg.roll, tg.pitch, h), atol=1e-9)
        horiz = r[:2] / np.linalg.norm(r[:2])
        np.testing.assert_allclose(horiz, [math.cos(h), math.sin(h)], atol=1e-9)
        pos, q = truth[f"uav{i + 1}"]
        np.testing.assert_allclose(pos, world.state.p_uav[i], atol=0)
        assert abs(math.remainder(yaw_of_quat(q) - h, 2 * math.pi)) < 1e-9
        np.testing.assert_allclose(quat_to_matrix(q)[:, 2], r, atol=1e-12)
    pos, q = truth["bar"]
    np.testing.assert_allclose(pos, world.state.p, atol=0)
    np.testing.assert_allclose(q, quat_from_axis_yaw(world.state.n), atol=1e-12)


def test_target_direction_is_vehicle_thrust_direction():
    rng = np.random.default_rng(2)
    state = equilibrium(RIGID, P_STAR, N_STAR)[0]
    for _ in range(20):
        h = float(rng.uniform(-4, 4))
        world = World(replace(PARAMS, headings=(h, 0.0)), state)
        chans = _sticks(*(int(v) for v in rng.integers(1100, 1901, 2)))
        world.set_rc(0, chans)
        tg = stabilize_targets(chans, VEHICLE)
        rd = thrust_direction(tg.roll, tg.pitch, h)
        np.testing.assert_allclose(world.target_directions[0], rd, atol=1e-15)


def test_yaw_stick_turns_the_heading():
    world = World.airborne(replace(PARAMS, headings=(0.3, 0.0)), P_STAR, N_STAR)
    chans = _sticks(throttle=1500, yaw=1700)
    world.set_rc(0, chans)
    rate = stabilize_targets(chans, VEHICLE).yaw_rate  # NED: clockwise from above
    assert rate > 0.0
    world.advance(0.5)
    assert world.headings[0] == pytest.approx(0.3 - 0.5 * rate, abs=1e-12)
    assert world.headings[1] == 0.0
    assert (
        abs(math.remainder(yaw_of_quat(world.truth()["uav1"][1]) - world.headings[0], 2 * math.pi))
        < 1e-9
    )


def test_constraints_hold_over_60_s_of_flight():
    world = World.airborne(replace(PARAMS, battery=DRAIN), P_STAR, N_STAR)
    links = SimVehicleLinks(world)

    @dataclass(frozen=True)
    class Cmd:
        channels: tuple[int, ...]

    worst = 0.0
    for k in range(1, 6001):
        t = k * 0.01
        c1 = _sticks(
            roll=1500 + round(60 * math.sin(1.3 * t)),
            pitch=1500 + round(60 * math.cos(0.7 * t)),
            throttle=1500 + round(40 * math.sin(2.1 * t)),
        )
        c2 = _sticks(roll=1500 - round(50 * math.sin(0.9 * t)), throttle=1510)
        links.send([Cmd(c1), Cmd(c2)])
        world.advance(t)
        if k % 20 == 0:
            worst = max(worst, _residual(world))
    assert worst < 1e-9
    assert np.linalg.norm(world.state.v) > 0.1  # it did fly around


def test_step_size_error_against_a_fine_reference():
    """5 ms and 10 ms steps against 0.5 ms over 10 s of open-loop varying inputs that move
    the bar ~9 m (docs/plant.md lists the measured errors)."""

    def run(step):
        world = World.airborne(replace(PARAMS, step=step), P_STAR, N_STAR)
        for k in range(1, 1001):
            t = k * 0.01
            world.set_rc(0, _sticks(roll=1500 + round(80 * math.sin(1.1 * t))))
            world.set_rc(1, _sticks(pitch=1500 + round(80 * math.sin(0.8 * t))))
            world.advance(t)
        return world.state

    def err(a, b):
        return max(np.abs(a.p - b.p).max(), np.abs(a.p_uav - b.p_uav).max())

    fine = run(0.0005)
    assert np.linalg.norm(fine.p - P_STAR) > 5.0  # the inputs moved it
    assert err(fine, run(0.005)) < 1e-6  # measured 2.9e-7 m
    assert err(fine, run(0.01)) < 2e-5  # measured 7.8e-6 m


@pytest.mark.parametrize("latency", [0.0, 0.004, 0.025])
def test_mocap_source_timing_and_truth(latency):
    """Frames carry the truth at capture time; commands sent on a frame act from its
    delivery time on (checked against a twin world driven by the same schedule)."""
    world = World.airborne(replace(PARAMS, battery=DRAIN), P_STAR, N_STAR)
    src = SimMocapSource(world, 100.0, 0.5, latency, 0.0, 0.0, np.random.default_rng(0))
    links = SimVehicleLinks(world)

    @dataclass(frozen=True)
    class Cmd:
        channels: tuple[int, ...]

    frames, sent = [], []
    for frame in src.frames():
        k = frame.frame_number
        assert frame.capture_time == pytest.approx(k / 100.0, abs=1e-12)
        assert frame.receive_time == pytest.approx(k / 100.0 + latency, abs=1e-12)
        assert world.t == pytest.approx(frame.receive_time, abs=1e-9)
        cmd = _sticks(roll=1500 + 10 * (k % 7), throttle=1520 + k)
        links.send([Cmd(cmd), Cmd(TRIM)])
        frames.append(frame)
        sent.append((world.t, cmd))
    assert [f.frame_number for f in frames] == list(range(51))  # t_k = 0, 0.01, ..., 0.5
    # the twin: the same events in time order (captures first at equal times)
    twin = World.airborne(replace(PARAMS, battery=DRAIN), P_STAR, N_STAR)
    events = sorted(
        [(f.capture_time, 0, f) for f in frames] + [(t, 1, c) for t, c in sent],
        key=lambda e: (round(e[0], 9), e[1]),
    )
    for t, kind, item in events:
        twin.advance(max(t, twin.t))
        if kind == 1:
            twin.set_rc(0, item)
            twin.set_rc(1, TRIM)
            continue
        truth = twin.truth()
        for body in item.bodies:
            np.testing.assert_allclose(body.position, truth[body.name][0], atol=1e-12)
            np.testing.assert_allclose(body.orientation, truth[body.name][1], atol=1e-12)
    assert np.linalg.norm(world.state.p - P_STAR) > 1e-3  # the commands did something


def test_mocap_noise_statistics_and_close():
    world = World.airborne(PARAMS, P_STAR, N_STAR)
    src = SimMocapSource(world, 100.0, 20.0, 0.01, 0.002, 0.01, np.random.default_rng(1))
    pos, ang = [], []
    q_bar = quat_from_axis_yaw(N_STAR)
    for frame in src.frames():
        b = frame.body("bar")
        pos.append(b.position - P_STAR)
        # rotation angle between measured and true bar attitude
        dot = abs(float(b.orientation @ q_bar))
        ang.append(2.0 * math.acos(min(1.0, dot)))
        if len(pos) == 1000:
            src.close()
    assert len(pos) == 1000
    std = np.std(np.array(pos), axis=0)
    np.testing.assert_allclose(std, 0.002, rtol=0.1)
    # |rotation vector| of 3 iid N(0, s²) is Maxwell: mean 2 s sqrt(2/pi)
    assert np.mean(ang) == pytest.approx(0.01 * 2 * math.sqrt(2 / math.pi), rel=0.1)


def _frames_and_states(plain: bool, batch: int | None = None) -> tuple[list, list]:
    """4 s through SimMocapSource with noise: changing sticks (yaw too), an impulse, drain
    and a true thrust curve, the world compiled or its kernels' plain Python."""
    vehicle = replace(VEHICLE, true_thrust_expo=0.5)
    imps = (Impulse(t=1.234, body="bar", impulse=(0.0, 0.2, 0.0)),)
    params = replace(PARAMS, vehicles=(vehicle, VEHICLE), battery=DRAIN, impulses=imps)
    world = World.airborne(params, P_STAR, N_STAR, plain=plain)
    src = SimMocapSource(world, 100.0, 4.0, 0.007, 0.001, 0.01, np.random.default_rng(9))
    if batch is not None:
        src.NOISE_BATCH = batch
    links = SimVehicleLinks(world)

    @dataclass(frozen=True)
    class Cmd:
        channels: tuple[int, ...]

    frames, states = [], []
    for frame in src.frames():
        k = frame.frame_number
        c1 = _sticks(
            1500 + 40 * (k % 5), 1480 + k % 50, 1490 + (k * 7) % 40, 1500 + 60 * (k // 100)
        )
        c2 = _sticks(1520 - k % 30, 1500, 1505, 1450 if k % 200 < 100 else 1500)
        links.send([Cmd(c1), Cmd(c2)])
        frames.append([(b.position.tolist(), b.orientation.tolist()) for b in frame.bodies])
        states.append((world.t, world.state_floats(), world.headings, world.throttles))
        states.append(world.target_directions.tolist() + world.thrust_dirs.tolist())
        states.append({k: (p.tolist(), q.tolist()) for k, (p, q) in world.truth().items()})
    return frames, states


def _numbers(v: object) -> list[float]:
    """Every number of a nested structure of lists, tuples and dicts, in order."""
    if isinstance(v, dict):
        return [x for k in sorted(v) for x in _numbers(v[k])]
    if isinstance(v, list | tuple):
        return [x for a in v for x in _numbers(a)]
    return [float(v)]  # type: ignore[arg-type]


def test_compiled_world_equals_its_uncompiled_kernels():
    """The compiled kernels (advance, set_rc_pair, truth) and the mocap noise against their
    uncompiled selves, the noise drawn one frame at a time, over 4 s of flight: the same IEEE
    operations; libm's hypot (the compiled truth) and CPython's differ in the last bit, which
    a 4 s closed loop does not amplify beyond 1e-12 relative."""
    frames, states = _frames_and_states(plain=False)
    plain_frames, plain_states = _frames_and_states(plain=True, batch=1)
    assert len(frames) == 401
    np.testing.assert_allclose(_numbers(frames), _numbers(plain_frames), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(_numbers(states), _numbers(plain_states), rtol=1e-12, atol=1e-12)


def test_set_rc_pair_is_set_rc_twice_and_short_overrides_read_nothing():
    a = World.airborne(PARAMS, P_STAR, N_STAR)
    b = World.airborne(PARAMS, P_STAR, N_STAR)
    for c1, c2 in [(_sticks(1600, 1450, 1550, 1700), _sticks(1400)), ((1600, 1450), TRIM)]:
        a.set_rc_pair(c1, c2)
        b.set_rc(0, c1)
        b.set_rc(1, c2)
        a.advance(a.t + 0.05)
        b.advance(b.t + 0.05)
        assert a.state_floats() == b.state_floats()
        assert a.target_directions.tolist() == b.target_directions.tolist()
    assert a.throttles[0] == 0.0  # channel 3 missing: throttle at its minimum


def test_pose_noise_kernel_equals_its_plain_python():
    from sitl.world.lockstep import compiled_pose_noise, pose_noise

    rng = np.random.default_rng(3)
    for sp, sa in ((0.001, 0.01), (0.0, 0.02), (0.002, 0.0), (0.0, 0.0)):
        poses = rng.standard_normal((3, 7))
        poses[:, 3:] /= np.linalg.norm(poses[:, 3:], axis=1, keepdims=True)
        noise = rng.standard_normal(40)
        a, b = poses.copy(), poses.copy()
        pose_noise(a, noise, 3, sp, sa)
        compiled_pose_noise()(b, noise, 3, sp, sa)
        assert a.tolist() == b.tolist()
        assert (a[:, 6] >= 0.0).all() or sa == 0.0
