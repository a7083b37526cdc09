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

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl.model.arducopter import (
    ArduCopterParams,
    BatteryParams,
    delivered_thrust,
    stabilize_constants,
    thrust_constants,
)
from sitl.model.rigid import (
    RigidParams,
    RigidState,
    compiled_project,
    compiled_tensions,
    derivative_flat,
    equilibrium,
    from_flat,
    plant_constants,
    to_flat,
)
from sitl.world.rigid_kernels import (
    GAIN,
    HEAD,
    RD,
    SIZE,
    THR,
    TILT,
    YAW,
    target_direction,
    turn,
    vehicle_thrust,
    world_kernels,
)

__all__ = ["Impulse", "TruthPoses", "World", "WorldParams"]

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
        s = np.zeros(SIZE)
        s[:24] = compiled_project()(np.array(to_flat(initial)), self._c)
        s[24:30] = dirs.ravel()
        s[HEAD : HEAD + 2] = params.headings
        s[RD : RD + 6] = (0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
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
            s[THR + i] = _throttle_for(float(mags[i]), 0.0, params, i)
            s[RD + 3 * i : RD + 3 * i + 3] = [float(a) for a in forces[i] / mags[i]]
            s[TILT + 2 * i : TILT + 2 * i + 2] = math.nan  # the first set_rc recomputes r_d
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
        kh = float(kc[GAIN]) * h
        pull = 0.0
        taut = 0
        for i in (0, 1):
            m = p.rigid.vehicle_masses[i]
            j, jv, jr, jd = 12 + 3 * i, 18 + 3 * i, 24 + 3 * i, RD + 3 * i
            r0 = (float(s[jr]), float(s[jr + 1]), float(s[jr + 2]))
            rd = (float(s[jd]), float(s[jd + 1]), float(s[jd + 2]))
            rm = turn(r0, rd, 0.5 * kh)
            thrust = 0.5 * (vehicle_thrust(s, kc, i, t) + vehicle_thrust(s, kc, i, t_next))
            force = np.array([thrust * rm[0], thrust * rm[1], thrust * rm[2] - m * g])
            up = self._hold_vehicle(i, force)
            pull += up
            taut += up > 0.0
            for c in range(3):
                s[jv + c] += force[c] / m * h
                s[j + c] += s[jv + c] * h
            self._hold_vehicle(i, np.zeros(3))
            s[jr : jr + 3] = turn(r0, rd, kh)
            if s[YAW + i] != 0.0:
                s[HEAD + i] += s[YAW + i] * h
                target_direction(s, i)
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
        return (float(self._s[HEAD]), float(self._s[HEAD + 1]))

    @property
    def throttles(self) -> tuple[float, float]:
        """Each vehicle's motor throttle now (0..1, STABILIZE's output)."""
        return (float(self._s[THR]), float(self._s[THR + 1]))

    @property
    def target_directions(self) -> np.ndarray:
        """(2, 3) each vehicle's target thrust direction r_d of (36), unit, world frame."""
        return self._s[RD : RD + 6].reshape(2, 3).copy()

    def _thrusts(self, t: float) -> tuple[float, float]:
        ft = t - self.t0
        p = self.params
        return (
            float(delivered_thrust(float(self._s[THR]), ft, p.vehicles[0], p.battery)),
            float(delivered_thrust(float(self._s[THR + 1]), ft, p.vehicles[1], p.battery)),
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
