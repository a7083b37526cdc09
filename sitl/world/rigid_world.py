"""The simulated world, advanced in lockstep: the rigid-cable plant (P&D (1)-(7)), each
vehicle's attitude inner loop (35)-(36), its ArduCopter-like STABILIZE handling of the RC
override (sitl/model/arducopter.py), the thrust curve with battery drain, and impulse disturbances.

Forces on the plant are u_i = T_i r_i: thrust T_i (N, from the throttle, the thrust curve and
the battery) along the thrust direction r_i (unit vector, world frame z up), which turns
toward the target direction r_d (from the roll/pitch targets and the held heading) as
r' = k_θ S(S(r) r_d) r = k_θ (r_d − (r_dᵀ r) r), (36). The state is integrated with
fixed-step RK4 on flat float lists (see sitl/model/rigid.py) and projected onto (1) after every
step. Battery flight time is the time since the world was created (t − t0).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mocap.geometry import quat_from_z_heading, quat_of_axis
from sitl.model.arducopter import (
    ArduCopterParams,
    BatteryParams,
    delivered_thrust,
    stabilize_targets,
)
from sitl.model.compiled import compiled
from sitl.model.rigid import (
    RigidParams,
    RigidState,
    compiled_step,
    equilibrium,
    from_flat,
    plant_constants,
    project_flat,
    rk4_project_step,
    tensions_flat,
    to_flat,
)

__all__ = ["Impulse", "World", "WorldParams"]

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
    """

    rigid: RigidParams
    vehicles: tuple[ArduCopterParams, ArduCopterParams]
    battery: BatteryParams
    attitude_gain: float
    headings: tuple[float, float]
    step: float
    impulses: tuple[Impulse, ...] = ()


class World:
    """The plant, the vehicles and the disturbances, advanced only by `advance` (lockstep).

    t: simulated time, s.  The RC override of each vehicle is held from `set_rc` until the
    next. Before any `set_rc` the vehicles see no input (angles at trim, zero throttle); an
    `airborne` world instead holds the equilibrium throttle and thrust direction until then.
    """

    def __init__(
        self,
        params: WorldParams,
        initial: RigidState,
        t0: float = 0.0,
        thrust_dirs: np.ndarray | None = None,
    ) -> None:
        self.params = params
        self.t = float(t0)
        self.t0 = float(t0)
        self._c = plant_constants(params.rigid)
        self._k = float(params.attitude_gain)
        dirs = np.array([[0.0, 0.0, 1.0]] * 2) if thrust_dirs is None else thrust_dirs
        dirs = np.asarray(dirs, dtype=float).reshape(2, 3)
        dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        self._x = project_flat(to_flat(initial), self._c) + [float(a) for a in dirs.ravel()]
        self._heading = [float(h) for h in params.headings]
        self._throttle = [0.0, 0.0]
        self._yaw_rate = [0.0, 0.0]
        self._tilt = [(0.0, 0.0), (0.0, 0.0)]  # roll, pitch targets (rad, ArduPilot NED)
        self._rd: list[tuple[float, ...]] = [(0.0, 0.0, 1.0), (0.0, 0.0, 1.0)]
        self._rc_memo: dict[tuple, tuple] = {}
        self._thrust_cache: tuple[float, tuple[float, float], tuple[float, float]] | None = None
        self._impulses = sorted((i for i in params.impulses if i.t >= self.t), key=lambda i: i.t)
        for b in self._impulses:
            if b.body not in BODIES:
                raise ValueError(f"impulse body {b.body!r} is not one of {BODIES}")
        for i in (0, 1):
            self.set_rc(i, ())

    @classmethod
    def airborne(
        cls, params: WorldParams, p_star: np.ndarray, n_star: np.ndarray, t0: float = 0.0
    ) -> World:
        """A world at the equilibrium (8)-(9) (moved by Remark 1) of the TRUE bar mass, each
        r_i along its equilibrium force and each throttle set so the delivered thrust matches
        (until the first `set_rc`)."""
        state, forces = equilibrium(params.rigid, p_star, n_star)
        mags = np.linalg.norm(forces, axis=1)
        world = cls(params, state, t0=t0, thrust_dirs=forces / mags[:, None])
        for i in (0, 1):
            world._throttle[i] = _throttle_for(float(mags[i]), 0.0, params, i)
            world._rd[i] = tuple(float(a) for a in forces[i] / mags[i])
            world._tilt[i] = (math.nan, math.nan)  # the first set_rc recomputes r_d
        world._thrust_cache = None
        return world

    # --- inputs -----------------------------------------------------------------------------
    def set_rc(self, index: int, channels: Sequence[int]) -> None:
        """Latest RC override of vehicle `index` (0 = uav1, 1 = uav2): channel values (µs),
        index 0 = channel 1, held until the next call.

        A channel that carries no PWM (0 or 65535, 65534 on 9-18, or missing) means no input
        on it, as in `arducopter.stabilize_targets` (the wire-level simulator's rule too):
        roll, pitch and yaw read trim, throttle reads its minimum (zero thrust) -- the
        simulated vehicle has no radio to fall back on.
        """
        key = (index, tuple(channels[:18]))
        hit = self._rc_memo.get(key)
        if hit is None:
            tg = stabilize_targets(channels, self.params.vehicles[index])
            # StabilizeTargets.yaw_rate is NED (clockwise from above): ENU heading rate is -it
            hit = ((float(tg.roll), float(tg.pitch)), float(tg.throttle), -float(tg.yaw_rate))
            if len(self._rc_memo) > 4096:
                self._rc_memo.clear()
            self._rc_memo[key] = hit
        if hit[1] != self._throttle[index]:
            self._thrust_cache = None
        tilt_changed = hit[0] != self._tilt[index]
        self._tilt[index], self._throttle[index], self._yaw_rate[index] = hit
        if tilt_changed:
            self._update_target_direction(index)

    def _update_target_direction(self, index: int) -> None:
        """r_d = arducopter.thrust_direction(roll, pitch, heading), in floats (tested equal)."""
        roll, pitch = self._tilt[index]
        h = self._heading[index]
        ch, sh = math.cos(h), math.sin(h)
        cr, sr = math.cos(roll), math.sin(roll)
        a = -math.sin(pitch) * cr
        self._rd[index] = (a * ch + sr * sh, a * sh - sr * ch, math.cos(pitch) * cr)

    def _thrusts(self, t: float) -> tuple[float, float]:
        ft = t - self.t0
        p = self.params
        return (
            float(delivered_thrust(self._throttle[0], ft, p.vehicles[0], p.battery)),
            float(delivered_thrust(self._throttle[1], ft, p.vehicles[1], p.battery)),
        )

    # --- integration ------------------------------------------------------------------------
    def _step(self, t_next: float) -> None:
        """One step to t_next: the attitude loop (36) in closed form (`_turn`), the plant by
        RK4 with u_i = T_i r_i at the stage times, thrust linear over the step (battery)."""
        t = self.t
        h = t_next - t
        cache = self._thrust_cache
        Ta = cache[2] if cache is not None and cache[0] == t else self._thrusts(t)
        Tb = self._thrusts(t_next)
        self._thrust_cache = (t_next, Ta, Tb)
        rd0, rd1 = self._rd
        self._x = _compiled_world_step()(
            np.array(self._x), rd0, rd1, Ta[0], Ta[1], Tb[0], Tb[1], self._k, h, self._c
        ).tolist()
        self.t = t_next
        for i in (0, 1):
            if self._yaw_rate[i] != 0.0:
                self._heading[i] += self._yaw_rate[i] * h
                self._update_target_direction(i)

    def _integrate_to(self, t_end: float) -> None:
        step = self.params.step
        span = t_end - self.t
        if span <= 1e-12:  # already there (up to rounding of the callers' event times)
            self.t = max(self.t, t_end)
            return
        n = max(1, math.ceil(span / step - 1e-9))
        t = self.t
        for k in range(1, n):
            self._step(t + k * step)
        self._step(t_end)

    def advance(self, t_end: float) -> None:
        """Integrate to t_end (s): fixed RK4 steps <= params.step, the last one shortened to
        land exactly on t_end, projection onto (1) after each step; impulses at their time as
        velocity jumps (bar: Δv = J/m at the centre of mass; vehicle i: Δv_i = J/m_i), then
        the velocities projected in the kinetic-energy metric (the cables' impulsive
        tensions), which keeps the total momentum change equal to the impulse."""
        while self._impulses and self._impulses[0].t <= t_end:
            imp = self._impulses.pop(0)
            self._integrate_to(imp.t)
            self._apply_impulse(imp)
        self._integrate_to(t_end)

    def _apply_impulse(self, imp: Impulse) -> None:
        rp = self.params.rigid
        if imp.body == "bar":
            base, mass = 3, rp.bar_mass
        else:
            i = BODIES.index(imp.body) - 1
            base, mass = 18 + 3 * i, rp.vehicle_masses[i]
        x = self._x
        for k in range(3):
            x[base + k] += float(imp.impulse[k]) / mass
        self._x = project_flat(x, self._c) + x[24:30]

    # --- outputs ----------------------------------------------------------------------------
    @property
    def state(self) -> RigidState:
        """The plant state z (a fresh RigidState of arrays)."""
        return from_flat(self._x)

    @property
    def thrust_dirs(self) -> np.ndarray:
        """(2, 3) the thrust directions r_i of (35), unit, world frame."""
        return np.array(self._x[24:30]).reshape(2, 3)

    @property
    def headings(self) -> tuple[float, float]:
        """Each vehicle's current heading, rad (ENU yaw)."""
        return (self._heading[0], self._heading[1])

    def forces(self) -> np.ndarray:
        """(2, 3) the forces u_i = T_i r_i (N) on the vehicles now."""
        T = self._thrusts(self.t)
        return np.array(self._x[24:30]).reshape(2, 3) * np.array(T)[:, None]

    def tensions(self) -> np.ndarray:
        """(2,) the cable tensions T1, T2 (N) of (7) now."""
        u = [float(a) for a in self.forces().ravel()]
        return np.array(tensions_flat(self._x, u, self._c))

    def state_floats(self) -> tuple[float, ...]:
        """The plant state z as 24 plain floats in `sitl.model.rigid.to_flat` order (p, v, n, omega,
        p_uav, v_uav): `state` without building arrays."""
        return tuple(self._x[:24])

    def truth_floats(self) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
        """As `truth`, in plain floats (the mocap source's fast path)."""
        x = self._x
        return {
            "bar": (tuple(x[0:3]), quat_of_axis(x[6:9])),
            "uav1": (tuple(x[12:15]), quat_from_z_heading(x[24:27], self._heading[0])),
            "uav2": (tuple(x[15:18]), quat_from_z_heading(x[27:30], self._heading[1])),
        }

    def truth(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """ "bar", "uav1", "uav2" -> (position (3,) m, quaternion (4,) x, y, z, w body to
        world). The bar's body x is n with no roll (mocap.geometry.quat_from_axis_yaw); a
        vehicle's body z is its thrust direction r_i and its yaw its heading."""
        return {k: (np.array(p), np.array(q)) for k, (p, q) in self.truth_floats().items()}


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
    y = rk4_project_step(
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


@functools.cache
def _compiled_world_step() -> Callable[..., np.ndarray]:
    return compiled(_world_step, _turn=compiled(_turn), rk4_project_step=compiled_step())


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
