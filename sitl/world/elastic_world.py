"""The elastic-cable world for the fast simulation: Tognon et al.'s plant (T (1)-(2),
sitl/model/elastic.py) with ArduCopter-like vehicles driven by RC overrides, advanced in lockstep.

It has the interface `sitl.world.lockstep.SimMocapSource` / `SimVehicleLinks` and
groundstation/sim/rigid.py use of `rigid_world.World`: ``t``, ``advance(t)``, ``set_rc(i, ch)``,
``truth()`` / ``truth_floats()``, ``state`` (``p``, ``n``, ``p_uav``), ``state_floats()``
and ``params.rigid.attachments``.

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
`elastic.step_flat` (the same numbers as `elastic.step`). World frame z up, SI units;
headings are ENU yaw (about +z from +x).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mocap.geometry import quat_from_axes_xz, quat_from_z_heading
from sitl.model import elastic
from sitl.model.arducopter import (
    ArduCopterParams,
    BatteryParams,
    delivered_thrust,
    stabilize_targets,
    thrust_direction,
)
from sitl.model.rigid import RigidParams
from sitl.world.rigid_world import BODIES, Impulse

__all__ = ["ElasticWorld", "ElasticWorldParams", "ElasticWorldState"]

ROBOT_MODELS = ("attitude_loop", "double_integrator")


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


class ElasticWorld:
    """The elastic plant and its vehicles, advanced only by `advance` (lockstep).

    t: simulated time, s. Each vehicle's RC override holds from `set_rc` until the next;
    before the first one a vehicle holds the force given to `hold` (or no thrust).
    """

    def __init__(
        self, params: ElasticWorldParams, initial: elastic.ElasticState, t0: float = 0.0
    ) -> None:
        self.params = params
        self.t = float(t0)
        self.t0 = float(t0)
        self._x = elastic.to_flat(initial)  # the plant's state, `elastic.to_flat` order
        self._c = elastic.plant_constants(params.elastic)
        self._u = np.zeros(14)  # the step's inputs, `elastic.inputs_flat` order
        self._step_flat = elastic.step_flat
        self._heading = [float(h) for h in params.headings]
        self._throttle = [0.0, 0.0]
        self._yaw_rate = [0.0, 0.0]
        self._rd = self._u[2:8].reshape(2, 3)  # the target directions r_di, in the inputs
        self._rd[:] = (0.0, 0.0, 1.0)
        self._tilt = [(0.0, 0.0), (0.0, 0.0)]  # roll, pitch targets (rad, ArduPilot NED)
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
    ) -> ElasticWorld:
        """The load at rest at (`position`, `rotation`), the robots where cables carrying
        `forces` ((2, 3) N on the load, T (7)) put them, moved by `robot_offsets` (2, 3) m;
        each vehicle holds the thrust that balances that cable force (until its first
        `set_rc`)."""
        f = np.asarray(forces, dtype=float).reshape(2, 3)
        state = elastic.hover_state(params.elastic, position, rotation, f)
        if robot_offsets is not None:
            state = replace(state, p_robots=state.p_robots + np.asarray(robot_offsets))
        world = cls(params, state, t0=t0)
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
        self._throttle[index] = 0.5 * (lo + hi)
        self._yaw_rate[index] = 0.0
        self._rd[index] = u / mag if mag > 0.0 else (0.0, 0.0, 1.0)
        self._x[30 + 3 * index : 33 + 3 * index] = self._rd[index]
        self._rc[index] = None

    def set_rc(self, index: int, channels: Sequence[int]) -> None:
        """Latest RC override of vehicle `index` (0 = uav1): channel values (µs), index 0 =
        channel 1, read as `arducopter.stabilize_targets` does (no PWM on a channel: trim,
        throttle minimum)."""
        ch = tuple(map(int, channels[:18]))
        if ch == self._rc[index]:
            return
        self._rc[index] = ch
        tg = stabilize_targets(ch, self.params.vehicles[index])
        self._throttle[index] = float(tg.throttle)
        self._yaw_rate[index] = -float(tg.yaw_rate)  # NED clockwise -> ENU heading rate
        self._tilt_to_direction(index, float(tg.roll), float(tg.pitch))

    def _tilt_to_direction(self, index: int, roll: float, pitch: float) -> None:
        self._tilt[index] = (roll, pitch)
        self._rd[index] = thrust_direction(roll, pitch, self._heading[index])
        if self.params.robot_model == "double_integrator":
            self._x[30 + 3 * index : 33 + 3 * index] = self._rd[index]

    def _thrusts(self) -> np.ndarray:
        ft = self.t - self.t0
        p = self.params
        return np.array(
            [delivered_thrust(self._throttle[i], ft, p.vehicles[i], p.battery) for i in (0, 1)]
        )

    # --- integration ------------------------------------------------------------------------
    def _step(self, h: float) -> None:
        u, ft, p = self._u, self.t - self.t0, self.params
        u[0] = delivered_thrust(self._throttle[0], ft, p.vehicles[0], p.battery)
        u[1] = delivered_thrust(self._throttle[1], ft, p.vehicles[1], p.battery)
        self._x = self._step_flat(self._x, u, h, self._c)
        self.t += h
        for i in (0, 1):
            if self._yaw_rate[i] != 0.0:
                self._heading[i] += self._yaw_rate[i] * h
                self._tilt_to_direction(i, *self._tilt[i])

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
        return (self._heading[0], self._heading[1])

    def forces(self) -> np.ndarray:
        """(2, 3) the forces T_i r_i (N) on the vehicles now."""
        return self.thrust_dirs * self._thrusts()[:, None]

    def cable_forces(self) -> np.ndarray:
        """(2, 3) f_i of T (1), N, world: the force of cable i on the load (compiled
        `elastic.cable_forces_flat`, the numbers of `elastic.cable_forces`)."""
        return elastic.compiled_cable_forces()(self._x, self._c).reshape(2, 3)

    def truth_floats(self) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
        """As `truth`, in plain floats (the mocap source's path). A vehicle's body z is along
        r_i, its body x in the vertical plane of its heading."""
        a = self._x.tolist()
        bar_q = quat_from_axes_xz((a[6], a[9], a[12]), (a[8], a[11], a[14]))
        h = self._heading
        return {
            "bar": ((a[0], a[1], a[2]), bar_q),
            BODIES[1]: ((a[18], a[19], a[20]), quat_from_z_heading(a[30:33], h[0])),
            BODIES[2]: ((a[21], a[22], a[23]), quat_from_z_heading(a[33:36], h[1])),
        }

    def truth(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """ "bar", "uav1", "uav2" -> (position (3,) m, quaternion (4,) x, y, z, w body to
        world). The bar's quaternion is R_L (body x = the load axis, roll included); a
        vehicle's body z is its thrust direction r_i and its yaw its heading."""
        return {k: (np.array(p), np.array(q)) for k, (p, q) in self.truth_floats().items()}
