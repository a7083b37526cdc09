"""The elastic-cable world for the fast simulation: Tognon et al.'s plant (T (1)-(2),
sitl/model/elastic.py) with ArduCopter-like vehicles driven by RC overrides, advanced in lockstep.

It has the interface `sitl.world.lockstep.SimMocapSource` / `SimVehicleLinks` and
groundstation/sim/rigid.py use of `rigid_world.World`: ``t``, ``advance(t)``, ``set_rc(i, ch)``,
``truth()`` / ``truth_floats()`` / ``truth_array()`` (the mocap source's fast path), ``state``
(``p``, ``n``, ``p_uav``), ``state_floats()`` and ``params.rigid.attachments``.

Per vehicle, the RC override goes through sitl/model/arducopter.py exactly as in `World`:
`stabilize_targets` -> lean angles, motor throttle (with angle boost), NED yaw rate;
`thrust_direction` (with the held heading) -> the target direction r_d; `delivered_thrust`
(thrust curve, battery) -> the thrust T_i. Two robot models (`robot_model`):

- ``"attitude_loop"``: the thrust direction r_i turns toward r_d by P&D (36) inside the
  plant (ElasticParams.robot_model = "attitude_loop", gain `attitude_gain`);
- ``"double_integrator"``: r_i = r_d at once (no attitude lag), so the vehicle's force is
  the RC command's steady-state force T_i r_d the moment it arrives. The vehicle still feels
  the cable (-f_i); with the admittance law's feed-forward of the measured f_i the vehicle
  then moves as the paper's double integrator p_R'' = u_R plus a tracking term
  (docs/tognon.md).

Inputs are held over each RK4 step (thrust at the step's start time: the battery drains by
~3e-6 per step). The plant's state is kept as its 36 flat floats and stepped by the compiled
`elastic_kernels.step_flat` then numpy's `elastic.project_rotation` (together `elastic.step_flat`,
the numbers of `elastic.step`). The RC handling, the thrust model, the headings and the
mocap truth run as small compiled kernels on plain floats (`world_kernels`). World frame
z up, SI units; headings are ENU yaw (about +z from +x).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from mocap.geometry import quat_from_axes_xz, quat_from_z_heading, shepperd
from sitl.kernels import compiled, uncompiled_if
from sitl.model import elastic, elastic_kernels
from sitl.model.arducopter import (
    ArduCopterParams,
    BatteryParams,
    compiled_stabilize,
    compiled_thrust,
    delivered_thrust,
    stabilize_constants,
    stabilize_floats,
    thrust_constants,
    thrust_direction_floats,
    thrust_floats,
)
from sitl.model.elastic_kernels import step_flat
from sitl.model.rigid import RigidParams
from sitl.world.rigid_kernels import write_poses
from sitl.world.rigid_world import BODIES, Impulse, TruthPoses

__all__ = ["ElasticWorld", "ElasticWorldParams", "ElasticWorldState", "world_kernels"]

ROBOT_MODELS = ("attitude_loop", "double_integrator")

# The world's own floats (`ElasticWorld._s`): headings (rad, ENU), motor throttles, heading
# rates (rad/s, ENU), the (roll, pitch) targets (rad, ArduPilot NED) of each vehicle, and 1.0
# for double-integrator robots (r_i = r_d at once) else 0.0.
_HEAD, _THR, _YAW, _TILT, _DI, _S_SIZE = 0, 2, 4, 6, 10, 11
# The kernels' constants (`ElasticWorld._c`): `elastic.plant_constants` (32), t0, then per
# vehicle `arducopter.thrust_constants` (5 each).
_T0 = 32
_THRUST = 33


@dataclass(frozen=True)
class ElasticWorldParams:
    """Everything the elastic world treats as truth.

    elastic: the plant (its robot_model must be "attitude_loop": the vehicles are thrust
    vectors).  robot_model: "attitude_loop" or "double_integrator" (see the module
    docstring).  vehicles: (uav1, uav2) ArduCopter parameters.  battery: the drain model.
    headings: each vehicle's initial held yaw, rad (ENU).  step: largest RK4 step, s.
    impulses: disturbances (N s, world), applied in time order.
    """

    elastic: elastic.ElasticParams
    vehicles: tuple[ArduCopterParams, ArduCopterParams]
    battery: BatteryParams
    headings: tuple[float, float] = (0.0, 0.0)
    step: float = 0.01
    robot_model: str = "attitude_loop"
    impulses: tuple[Impulse, ...] = ()

    def __post_init__(self) -> None:
        if self.robot_model not in ROBOT_MODELS:
            raise ValueError(f"robot_model {self.robot_model!r} is not one of {ROBOT_MODELS}")
        if self.elastic.robot_model != "attitude_loop":
            raise ValueError("ElasticWorldParams.elastic: the vehicles need attitude_loop robots")
        for b in self.impulses:
            if b.body not in BODIES:
                raise ValueError(f"impulse body {b.body!r} is not one of {BODIES}")

    @property
    def rigid(self) -> RigidParams:
        """The same system in the rigid world's terms (what groundstation/sim/rigid.py's summary
        reads): bar mass and inertia J_L about the load's y axis, vehicle masses, cable rest
        lengths, attachments d_i along the load axis."""
        e = self.elastic
        return RigidParams(
            gravity=e.gravity,
            bar_mass=e.load_mass,
            bar_inertia=e.load_inertia[1],
            vehicle_masses=e.robot_masses,
            cable_lengths=e.rest_lengths,
            attachments=self.bar_attachments,
        )

    @property
    def bar_attachments(self) -> tuple[float, float]:
        """d_i, m: the attachment points' signed distances along the load axis R_L e1
        (their ^L b_i x components; the summary's cable angles)."""
        a = self.elastic.attachments
        return (float(a[0][0]), float(a[1][0]))


@dataclass(frozen=True)
class ElasticWorldState:
    """The world's state in the rigid world's terms plus the plant's own.

    p: (3,) load position p_L, m.  n: (3,) load axis R_L e1.  p_uav: (2, 3) robot
    positions p_Ri.  plant: the full `sitl.model.elastic.ElasticState`.
    """

    p: np.ndarray
    n: np.ndarray
    p_uav: np.ndarray
    plant: elastic.ElasticState


class ElasticWorld(TruthPoses):
    """The elastic plant and its vehicles, advanced only by `advance` (lockstep).

    t: simulated time, s. Each vehicle's RC override holds from `set_rc` until the next;
    before the first one a vehicle holds the force given to `hold` (or no thrust).
    plain: run the kernels' plain Python (`world_kernels`; the same numbers, for tests).
    """

    def __init__(
        self,
        params: ElasticWorldParams,
        initial: elastic.ElasticState,
        t0: float = 0.0,
        plain: bool = False,
    ) -> None:
        self.params = params
        self.t = float(t0)
        self.t0 = float(t0)
        self._x = elastic.to_flat(initial)  # the plant's state, `elastic.to_flat` order
        consts = [*elastic.plant_constants(params.elastic), self.t0]
        for vp in params.vehicles:
            consts += thrust_constants(vp, params.battery)
        self._c = np.array(consts, dtype=float)
        self._u = np.zeros(elastic.N_INPUTS)  # the step's inputs, `elastic.inputs_flat` order
        self._rd = self._u[2:8].reshape(2, 3)  # the target directions r_di, in the inputs
        self._rd[:] = (0.0, 0.0, 1.0)
        self._s = np.zeros(_S_SIZE)
        self._s[_HEAD : _HEAD + 2] = params.headings
        self._s[_DI] = 1.0 if params.robot_model == "double_integrator" else 0.0
        self._vc = np.array([stabilize_constants(vp) for vp in params.vehicles])
        self._channels = tuple(
            tuple(ch.channel - 1 for ch in (vp.roll, vp.pitch, vp.throttle, vp.yaw))
            for vp in params.vehicles
        )
        self._kernels = world_kernels(plain)
        self._rk4_step, self._set_rc, self._truth = self._kernels
        self._project = elastic.project_rotation
        self._rc: list[tuple[int, ...] | None] = [None, None]
        self._impulses = sorted((i for i in params.impulses if i.t >= self.t), key=lambda i: i.t)

    @classmethod
    def at_rest(
        cls,
        params: ElasticWorldParams,
        position: np.ndarray,
        rotation: np.ndarray,
        forces: np.ndarray,
        robot_offsets: np.ndarray | None = None,
        t0: float = 0.0,
        plain: bool = False,
    ) -> ElasticWorld:
        """The load at rest at (`position`, `rotation`), the robots where cables carrying
        `forces` ((2, 3) N on the load, T (7)) put them, moved by `robot_offsets` (2, 3) m;
        each vehicle holds the thrust that balances that cable force (until its first
        `set_rc`). plain: as in `ElasticWorld`."""
        f = np.asarray(forces, dtype=float).reshape(2, 3)
        state = elastic.hover_state(params.elastic, position, rotation, f)
        if robot_offsets is not None:
            state = replace(state, p_robots=state.p_robots + np.asarray(robot_offsets))
        world = cls(params, state, t0=t0, plain=plain)
        need = f + np.asarray(params.elastic.robot_masses)[:, None] * params.elastic.gravity * (
            np.array([0.0, 0.0, 1.0])
        )
        for i in (0, 1):
            world.hold(i, need[i])
        return world

    # --- inputs -----------------------------------------------------------------------------
    def hold(self, index: int, force: np.ndarray) -> None:
        """Make vehicle `index` thrust `force` (3,) N, world, until its next `set_rc`: the
        throttle whose delivered thrust is |force| (bisection), r_d and r_i along it."""
        u = np.asarray(force, dtype=float).reshape(3)
        mag = float(np.linalg.norm(u))
        vp, bat = self.params.vehicles[index], self.params.battery
        ft = self.t - self.t0
        if delivered_thrust(1.0, ft, vp, bat) < mag:
            raise ValueError(f"vehicle {index + 1} cannot deliver {mag:.3f} N")
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if delivered_thrust(mid, ft, vp, bat) < mag else (lo, mid)
        self._s[_THR + index] = 0.5 * (lo + hi)
        self._s[_YAW + index] = 0.0
        self._rd[index] = u / mag if mag > 0.0 else (0.0, 0.0, 1.0)
        self._x[30 + 3 * index : 33 + 3 * index] = self._rd[index]
        self._rc[index] = None

    def set_rc(self, index: int, channels: Sequence[int]) -> None:
        """Latest RC override of vehicle `index` (0 = uav1): channel values (µs), index 0 =
        channel 1, read as `arducopter.stabilize_targets` does (no PWM on a channel: trim,
        throttle minimum); `arducopter.stabilize_floats` on the four channels' raw fields,
        then r_d (and with double-integrator robots r_i) of the new tilt and the heading."""
        ch = tuple(map(int, channels[:18]))
        if ch == self._rc[index]:
            return
        self._rc[index] = ch
        r, p, t, y = self._channels[index]
        n = len(ch)
        self._set_rc(
            self._s,
            self._u,
            self._x,
            self._vc,
            index,
            ch[r] if r < n else 0,
            ch[p] if p < n else 0,
            ch[t] if t < n else 0,
            ch[y] if y < n else 0,
        )

    def _thrusts(self) -> np.ndarray:
        ft = self.t - self.t0
        p, s = self.params, self._s
        return np.array(
            [delivered_thrust(float(s[_THR + i]), ft, p.vehicles[i], p.battery) for i in (0, 1)]
        )

    # --- integration ------------------------------------------------------------------------
    def _step(self, h: float) -> None:
        x = self._rk4_step(self._x, self._u, self._s, self._c, self.t, h)
        self._project(x)
        self._x = x
        self.t += h

    def _integrate_to(self, t_end: float) -> None:
        span = t_end - self.t
        if span <= 1e-12:
            self.t = max(self.t, t_end)
            return
        n = max(1, math.ceil(span / self.params.step - 1e-9))
        h = span / n
        for k in range(n):
            self._step(h if k < n - 1 else t_end - self.t)

    def advance(self, t_end: float) -> None:
        """Integrate to t_end (s) in equal RK4 steps <= params.step; impulses at their time
        as velocity jumps (bar: Δv_L = J/m_L at the centre of mass; uav i: Δv_Ri = J/m_Ri)."""
        while self._impulses and self._impulses[0].t <= t_end:
            imp = self._impulses.pop(0)
            self._integrate_to(imp.t)
            self._apply_impulse(imp)
        self._integrate_to(t_end)

    def _apply_impulse(self, imp: Impulse) -> None:
        e = self.params.elastic
        j = np.asarray(imp.impulse, dtype=float)
        if imp.body == "bar":
            self._x[3:6] = self._x[3:6] + j / e.load_mass
        else:
            i = BODIES.index(imp.body) - 1
            self._x[24 + 3 * i : 27 + 3 * i] += j / e.robot_masses[i]

    # --- outputs ----------------------------------------------------------------------------
    @property
    def plant(self) -> elastic.ElasticState:
        """The plant's state (T (1)-(2)), a copy."""
        return elastic.from_flat(self._x)

    @property
    def state(self) -> ElasticWorldState:
        """The state in the rigid world's terms (p, n, p_uav) plus the plant state."""
        x = self.plant
        return ElasticWorldState(x.p_load.copy(), x.rot_load[:, 0].copy(), x.p_robots.copy(), x)

    def state_floats(self) -> tuple[float, ...]:
        """24 plain floats in `sitl.model.rigid.to_flat` order, as `World.state_floats`: p_L, v_L,
        the load axis n = R_L e1, its angular velocity R_L ω_L (world), p_R, v_R."""
        x = self._x
        w = x[6:15].reshape(3, 3) @ x[15:18]
        a = x.tolist()
        return (*a[0:6], a[6], a[9], a[12], *w.tolist(), *a[18:30])

    @property
    def thrust_dirs(self) -> np.ndarray:
        """(2, 3) the thrust directions r_i, unit, world frame."""
        return self._x[30:36].reshape(2, 3).copy()

    @property
    def headings(self) -> tuple[float, float]:
        """Each vehicle's current heading, rad (ENU yaw)."""
        return (float(self._s[_HEAD]), float(self._s[_HEAD + 1]))

    def forces(self) -> np.ndarray:
        """(2, 3) the forces T_i r_i (N) on the vehicles now."""
        return self.thrust_dirs * self._thrusts()[:, None]

    def cable_forces(self) -> np.ndarray:
        """(2, 3) f_i of T (1), N, world: the force of cable i on the load (compiled
        `elastic_kernels.cable_forces_flat`, as `elastic.cable_forces`)."""
        return elastic_kernels.compiled_cable_forces()(self._x, self._c).reshape(2, 3)

    def truth_array(self) -> np.ndarray:
        """A new (3, 7) array of the true poses (`TruthPoses`; the mocap source's fast
        path). The bar's quaternion is R_L (body x = the load axis, roll included)."""
        out = np.empty((3, 7))
        self._truth(self._x, self._s, out)
        return out


# --- the world's kernels ---------------------------------------------------------------------
# Plain Python on the world's arrays (x the plant's 36 floats, u its 20 inputs, s `_s`, c `_c`,
# vc the vehicles' `arducopter.stabilize_constants`), compiled in `_compiled_kernels`.


def _direction(s: np.ndarray, u: np.ndarray, x: np.ndarray, i: int) -> None:
    """r_d of vehicle i (`arducopter.thrust_direction_floats` of its tilt targets and
    heading) into u; with double-integrator robots also r_i = r_d in x."""
    k = 2 + 3 * i
    u[k], u[k + 1], u[k + 2] = thrust_direction_floats(
        s[_TILT + 2 * i], s[_TILT + 2 * i + 1], s[_HEAD + i]
    )
    if s[_DI] != 0.0:
        x[30 + 3 * i] = u[k]
        x[31 + 3 * i] = u[k + 1]
        x[32 + 3 * i] = u[k + 2]


def _set_rc(
    s: np.ndarray,
    u: np.ndarray,
    x: np.ndarray,
    vc: np.ndarray,
    i: int,
    r: int,
    p: int,
    t: int,
    y: int,
) -> None:
    """`ElasticWorld.set_rc`'s arithmetic: STABILIZE's targets of the raw roll, pitch,
    throttle and yaw fields (`arducopter.stabilize_floats`, vehicle i's constants vc[i]) into
    s, then r_d (`_direction`)."""
    roll, pitch, throttle, yaw_rate = stabilize_floats(r, p, t, y, vc[i])
    s[_THR + i] = throttle
    s[_YAW + i] = -yaw_rate  # NED clockwise -> ENU heading rate
    s[_TILT + 2 * i] = roll
    s[_TILT + 2 * i + 1] = pitch
    _direction(s, u, x, i)


def _rk4_step(
    x: np.ndarray, u: np.ndarray, s: np.ndarray, c: np.ndarray, t: float, h: float
) -> np.ndarray:
    """One step from t of length h before the projection of R_L: the thrusts T_i at t
    (`arducopter.thrust_floats`, held over the step) into u, the plant's RK4
    (`elastic_kernels.step_flat`), then each heading at its RC rate (r_d follows). Returns the
    new (36,) state (R_L still to project: `elastic.project_rotation`)."""
    ft = t - c[_T0]
    for i in range(2):
        k = _THRUST + 5 * i
        u[i] = thrust_floats(s[_THR + i], ft, c[k], c[k + 1], c[k + 2], c[k + 3], c[k + 4])
    out = step_flat(x, u, u, u, h, c)
    for i in range(2):
        if s[_YAW + i] != 0.0:
            s[_HEAD + i] += s[_YAW + i] * h
            _direction(s, u, out, i)
    return out


def _truth_poses(x: np.ndarray, s: np.ndarray, out: np.ndarray) -> None:
    """`ElasticWorld.truth_array` into out (3, 7): the bar's pose of R_L (body x = R_L e1,
    body z = R_L e3), each vehicle's of its thrust direction r_i and heading."""
    q = quat_from_axes_xz((x[6], x[9], x[12]), (x[8], x[11], x[14]))
    q1 = quat_from_z_heading((x[30], x[31], x[32]), s[_HEAD])
    q2 = quat_from_z_heading((x[33], x[34], x[35]), s[_HEAD + 1])
    write_poses(out, x, 0, 18, 21, q, q1, q2)


Kernels = tuple[Callable[..., np.ndarray], Callable[..., None], Callable[..., None]]


def world_kernels(plain: bool = False) -> Kernels:
    """The world's kernels: rk4_step (x, u, s, c, t, h) -> the new x before the projection,
    set_rc (s, u, x, vc, i, raw roll, pitch, throttle, yaw) and truth (x, s, out (3, 7)):
    compiled (built on first use), or their uncompiled selves (`sitl.kernels.uncompiled`)."""
    return uncompiled_if(_compiled_kernels(), plain)


@functools.cache
def _compiled_kernels() -> Kernels:
    direction = compiled(_direction, thrust_direction_floats=compiled(thrust_direction_floats))
    step = compiled(
        _rk4_step,
        thrust_floats=compiled_thrust(),
        step_flat=elastic_kernels.compiled_step(),
        _direction=direction,
    )
    set_rc = compiled(_set_rc, stabilize_floats=compiled_stabilize(), _direction=direction)
    axes = compiled(quat_from_axes_xz, shepperd=compiled(shepperd))
    truth = compiled(
        _truth_poses,
        quat_from_axes_xz=axes,
        quat_from_z_heading=compiled(quat_from_z_heading, quat_from_axes_xz=axes),
        write_poses=compiled(write_poses),
    )
    return step, set_rc, truth
