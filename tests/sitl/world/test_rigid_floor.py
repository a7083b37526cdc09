"""The rigid world's floor (sitl/world/rigid_world.py): the bar and the vehicles come down on
it and rest there, the cables slack; the vehicles lift the bar again once their cables are
taut and pull more than its weight, and P&D's model flies on from there."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl.model.arducopter import (
    BatteryParams,
    default_arducopter_params,
    delivered_thrust,
    stabilize_targets,
)
from sitl.world.rigid_world import Impulse, World, WorldParams
from tests.support import paper_rigid_params

G = 9.81
RIGID = paper_rigid_params()
M, M_BAR, L = RIGID.vehicle_masses[0], RIGID.bar_mass, RIGID.cable_lengths[0]
VEHICLE = default_arducopter_params(thrust_max=32.0, hover_throttle=0.5)
PARAMS = WorldParams(
    rigid=RIGID,
    vehicles=(VEHICLE, VEHICLE),
    battery=BatteryParams(0.0, 12.6, 10.5, 15.0),
    attitude_gain=8.0,
    headings=(0.0, 0.0),
    step=0.005,
    floor=0.0,
    bar_length=2.0,
    vehicle_rest_height=0.1,
)
P_STAR = np.array([0.0, 0.0, 0.4])
N_STAR = np.array([0.0, 1.0, 0.0])


def _sticks(throttle: int) -> tuple[int, ...]:
    return (1500, 1500, throttle, 1500) + (65535,) * 14


def _thrust(pwm: int) -> float:
    """N of level sticks at throttle `pwm` (STABILIZE's throttle, the thrust curve)."""
    return delivered_thrust(
        stabilize_targets(_sticks(pwm), VEHICLE).throttle, 0.0, VEHICLE, PARAMS.battery
    )


def _fly(world: World, pwm: int, until: float, dt: float = 0.01) -> list[tuple[float, ...]]:
    """Both vehicles at throttle `pwm` to `until` s in mocap-frame steps; (t, bar's lower
    end z, vehicle z's, grounded) after each."""
    out = []
    for i in (0, 1):
        world.set_rc(i, _sticks(pwm))
    while world.t < until - 1e-9:
        world.advance(min(until, world.t + dt))
        s = world.state
        low = s.p[2] - 0.5 * PARAMS.bar_length * abs(s.n[2])
        out.append((world.t, low, s.p_uav[0, 2], s.p_uav[1, 2], world.grounded))
    return out


def _rested() -> World:
    """The paper's world airborne at rest, motors cut: it falls on the floor and rests."""
    world = World.airborne(PARAMS, P_STAR, N_STAR)
    _fly(world, 1100, 2.0)
    return world


def test_a_falling_world_comes_to_rest_on_the_floor() -> None:
    """Motors cut at 0.4 m: all fall at g (slack tensions), the bar touches down at
    sqrt(2 0.4 / g) = 0.286 s (the first frame after it), lies still and level at z = 0 where
    it came down; the vehicles land at their rest height; nothing ever below the floor."""
    world = World.airborne(PARAMS, P_STAR, N_STAR)
    trace = _fly(world, 1100, 2.0)
    assert min(r[1] for r in trace) >= -1e-3  # the bar's lower end, after every frame
    assert min(min(r[2], r[3]) for r in trace if r[4]) >= 0.1 - 1e-12
    assert world.first_touchdown == pytest.approx(math.sqrt(2 * 0.4 / G), abs=0.011)
    assert world.touchdowns == 1 and world.grounded
    s = world.state
    np.testing.assert_allclose(s.p, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(s.n, N_STAR, atol=1e-12)
    np.testing.assert_allclose(s.v, 0.0, atol=0)
    np.testing.assert_allclose(s.omega, 0.0, atol=0)
    np.testing.assert_allclose(s.p_uav[:, 2], 0.1, atol=1e-12)
    np.testing.assert_allclose(s.v_uav, 0.0, atol=1e-12)
    # they came straight down: above their attachments
    np.testing.assert_allclose(s.p_uav[:, :2], [[0.0, 1.0], [0.0, -1.0]], atol=1e-12)


def test_the_vehicles_lift_the_bar_once_their_pull_exceeds_its_weight() -> None:
    """On the floor, a thrust above a vehicle's weight but below m_i g + m g / 2 climbs it
    to its taut cable (l = 1.4 m above its attachment), where the cable holds it and the bar
    stays down; above that (P&D (6) with vertical cables: the three bodies accelerate
    together at a = (2 T - (2 m_i + m) g) / (2 m_i + m)) the bar lifts off at once."""
    world = _rested()
    lift = M * G + 0.5 * M_BAR * G
    pwms = range(1100, 1900)
    below = next(p for p in pwms if M * G + 0.5 < _thrust(p) < lift - 0.5)
    above = next(p for p in pwms if _thrust(p) > lift + 1.0)
    trace = _fly(world, below, 8.0)
    assert all(r[4] for r in trace) and world.touchdowns == 1
    s = world.state
    np.testing.assert_allclose(s.p_uav[:, 2], L, atol=1e-9)  # held by its taut cable
    np.testing.assert_allclose(s.v_uav, 0.0, atol=1e-9)
    t0 = world.t
    trace = _fly(world, above, t0 + 1.0)
    assert not trace[0][4] and not world.grounded  # lifted off at the first frame
    thrust = _thrust(above)
    a = (2.0 * thrust - (2.0 * M + M_BAR) * G) / (2.0 * M + M_BAR)
    z = world.state.p[2]
    # from rest, z = a t^2 / 2 from the end of the first step on the floor (the step whose
    # pull lifts it); rel 1e-4: RK4 on a constant acceleration is exact up to rounding
    assert z == pytest.approx(0.5 * a * (1.0 - PARAMS.step) ** 2, rel=1e-4), (z, a)
    np.testing.assert_allclose(world.state.p_uav[:, 2] - z, L, atol=1e-9)  # taut, vertical


def test_an_impulse_on_the_resting_bar_is_the_floors() -> None:
    imps = (
        Impulse(t=2.5, body="bar", impulse=(0.0, 0.5, 0.0)),
        Impulse(t=2.6, body="uav1", impulse=(0.3, 0.0, 0.0)),
    )
    world = World.airborne(replace(PARAMS, impulses=imps), P_STAR, N_STAR)
    _fly(world, 1100, 2.55)
    assert world.grounded and np.all(world.state.v == 0.0)
    _fly(world, 1100, 2.6)
    v = world.state.v_uav[0]
    assert v[0] == 0.0  # resting: friction holds it again at once (thrust below weight)


def test_without_a_floor_the_world_is_p_and_ds_plant_alone() -> None:
    world = World.airborne(replace(PARAMS, floor=None), P_STAR, N_STAR)
    _fly(world, 1100, 0.5)
    assert world.state.p[2] < -0.5 and not world.grounded and world.touchdowns == 0
