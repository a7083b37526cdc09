"""The simulated world, advanced in lockstep: the rigid-cable plant (P&D (1)-(7)), each
vehicle's attitude inner loop (35)-(36), its ArduCopter-like STABILIZE handling of the RC
override (sitl/model/arducopter.py), the thrust curve with battery drain, and impulse disturbances.

Forces on the plant are u_i = T_i r_i: thrust T_i (N, from the throttle, the thrust curve and
the battery) along the thrust direction r_i (unit vector, world frame z up), which turns
toward the target direction r_d (from the roll/pitch targets and the held heading) as
r' = k_θ S(S(r) r_d) r = k_θ (r_d − (r_dᵀ r) r), (36). The state is integrated with
fixed-step RK4 on the flat state and projected onto (1) after every step (sitl/model/rigid.py
`step_flat`). Battery flight time is the time since the world was created (t − t0).

With a floor (`WorldParams.floor`, a height z) the bar and the vehicles rest on it. P&D's
model holds while both cables are taut and the bar hangs free; on the floor the cables go
slack, so the world switches models there (`World.grounded`):

- the bar's lower end reaching the floor lays it down: it lies still on the floor, level,
  its centre at the floor's height (an inelastic touchdown: its velocity is lost), and the
  vehicles fly on as point masses, each tied to its attachment point by a cable of length
  l_i that holds it (the outward part of its velocity and of its net force removed) but
  never pushes; a vehicle whose thrust does not carry its weight rests on the floor at
  `vehicle_rest_height`, held there by friction;
- the bar lifts off when both cables are taut, their pull on it, upwards, exceeds its weight
  and P&D's model, from the state projected onto (1) (the cables' impulse), accelerates it
  upwards: from there that model goes on.

The bar lifts off level (one end first is not modelled) and an impulse on the resting bar
is taken by the floor; while airborne the vehicles are above the bar, and a vehicle below
its own attachment (a cable angle past 90 deg, beyond every supervisor limit) does not meet
the floor.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mocap.geometry import quat_from_axes_xz, quat_from_z_heading, quat_of_axis, shepperd
from sitl.kernels import compiled, uncompiled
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
from sitl.model.rigid import (
    RigidParams,
    RigidState,
    compiled_project,
    compiled_step,
    compiled_tensions,
    derivative_flat,
    equilibrium,
    from_flat,
    plant_constants,
    step_flat,
    to_flat,
)

__all__ = [
    "Impulse",
    "Kernels",
    "TruthPoses",
    "World",
    "WorldParams",
    "world_kernels",
    "write_poses",
]

BODIES = ("bar", "uav1", "uav2")


@dataclass(frozen=True)
class Impulse:
    """An impulse disturbance: at time t (s), on body "bar" (at its centre of mass), "uav1" or
    "uav2", of impulse (N s, world frame)."""

    t: float
    body: str
    impulse: tuple[float, float, float]


@dataclass(frozen=True)
class WorldParams:
    """Everything the simulator treats as truth.

    rigid: the plant (the true bar mass).  vehicles: (uav1, uav2) ArduCopter parameters.
    battery: the drain model.  attitude_gain: k_θ of (36), 1/s.  headings: each vehicle's
    initial held yaw, rad (ENU, about world z from world x); it changes only at the RC yaw
    rate.  step: largest RK4 step, s.  impulses: disturbances, applied in time order.
    floor, bar_length, vehicle_rest_height: the floor (module docstring).
    """

    rigid: RigidParams
    vehicles: tuple[ArduCopterParams, ArduCopterParams]
    battery: BatteryParams
    attitude_gain: float
    headings: tuple[float, float]
    step: float
    impulses: tuple[Impulse, ...] = ()
    floor: float | None = None  # m, the floor's height (None: none, P&D's plant alone)
    bar_length: float = 0.0  # m, between the bar's ends (where it meets the floor)
    vehicle_rest_height: float = 0.1  # m, a vehicle's centre when it stands on the floor


# The world's state, one float array (kernels read and write it in place): the plant's 24
# floats (`sitl.model.rigid.to_flat` order) and the thrust directions r_1, r_2, then per vehicle
# its heading (rad, ENU), motor throttle, heading rate (rad/s, ENU), roll/pitch targets (rad,
# ArduPilot NED) and target direction r_d.
_HEAD, _THR, _YAW, _TILT, _RD, _SIZE = 30, 32, 34, 36, 40, 46
# The advance kernel's constants: `plant_constants` (9), k_θ, the largest step, t0, then per
# vehicle `arducopter.thrust_constants` (5 each).
_GAIN, _STEP, _T0, _THRUST = 9, 10, 11, 12
_FLOOR_TOLERANCE = 1e-3  # m the bar may sink into the floor airborne (lifting off, it brushes it)


class TruthPoses:
    """The true poses of a world (what the mocap emulators serve) from its `truth_array`:
    (3, 7) rows bar, uav1, uav2, position (m) then quaternion (x, y, z, w, body to world);
    a vehicle's body z is its thrust direction r_i and its yaw its heading."""

    def truth_array(self) -> np.ndarray:
        raise NotImplementedError

    def truth_floats(self) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
        """As `truth`, in plain floats."""
        a = self.truth_array().tolist()
        return {k: (tuple(row[:3]), tuple(row[3:])) for k, row in zip(BODIES, a, strict=True)}

    def truth(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """ "bar", "uav1", "uav2" -> (position (3,) m, quaternion (4,) x, y, z, w body to
        world)."""
        a = self.truth_array()
        return {k: (a[i, :3], a[i, 3:]) for i, k in enumerate(BODIES)}


class World(TruthPoses):
    """The plant, the vehicles and the disturbances, advanced only by `advance` (lockstep).

    t: simulated time, s.  The RC override of each vehicle is held from `set_rc` until the
    next. Before any `set_rc` the vehicles see no input (angles at trim, zero throttle); an
    `airborne` world instead holds the equilibrium throttle and thrust direction until then.
    plain: run the kernels' plain Python (`world_kernels`; the same numbers, for tests).
    """

    def __init__(
        self,
        params: WorldParams,
        initial: RigidState,
        t0: float = 0.0,
        thrust_dirs: np.ndarray | None = None,
        plain: bool = False,
    ) -> None:
        self.params = params
        self.t = float(t0)
        self.t0 = float(t0)
        self._c = plant_constants(params.rigid)
        dirs = np.array([[0.0, 0.0, 1.0]] * 2) if thrust_dirs is None else thrust_dirs
        dirs = np.asarray(dirs, dtype=float).reshape(2, 3)
        dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        s = np.zeros(_SIZE)
        s[:24] = compiled_project()(np.array(to_flat(initial)), self._c)
        s[24:30] = dirs.ravel()
        s[_HEAD : _HEAD + 2] = params.headings
        s[_RD : _RD + 6] = (0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
        self._s = s
        self._view = s[:24]
        self._view.flags.writeable = False
        consts = [*self._c, float(params.attitude_gain), float(params.step), self.t0]
        for vp in params.vehicles:
            consts += thrust_constants(vp, params.battery)
        self._k = np.array(consts, dtype=float)
        self._vc = np.array([stabilize_constants(vp) for vp in params.vehicles])
        self._channels = tuple(
            tuple(ch.channel - 1 for ch in (vp.roll, vp.pitch, vp.throttle, vp.yaw))
            for vp in params.vehicles
        )
        self._top = max(max(c) for c in self._channels)  # the highest channel index read
        self._advance, self._set_rc, self._set_rc_pair, self._truth = world_kernels(plain)
        self._impulses = sorted((i for i in params.impulses if i.t >= self.t), key=lambda i: i.t)
        for b in self._impulses:
            if b.body not in BODIES:
                raise ValueError(f"impulse body {b.body!r} is not one of {BODIES}")
        self._next_impulse = self._impulses[0].t if self._impulses else math.inf
        self.grounded = False  # the bar rests on the floor (the module docstring)
        self.touchdowns = 0  # how often the bar came down on the floor
        self.first_touchdown: float | None = None  # s, when it first did
        for i in (0, 1):
            self.set_rc(i, ())
        if params.floor is not None and self._bar_low() < params.floor:
            self._lay_down()

    @classmethod
    def airborne(
        cls,
        params: WorldParams,
        p_star: np.ndarray,
        n_star: np.ndarray,
        t0: float = 0.0,
        plain: bool = False,
    ) -> World:
        """A world at the equilibrium (8)-(9) (moved by Remark 1) of the TRUE bar mass, each
        r_i along its equilibrium force and each throttle set so the delivered thrust matches
        (until the first `set_rc`)."""
        state, forces = equilibrium(params.rigid, p_star, n_star)
        mags = np.linalg.norm(forces, axis=1)
        world = cls(params, state, t0=t0, thrust_dirs=forces / mags[:, None], plain=plain)
        s = world._s
        for i in (0, 1):
            s[_THR + i] = _throttle_for(float(mags[i]), 0.0, params, i)
            s[_RD + 3 * i : _RD + 3 * i + 3] = [float(a) for a in forces[i] / mags[i]]
            s[_TILT + 2 * i : _TILT + 2 * i + 2] = math.nan  # the first set_rc recomputes r_d
        return world

    # --- inputs -----------------------------------------------------------------------------
    def set_rc(self, index: int, channels: Sequence[int]) -> None:
        """Latest RC override of vehicle `index` (0 = uav1, 1 = uav2): channel values (µs),
        index 0 = channel 1, held until the next call.

        A channel that carries no PWM (0 or 65535, 65534 on 9-18, or missing) means no input
        on it, as in `arducopter.stabilize_targets` (the wire-level simulator's rule too):
        roll, pitch and yaw read trim, throttle reads its minimum (zero thrust) -- the
        simulated vehicle has no radio to fall back on. (`arducopter.stabilize_floats`,
        compiled, on the channels' raw values: no memory of past overrides.)
        """
        r, p, t, y = self._channels[index]
        n = len(channels)
        self._set_rc(
            self._s,
            self._vc,
            index,
            int(channels[r]) if r < n else 0,
            int(channels[p]) if p < n else 0,
            int(channels[t]) if t < n else 0,
            int(channels[y]) if y < n else 0,
        )

    def set_rc_pair(self, first: Sequence[int], second: Sequence[int]) -> None:
        """`set_rc(0, first)` then `set_rc(1, second)`, in one compiled call when both carry
        every channel the vehicles read (the fast simulation's links)."""
        top = self._top
        if len(first) <= top or len(second) <= top:
            self.set_rc(0, first)
            self.set_rc(1, second)
            return
        (r0, p0, t0, y0), (r1, p1, t1, y1) = self._channels
        self._set_rc_pair(
            self._s,
            self._vc,
            int(first[r0]),
            int(first[p0]),
            int(first[t0]),
            int(first[y0]),
            int(second[r1]),
            int(second[p1]),
            int(second[t1]),
            int(second[y1]),
        )

    # --- integration ------------------------------------------------------------------------
    def advance(self, t_end: float) -> None:
        """Integrate to t_end (s): fixed RK4 steps <= params.step, the last one shortened to
        land exactly on t_end, projection onto (1) after each step; impulses at their time as
        velocity jumps (bar: Δv = J/m at the centre of mass; vehicle i: Δv_i = J/m_i), then
        the velocities projected in the kinetic-energy metric (the cables' impulsive
        tensions), which keeps the total momentum change equal to the impulse. With a floor,
        the bar's touchdown (checked at t_end) and lift-off switch models (module docstring)."""
        if self.grounded:
            self._advance_grounded(t_end)
            return
        if t_end >= self._next_impulse:
            while self._impulses and self._impulses[0].t <= t_end:
                imp = self._impulses.pop(0)
                self.t = self._advance(self._s, self._k, self.t, imp.t)
                self._apply_impulse(imp)
            self._next_impulse = self._impulses[0].t if self._impulses else math.inf
        self.t = self._advance(self._s, self._k, self.t, t_end)
        floor = self.params.floor
        if floor is not None and self._bar_low() < floor - _FLOOR_TOLERANCE:
            self._lay_down()

    def _apply_impulse(self, imp: Impulse) -> None:
        rp = self.params.rigid
        if imp.body == "bar":
            base, mass = 3, rp.bar_mass
        else:
            i = BODIES.index(imp.body) - 1
            base, mass = 18 + 3 * i, rp.vehicle_masses[i]
        x = self._s[:24].copy()
        for k in range(3):
            x[base + k] += float(imp.impulse[k]) / mass
        if self.grounded:  # the floor takes the bar's; a vehicle's moves it alone
            if base >= 18:
                self._s[base : base + 3] = x[base : base + 3]
            return
        self._s[:24] = compiled_project()(x, self._c)

    # --- the floor ----------------------------------------------------------------------------
    def _bar_low(self) -> float:
        """Height of the bar's lower end (m)."""
        s = self._s
        return float(s[2] - 0.5 * self.params.bar_length * abs(s[8]))

    def _lay_down(self) -> None:
        """The bar's touchdown: it lies still on the floor, level, where it came down; each
        vehicle kept within its cable's length of its attachment (and above the floor)."""
        s, p = self._s, self.params
        assert p.floor is not None
        nx, ny = float(s[6]), float(s[7])
        h = math.hypot(nx, ny)
        nx, ny = (nx / h, ny / h) if h > 1e-9 else (1.0, 0.0)
        s[2] = p.floor
        s[3:6] = 0.0
        s[6:9] = (nx, ny, 0.0)
        s[9:12] = 0.0
        self.grounded = True
        self.touchdowns += 1
        if self.first_touchdown is None:
            self.first_touchdown = self.t
        for i in (0, 1):
            self._hold_vehicle(i, np.zeros(3))

    def _attachment(self, i: int) -> tuple[float, float, float]:
        s, d = self._s, self.params.rigid.attachments[i]
        return (s[0] + d * s[6], s[1] + d * s[7], s[2] + d * s[8])

    def _hold_vehicle(self, i: int, force: np.ndarray) -> float:
        """Vehicle i against its cable and the floor: within its cable's length of its
        attachment (its outward velocity removed), at or above its rest height; the outward
        part of `force` (N, changed in place) taken by the cable. Returns that tension's
        upward pull on the bar (N)."""
        s, p = self._s, self.params
        assert p.floor is not None
        j, jv = 12 + 3 * i, 18 + 3 * i
        a = self._attachment(i)
        q = [s[j + c] - a[c] for c in range(3)]
        dist = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
        length = p.rigid.cable_lengths[i]
        pull = 0.0
        if dist >= length - 1e-9 and dist > 0.0:
            u = [c / dist for c in q]
            if dist > length:
                for c in range(3):
                    s[j + c] = a[c] + length * u[c]
            vr = sum(float(s[jv + c]) * u[c] for c in range(3))
            if vr > 0.0:
                for c in range(3):
                    s[jv + c] -= vr * u[c]
            tension = float(force @ u)
            if tension > 0.0:
                force -= tension * np.array(u)
                pull = tension * u[2]
        rest = p.floor + p.vehicle_rest_height
        if s[j + 2] <= rest:
            s[j + 2] = rest
            if force[2] <= 0.0:  # it stands: the floor bears it, friction holds it
                force[:] = 0.0
                s[jv : jv + 3] = (0.0, 0.0, max(float(s[jv + 2]), 0.0))
            elif s[jv + 2] < 0.0:
                s[jv + 2] = 0.0
        return pull

    def _advance_grounded(self, t_end: float) -> None:
        """`advance` with the bar on the floor: steps <= params.step of each vehicle as a
        point mass (thrust along r_i turning by (36), gravity, its cable and the floor);
        lift-off hands the rest of the interval to P&D's model."""
        while self.t < t_end - 1e-12:
            while self._impulses and self._impulses[0].t <= self.t + 1e-12:
                self._apply_impulse(self._impulses.pop(0))
            self._next_impulse = self._impulses[0].t if self._impulses else math.inf
            t_next = min(t_end, self.t + self.params.step, max(self._next_impulse, self.t))
            if self._grounded_step(self.t, t_next) and self._lifts_off():
                self.advance(t_end)
                return
        self.t = max(self.t, t_end)

    def _lifts_off(self) -> bool:
        """Whether P&D's model, from the state projected onto (1) (the taut cables'
        impulse), lifts the bar (its vertical acceleration (6) upward); if so it is taken."""
        x = compiled_project()(self._s[:24].copy(), self._c)
        u = [float(a) for a in self.forces().ravel()]
        if derivative_flat(x, u, self._c)[5] <= 0.0:
            return False
        self._s[:24] = x
        self.grounded = False
        return True

    def _grounded_step(self, t: float, t_next: float) -> bool:
        """One step of the vehicles while the bar lies on the floor (semi-implicit Euler on
        the forces at the step's middle); whether the bar lifts off at its end."""
        s, kc, p = self._s, self._k, self.params
        h = t_next - t
        g = p.rigid.gravity
        kh = float(kc[_GAIN]) * h
        pull = 0.0
        taut = 0
        for i in (0, 1):
            m = p.rigid.vehicle_masses[i]
            j, jv, jr, jd = 12 + 3 * i, 18 + 3 * i, 24 + 3 * i, _RD + 3 * i
            r0 = (float(s[jr]), float(s[jr + 1]), float(s[jr + 2]))
            rd = (float(s[jd]), float(s[jd + 1]), float(s[jd + 2]))
            rm = _turn(r0, rd, 0.5 * kh)
            thrust = 0.5 * (_thrust(s, kc, i, t) + _thrust(s, kc, i, t_next))
            force = np.array([thrust * rm[0], thrust * rm[1], thrust * rm[2] - m * g])
            up = self._hold_vehicle(i, force)
            pull += up
            taut += up > 0.0
            for c in range(3):
                s[jv + c] += force[c] / m * h
                s[j + c] += s[jv + c] * h
            self._hold_vehicle(i, np.zeros(3))
            s[jr : jr + 3] = _turn(r0, rd, kh)
            if s[_YAW + i] != 0.0:
                s[_HEAD + i] += s[_YAW + i] * h
                _target_direction(s, i)
        self.t = t_next
        return taut == 2 and pull > p.rigid.bar_mass * g

    # --- outputs ----------------------------------------------------------------------------
    @property
    def state(self) -> RigidState:
        """The plant state z (a fresh RigidState of arrays)."""
        return from_flat(self._s[:24].tolist())

    @property
    def thrust_dirs(self) -> np.ndarray:
        """(2, 3) the thrust directions r_i of (35), unit, world frame."""
        return self._s[24:30].reshape(2, 3).copy()

    @property
    def headings(self) -> tuple[float, float]:
        """Each vehicle's current heading, rad (ENU yaw)."""
        return (float(self._s[_HEAD]), float(self._s[_HEAD + 1]))

    @property
    def throttles(self) -> tuple[float, float]:
        """Each vehicle's motor throttle now (0..1, STABILIZE's output)."""
        return (float(self._s[_THR]), float(self._s[_THR + 1]))

    @property
    def target_directions(self) -> np.ndarray:
        """(2, 3) each vehicle's target thrust direction r_d of (36), unit, world frame."""
        return self._s[_RD : _RD + 6].reshape(2, 3).copy()

    def _thrusts(self, t: float) -> tuple[float, float]:
        ft = t - self.t0
        p = self.params
        return (
            float(delivered_thrust(float(self._s[_THR]), ft, p.vehicles[0], p.battery)),
            float(delivered_thrust(float(self._s[_THR + 1]), ft, p.vehicles[1], p.battery)),
        )

    def forces(self) -> np.ndarray:
        """(2, 3) the forces u_i = T_i r_i (N) on the vehicles now."""
        T = self._thrusts(self.t)
        return self._s[24:30].reshape(2, 3) * np.array(T)[:, None]

    def tensions(self) -> np.ndarray:
        """(2,) the cable tensions T1, T2 (N) of (7) now."""
        u = tuple(self.forces().ravel().tolist())
        return np.array(compiled_tensions()(self._s[:24].copy(), u, self._c))

    @property
    def state_view(self) -> np.ndarray:
        """(24,) the plant state z in `sitl.model.rigid.to_flat` order, a read-only view of
        the live state (it changes as the world advances; copy to keep)."""
        return self._view

    def state_floats(self) -> tuple[float, ...]:
        """The plant state z as 24 plain floats in `sitl.model.rigid.to_flat` order (p, v, n, omega,
        p_uav, v_uav): `state` without building arrays."""
        return tuple(self._s[:24].tolist())

    def truth_array(self) -> np.ndarray:
        """A new (3, 7) array of the true poses (`TruthPoses`; the mocap source's fast
        path). The bar's body x is n with no roll (mocap.geometry.quat_of_axis)."""
        out = np.empty((3, 7))
        self._truth(self._s, out)
        return out


def _target_direction(s: np.ndarray, i: int) -> None:
    """r_d of vehicle i (`arducopter.thrust_direction_floats` of its tilt targets and
    heading) into s."""
    k = _RD + 3 * i
    s[k], s[k + 1], s[k + 2] = thrust_direction_floats(
        s[_TILT + 2 * i], s[_TILT + 2 * i + 1], s[_HEAD + i]
    )


def _set_rc(s: np.ndarray, vc: np.ndarray, i: int, r: int, p: int, t: int, y: int) -> None:
    """`World.set_rc`'s arithmetic: STABILIZE's targets of the raw roll, pitch, throttle and
    yaw fields (`arducopter.stabilize_floats` with vehicle i's constants vc[i]) into s; r_d
    recomputed when the tilt targets changed (compiled in `_kernels`)."""
    roll, pitch, throttle, yaw_rate = stabilize_floats(r, p, t, y, vc[i])
    s[_THR + i] = throttle
    s[_YAW + i] = -yaw_rate  # StabilizeTargets.yaw_rate is NED (clockwise from above)
    k = _TILT + 2 * i
    if roll != s[k] or pitch != s[k + 1]:
        s[k] = roll
        s[k + 1] = pitch
        _target_direction(s, i)


def _set_rc_pair(
    s: np.ndarray,
    vc: np.ndarray,
    r0: int,
    p0: int,
    t0: int,
    y0: int,
    r1: int,
    p1: int,
    t1: int,
    y1: int,
) -> None:
    """`_set_rc` of vehicle 0, then of vehicle 1."""
    _set_rc(s, vc, 0, r0, p0, t0, y0)
    _set_rc(s, vc, 1, r1, p1, t1, y1)


def _thrust(s: np.ndarray, kc: np.ndarray, i: int, t: float) -> float:
    """Vehicle i's delivered thrust (N) at time t (`arducopter.delivered_thrust`)."""
    k = _THRUST + 5 * i
    ft = t - kc[_T0]
    return thrust_floats(s[_THR + i], ft, kc[k], kc[k + 1], kc[k + 2], kc[k + 3], kc[k + 4])


def _step(s: np.ndarray, kc: np.ndarray, t: float, t_next: float) -> float:
    """One step from t to t_next: the attitude loop (36) in closed form (`_turn`), the plant
    by RK4 with u_i = T_i r_i at the stage times, thrust linear over the step (battery);
    then each heading at its RC rate (r_d follows). Returns t_next."""
    h = t_next - t
    c = (kc[0], kc[1], kc[2], kc[3], kc[4], kc[5], kc[6], kc[7], kc[8])
    rd0 = (s[_RD], s[_RD + 1], s[_RD + 2])
    rd1 = (s[_RD + 3], s[_RD + 4], s[_RD + 5])
    Ta0, Ta1 = _thrust(s, kc, 0, t), _thrust(s, kc, 1, t)
    Tb0, Tb1 = _thrust(s, kc, 0, t_next), _thrust(s, kc, 1, t_next)
    x = _world_step(s[:30], rd0, rd1, Ta0, Ta1, Tb0, Tb1, kc[_GAIN], h, c)
    for j in range(30):
        s[j] = x[j]
    for i in range(2):
        if s[_YAW + i] != 0.0:
            s[_HEAD + i] += s[_YAW + i] * h
            _target_direction(s, i)
    return t_next


def _advance(s: np.ndarray, kc: np.ndarray, t: float, t_end: float) -> float:
    """`World.advance` between impulses: from t to t_end in steps <= the largest step, the
    last one shortened to land on t_end; returns the new time (t when already there, up to
    rounding of the callers' event times)."""
    step = kc[_STEP]
    span = t_end - t
    if span <= 1e-12:
        return t_end if t_end > t else t
    n = max(1, math.ceil(span / step - 1e-9))
    t_start = t
    for k in range(1, n):
        t = _step(s, kc, t, t_start + k * step)
    return _step(s, kc, t, t_end)


def _truth_poses(s: np.ndarray, out: np.ndarray) -> None:
    """`World.truth_array` into out (3, 7): the bar's pose of n (`quat_of_axis`), each
    vehicle's of its thrust direction and heading (`quat_from_z_heading`)."""
    q = quat_of_axis((s[6], s[7], s[8]))
    q1 = quat_from_z_heading((s[24], s[25], s[26]), s[_HEAD])
    q2 = quat_from_z_heading((s[27], s[28], s[29]), s[_HEAD + 1])
    write_poses(out, s, 0, 12, 15, q, q1, q2)


def write_poses(
    out: np.ndarray,
    x: np.ndarray,
    i0: int,
    i1: int,
    i2: int,
    q: Sequence[float],
    q1: Sequence[float],
    q2: Sequence[float],
) -> None:
    """out (3, 7), rows bar, uav1, uav2: the positions x[i0:i0 + 3], x[i1:...], x[i2:...]
    and the quaternions q, q1, q2 (what the worlds' truth kernels share)."""
    for j in range(3):
        out[0, j] = x[i0 + j]
        out[1, j] = x[i1 + j]
        out[2, j] = x[i2 + j]
    for j in range(4):
        out[0, 3 + j] = q[j]
        out[1, 3 + j] = q1[j]
        out[2, 3 + j] = q2[j]


Kernels = tuple[Callable[..., float], Callable[..., None], Callable[..., None], Callable[..., None]]


def world_kernels(plain: bool = False) -> Kernels:
    """The world's kernels: advance (state, constants, t, t_end) -> t, set_rc (state,
    stabilize constants, i, raw roll, pitch, throttle, yaw), set_rc_pair (both vehicles' raw
    fields) and truth (state, out (3, 7)): compiled (built on first use), or their uncompiled
    selves (`sitl.kernels.uncompiled`)."""
    kernels = _compiled_kernels()
    if plain:
        return tuple(uncompiled(k) for k in kernels)  # type: ignore[return-value]
    return kernels


@functools.cache
def _compiled_kernels() -> Kernels:
    direction = compiled(
        _target_direction, thrust_direction_floats=compiled(thrust_direction_floats)
    )
    world_step = compiled(_world_step, _turn=compiled(_turn), step_flat=compiled_step())
    thrust = compiled(_thrust, thrust_floats=compiled_thrust())
    step = compiled(_step, _thrust=thrust, _world_step=world_step, _target_direction=direction)
    axes = compiled(quat_from_axes_xz, shepperd=compiled(shepperd))
    truth = compiled(
        _truth_poses,
        quat_of_axis=compiled(quat_of_axis, quat_from_axes_xz=axes),
        quat_from_z_heading=compiled(quat_from_z_heading, quat_from_axes_xz=axes),
        write_poses=compiled(write_poses),
    )
    set_rc = compiled(_set_rc, stabilize_floats=compiled_stabilize(), _target_direction=direction)
    pair = compiled(_set_rc_pair, _set_rc=set_rc)
    return compiled(_advance, _step=step), set_rc, pair, truth


def _world_step(
    x: np.ndarray,
    rd0: Sequence[float],
    rd1: Sequence[float],
    Ta0: float,
    Ta1: float,
    Tb0: float,
    Tb1: float,
    k: float,
    h: float,
    c: Sequence[float],
) -> np.ndarray:
    """`World._step`'s arithmetic on the flat state x (30,): (36) in closed form for each
    thrust direction (`_turn`, at the step's middle and end), u_i = T_i r_i at the three RK4
    stage times with thrust Ta at the start, Tb at the end (linear between), one RK4 step of
    (6) and the projection onto (1). Returns the new (30,) state (compiled below)."""
    r00 = (x[24], x[25], x[26])
    r01 = (x[27], x[28], x[29])
    rm0 = _turn(r00, rd0, k * 0.5 * h)
    rm1 = _turn(r01, rd1, k * 0.5 * h)
    r10 = _turn(r00, rd0, k * h)
    r11 = _turn(r01, rd1, k * h)
    T1m = 0.5 * (Ta0 + Tb0)
    T2m = 0.5 * (Ta1 + Tb1)
    y = step_flat(
        x[:24],
        (Ta0 * r00[0], Ta0 * r00[1], Ta0 * r00[2], Ta1 * r01[0], Ta1 * r01[1], Ta1 * r01[2]),
        (T1m * rm0[0], T1m * rm0[1], T1m * rm0[2], T2m * rm1[0], T2m * rm1[1], T2m * rm1[2]),
        (Tb0 * r10[0], Tb0 * r10[1], Tb0 * r10[2], Tb1 * r11[0], Tb1 * r11[1], Tb1 * r11[2]),
        h,
        c,
    )
    out = np.empty(30)
    out[:24] = y
    out[24], out[25], out[26] = r10
    out[27], out[28], out[29] = r11
    return out


def _turn(r: Sequence[float], rd: Sequence[float], kt: float) -> tuple[float, float, float]:
    """The solution of (36), r' = k (r_d − (r_dᵀ r) r), after time t with kt = k t, r_d fixed.

    r stays in the plane of r(0) and r_d, its angle θ to r_d obeying θ' = −k sin θ, so
    tan(θ/2) = tan(θ0/2) e^{−kt}. With c0 = r_dᵀ r(0), w = r(0) − c0 r_d and
    s² = e^{−2kt} (1 − c0)/(1 + c0): r = (r_d (1 − s²) + 2 e^{−kt} w / (1 + c0)) / (1 + s²).
    (Undefined only for r(0) = −r_d, as (36) itself.)
    """
    r0, r1, r2 = r
    d0, d1, d2 = rd
    c0 = d0 * r0 + d1 * r1 + d2 * r2
    if c0 >= 1.0:
        return (d0, d1, d2)
    e = math.exp(-kt)
    ip = 1.0 / (1.0 + c0)
    s2 = e * e * (1.0 - c0) * ip
    a = 1.0 - s2
    b = 2.0 * e * ip
    q = 1.0 / (1.0 + s2)
    x0 = (a * d0 + b * (r0 - c0 * d0)) * q
    x1 = (a * d1 + b * (r1 - c0 * d1)) * q
    x2 = (a * d2 + b * (r2 - c0 * d2)) * q
    n = 1.0 / math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return (x0 * n, x1 * n, x2 * n)


def _throttle_for(thrust: float, t: float, params: WorldParams, index: int) -> float:
    """The motor throttle (0..1) whose delivered thrust at flight time t is `thrust` (N), by
    bisection (the thrust curve is increasing)."""
    vp, bat = params.vehicles[index], params.battery
    lo, hi = 0.0, 1.0
    if delivered_thrust(hi, t, vp, bat) < thrust:
        raise ValueError(f"vehicle {index + 1} cannot deliver {thrust:.3f} N")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if delivered_thrust(mid, t, vp, bat) < thrust:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
