"""The elastic (Tognon) world's kernels compose the model's functions
(`arducopter.stabilize_targets`, `thrust_direction`, `delivered_thrust`, `elastic.step`,
mocap.geometry's quaternions), compiled and uncompiled: compiled, the same numbers (the same
compiled code underneath); uncompiled, to 1e-12 relative (CPython's hypot in the STABILIZE
lean limit differs from the C library's in the last bit)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mocap.geometry import quat_from_axes_xz, quat_from_z_heading, rotation_zyx
from sitl.model import elastic
from sitl.model.arducopter import (
    BatteryParams,
    default_arducopter_params,
    delivered_thrust,
    stabilize_targets,
    thrust_direction,
)
from sitl.world.elastic_world import ElasticWorld, ElasticWorldParams

VEHICLE = default_arducopter_params(thrust_max=32.0, hover_throttle=0.45)
DRAIN = BatteryParams(0.05, 12.6, 10.5, 15.0)
E3 = np.array([0.0, 0.0, 1.0])


def _params(model: str) -> ElasticWorldParams:
    return ElasticWorldParams(
        elastic=elastic.table1_params(robot_model="attitude_loop"),
        vehicles=(VEHICLE, replace(VEHICLE, thrust_max=30.0)),
        battery=DRAIN,
        headings=(0.3, -0.2),
        step=0.01,
        robot_model=model,
    )


def _world(model: str, plain: bool) -> ElasticWorld:
    p = _params(model)
    rot = rotation_zyx(0.0, 0.3, 0.5)
    axis = rot[:, 0]
    forces = 0.5 * p.elastic.load_mass * p.elastic.gravity * E3 + 2.0 * np.outer([1.0, -1.0], axis)
    return ElasticWorld.at_rest(p, np.array([0.2, 0.1, 0.5]), rot, forces, t0=0.5, plain=plain)


class _NumpyWorld:
    """`ElasticWorld`'s arithmetic as numpy functions (what the kernels replaced)."""

    def __init__(self, world: ElasticWorld) -> None:
        self.p = world.params
        self.x = world.plant
        self.t = world.t
        self.t0 = world.t0
        self.heading = list(world.headings)
        self.throttle = [0.0, 0.0]
        self.yaw_rate = [0.0, 0.0]
        self.tilt = [(0.0, 0.0), (0.0, 0.0)]
        self.rd = np.zeros((2, 3))

    def set_rc(self, i: int, channels: tuple[int, ...]) -> None:
        tg = stabilize_targets(channels, self.p.vehicles[i])
        self.throttle[i], self.yaw_rate[i] = float(tg.throttle), -float(tg.yaw_rate)
        self._direction(i, (float(tg.roll), float(tg.pitch)))

    def _direction(self, i: int, tilt: tuple[float, float]) -> None:
        self.tilt[i] = tilt
        self.rd[i] = thrust_direction(*tilt, self.heading[i])
        if self.p.robot_model == "double_integrator":
            dirs = self.x.thrust_dirs.copy()
            dirs[i] = self.rd[i]
            self.x = replace(self.x, thrust_dirs=dirs)

    def advance(self, t_end: float) -> None:
        span = t_end - self.t
        n = max(1, math.ceil(span / self.p.step - 1e-9))
        for k in range(n):
            h = span / n if k < n - 1 else t_end - self.t
            ft = self.t - self.t0
            thrust = [
                delivered_thrust(self.throttle[i], ft, self.p.vehicles[i], self.p.battery)
                for i in (0, 1)
            ]
            u = elastic.ElasticInputs(thrust=np.array(thrust), direction=self.rd.copy())
            self.x = elastic.step(self.x, u, h, self.p.elastic)
            self.t += h
            for i in (0, 1):
                if self.yaw_rate[i] != 0.0:
                    self.heading[i] += self.yaw_rate[i] * h
                    self._direction(i, self.tilt[i])


NAMES = ("p_load", "v_load", "rot_load", "w_load", "p_robots", "v_robots")


def _channels(roll: int, pitch: int, throttle: int, yaw: int) -> tuple[int, ...]:
    return (roll, pitch, throttle, yaw, *([1500] * 14))


COMMANDS = (
    (_channels(1500, 1500, 1520, 1500), _channels(1500, 1500, 1510, 1500)),
    (_channels(1560, 1430, 1580, 1650), _channels(1450, 1540, 1530, 1380)),
    (_channels(1560, 1430, 1580, 1650), _channels(1450, 1540, 1530, 1380)),  # held
    ((1620, 1400, 1540), _channels(0, 65535, 1490, 1500)),  # no yaw field; released sticks
    (_channels(2100, 900, 1560, 1500), _channels(1500, 1500, 1500, 1500)),  # clamped
)


@pytest.mark.parametrize("model", ["attitude_loop", "double_integrator"])
@pytest.mark.parametrize("plain", [False, True])
def test_kernels_compose_the_model_functions(model: str, plain: bool) -> None:
    world = _world(model, plain)
    ref = _NumpyWorld(world)
    t = world.t
    for k, pair in enumerate(COMMANDS * 4):
        for i in (0, 1):
            world.set_rc(i, pair[i])
            ref.set_rc(i, pair[i])
        t += 0.0137 if k % 3 else 0.004  # steps of h < step and shortened last steps
        world.advance(t)
        ref.advance(t)
        x = world.plant
        for name in (*NAMES, "thrust_dirs"):
            if plain:
                np.testing.assert_allclose(getattr(x, name), getattr(ref.x, name), 1e-12, 1e-12)
            else:
                assert np.array_equal(getattr(x, name), getattr(ref.x, name)), (k, name)
        np.testing.assert_allclose(world.headings, ref.heading, rtol=1e-12)
    assert ref.heading[0] != 0.3 and ref.heading[1] != -0.2  # the yaw sticks turned them
    assert not np.array_equal(world.plant.thrust_dirs[0], thrust_direction(0.0, 0.0, 0.3))
    if model == "double_integrator":  # r_i = r_d (renormalised by the step: its last bit)
        assert np.allclose(world.thrust_dirs, ref.rd, rtol=0.0, atol=1e-15)


@pytest.mark.parametrize("plain", [False, True])
def test_truth_is_the_geometry_of_the_plant_state(plain: bool) -> None:
    world = _world("attitude_loop", plain)
    world.set_rc(0, _channels(1560, 1430, 1580, 1650))
    world.set_rc(1, _channels(1450, 1540, 1530, 1380))
    world.advance(world.t + 0.37)
    a = elastic.to_flat(world.plant).tolist()
    h = world.headings
    expected = {
        "bar": (tuple(a[0:3]), quat_from_axes_xz((a[6], a[9], a[12]), (a[8], a[11], a[14]))),
        "uav1": (tuple(a[18:21]), quat_from_z_heading(a[30:33], h[0])),
        "uav2": (tuple(a[21:24]), quat_from_z_heading(a[33:36], h[1])),
    }
    got = world.truth_floats()
    rows = world.truth_array()
    for j, key in enumerate(("bar", "uav1", "uav2")):  # the same IEEE operations, sqrt only
        want = [*expected[key][0], *expected[key][1]]
        np.testing.assert_allclose([*got[key][0], *got[key][1]], want, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(rows[j], want, rtol=1e-14, atol=1e-15)
        assert np.array_equal(world.truth()[key][1], rows[j][3:])
