"""The world ArduPilot's own firmware flies: the project's bar, cables, floor and battery (the
elastic plant of T (1)-(2) with ground contact, sitl/model/elastic.py) with each vehicle a
6-DoF rigid body with four rotors (sitl/model/quad6dof.py), serving the JSON physics
interface of one firmware process per vehicle (sitl/firmware/json_link.py) in lockstep: one
world step when both have sent their frame, then each its sensors.

The vehicles' translation is the elastic plant's own robot equation, m v' = T r - f - d v +
contact (`elastic_kernels.derivative_flat`, r the body's up axis and T the sum of its rotors'
thrusts), so the bar, the cables and the floor are the same equations as the Python vehicles'
world; the rotation and the rotors are the body's. The whole frame is one compiled kernel
(`world_step`): the rotors' commands from the PWM, the one RK4 (sitl/model/rk4.py) over the
frame in `substeps`, the quaternions renormalised, then the IMU; R_L is brought back to SO(3)
after it by the elastic plant's own projection (`elastic.project_rotation`).

State (one float array, `N_STATE`): the elastic plant's first 30 floats (`elastic.to_flat`:
load, robot positions and velocities, world ENU), then per vehicle its body (q (x, y, z, w)
FRD -> NED, w FRD, rotor thrusts; `quad6dof.N_BODY`). The firmware sees NED about the arena's
origin and body FRD; the mocap sees world ENU and the body FLU (x forward, z up).
"""

from __future__ import annotations

import functools
import math
import select
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mocap.geometry import matrix_to_quat, quat_from_axes_xz, quat_to_matrix
from sitl.config import WorldConfig
from sitl.firmware.json_link import JsonPort, sensor_json
from sitl.kernels import compiled, uncompiled
from sitl.model import elastic, elastic_kernels
from sitl.model.elastic_kernels import derivative_flat
from sitl.model.params import MAX_CONTACT_STEP, elastic_params, quad_params
from sitl.model.quad6dof import (
    N_BODY,
    N_CONST,
    body_derivative,
    body_up,
    compiled_body,
    gear_share,
    level_quaternion,
    quad_constants,
    rotor_thrust,
    specific_force,
)
from sitl.model.rk4 import rk4_step

__all__ = [
    "N_STATE",
    "FirmwareWorld",
    "LockstepStats",
    "compiled_world_step",
    "world_constants",
    "world_derivative",
    "world_step",
]

_BODY = 30  # offset of vehicle 0's body; vehicle k's at _BODY + N_BODY k
N_STATE = _BODY + 2 * N_BODY
"""Floats in the world's state."""
_PLANT = elastic_kernels.N_CONSTANTS  # offset of vehicle 0's body constants
_NED_OF_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FRD_OF_FLU = np.diag([1.0, -1.0, -1.0])


def world_constants(plant: np.ndarray, bodies: Sequence[np.ndarray]) -> np.ndarray:
    """The world kernels' constants: `elastic.plant_constants` (elastic_kernels.N_CONSTANTS),
    then each vehicle's `quad6dof.quad_constants` (N_CONST)."""
    return np.concatenate([plant, *bodies]).astype(float)


def world_derivative(s: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The time derivative of the world state s (a new array) with the rotors driven toward
    u (8, N: vehicle 0's four then vehicle 1's); c: `world_constants`. The translation is
    the elastic plant's (its robot k's thrust the sum of the rotors', its direction r_k the
    body's up axis, held: r_d = r), the rotation and the rotors the bodies'."""
    xe = np.empty(elastic_kernels.N_STATE)
    ue = np.zeros(elastic_kernels.N_INPUTS)
    for i in range(_BODY):
        xe[i] = s[i]
    for k in range(2):
        o = _BODY + N_BODY * k
        ux, uy, uz = body_up(s, o)
        xe[30 + 3 * k], xe[31 + 3 * k], xe[32 + 3 * k] = ux, uy, uz
        ue[2 + 3 * k], ue[3 + 3 * k], ue[4 + 3 * k] = ux, uy, uz
        ue[k] = ((s[o + 7] + s[o + 8]) + s[o + 9]) + s[o + 10]
    de = derivative_flat(xe, ue, c)
    d = np.empty(s.shape[0])
    for i in range(_BODY):
        d[i] = de[i]
    g = c[0]
    for k in range(2):
        oc = _PLANT + N_CONST * k
        gear = gear_share(s[20 + 3 * k], g, c, oc)
        body_derivative(s, _BODY + N_BODY * k, u, 4 * k, c, oc, gear, d)
    return d


def world_step(
    s: np.ndarray,
    pwm: np.ndarray,
    t: float,
    h: float,
    substeps: int,
    c: np.ndarray,
    imu: np.ndarray,
) -> np.ndarray:
    """One firmware frame of h s from time t: the rotors' commands from pwm (8, us; held over
    the frame), `substeps` steps of the one RK4 (sitl/model/rk4.py), the quaternions
    renormalised after each; R_L is NOT projected onto SO(3) (the caller's
    `elastic.project_rotation`, as the elastic plant's). Returns the new state and writes
    imu (12,): per vehicle its gyro (rad/s) and specific force (m/s^2), body FRD, at the
    frame's end."""
    cmd = np.empty(8)
    for k in range(2):
        for i in range(4):
            cmd[4 * k + i] = rotor_thrust(pwm[4 * k + i], t, c, _PLANT + N_CONST * k)
    x = s
    dt = h / substeps
    for _ in range(substeps):
        x = rk4_step(x, cmd, cmd, cmd, dt, c)
        for k in range(2):
            o = _BODY + N_BODY * k
            norm = math.sqrt(x[o] ** 2 + x[o + 1] ** 2 + x[o + 2] ** 2 + x[o + 3] ** 2)
            for i in range(4):
                x[o + i] = x[o + i] / norm
    d = world_derivative(x, cmd, c)
    for k in range(2):
        o = _BODY + N_BODY * k
        imu[6 * k], imu[6 * k + 1], imu[6 * k + 2] = x[o + 4], x[o + 5], x[o + 6]
        a = 24 + 3 * k
        fx, fy, fz = specific_force(x, o, d[a], d[a + 1], d[a + 2], c[0])
        imu[6 * k + 3], imu[6 * k + 4], imu[6 * k + 5] = fx, fy, fz
    return x


@functools.cache
def compiled_world_step() -> Callable[..., np.ndarray]:
    """`world_step` compiled, with the elastic plant's and the bodies' kernels and the one
    RK4."""
    body = compiled_body()
    derivative = compiled(
        world_derivative,
        body_up=body.body_up,
        gear_share=body.gear_share,
        body_derivative=body.body_derivative,
        derivative_flat=elastic_kernels.compiled_derivative(),
    )
    return compiled(
        world_step,
        rotor_thrust=body.rotor_thrust,
        rk4_step=compiled(rk4_step, derivative=derivative),
        world_derivative=derivative,
        specific_force=body.specific_force,
    )


@dataclass(frozen=True)
class LockstepStats:
    """How the lockstep went: world steps, wall and world seconds, and per firmware how long
    it waited for its reply (its frame's arrival to our reply, s: p50, p99, max, and the
    share of steps it waited more than 1 ms), the step's own compute (s: p50, p99, max),
    and the datagrams counted: malformed, sent again by a firmware that waited 1 s."""

    steps: int
    wall: float
    world: float
    wait: tuple[tuple[float, float, float, float], ...]
    compute: tuple[float, float, float]
    malformed: tuple[int, ...]
    resent: tuple[int, ...]

    def lines(self) -> list[str]:
        """The statistics in words."""
        rtf = self.world / self.wall if self.wall > 0 else math.nan
        out = [
            f"lockstep: {self.steps} steps, {self.world:.1f} s of world in {self.wall:.1f} s "
            f"wall ({rtf:.3f} of real time); step compute p50 {self.compute[0] * 1e6:.0f} us, "
            f"p99 {self.compute[1] * 1e6:.0f} us, max {self.compute[2] * 1e3:.1f} ms"
        ]
        for k, (p50, p99, top, share) in enumerate(self.wait):
            out.append(
                f"firmware {k + 1} waited for its reply: p50 {p50 * 1e6:.0f} us, p99 "
                f"{p99 * 1e6:.0f} us, max {top * 1e3:.1f} ms, {100 * share:.2f}% of steps > 1 ms; "
                f"{self.malformed[k]} malformed, {self.resent[k]} frames sent again"
            )
        return out


def _percentiles(x: Sequence[float]) -> tuple[float, float, float]:
    if not x:
        return (math.nan, math.nan, math.nan)
    a = np.asarray(x)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())


class FirmwareWorld:
    """The bar, cables, floor, battery and two 6-DoF vehicles, on the floor at rest (the
    cables slack, `elastic.on_floor_state`), stepped only by `advance` (one firmware frame).

    cfg: the world config (`sim.firmware` for the bodies and the physics rate).
    plain: run the kernel's uncompiled self (`sitl.kernels.uncompiled`, for tests).
    """

    def __init__(self, cfg: WorldConfig, plain: bool = False) -> None:
        self.cfg = cfg
        self.rate = int(cfg.sim.firmware.rate_hz)
        self.frame = 1.0 / self.rate
        self.plant = elastic_params(cfg, ground=True)
        self.substeps = max(1, math.ceil(self.frame / MAX_CONTACT_STEP - 1e-9))
        self.bodies = (quad_params(cfg, 0), quad_params(cfg, 1))
        self._c = world_constants(
            elastic.plant_constants(self.plant), [quad_constants(b) for b in self.bodies]
        )
        s = np.zeros(N_STATE)
        s[:30] = elastic.to_flat(elastic.on_floor_state(self.plant))[:30]
        for k, heading in enumerate(cfg.sim.headings):
            o = _BODY + N_BODY * k
            s[o : o + 4] = level_quaternion(float(heading))
        self.s = s
        self.t = 0.0
        self._imu = np.zeros(12)
        fw = cfg.sim.firmware
        sg, sa = fw.gyro_noise, fw.accel_noise
        self._noise = np.array([sg, sg, sg, sa, sa, sa]) if sg > 0.0 or sa > 0.0 else None
        self._rng = np.random.default_rng(cfg.sim.seed)
        step = compiled_world_step()
        self._step = uncompiled(step) if plain else step
        self._kicks: list[tuple[str, tuple[float, float, float]]] = []
        self._lock = threading.Lock()
        for _ in range(self.rate // 2):  # 0.5 s with the motors off: settled on the gear
            self.advance([(0, 0, 0, 0), (0, 0, 0, 0)])
        self.t = 0.0

    def kick(self, body: str, impulse: Sequence[float]) -> None:
        """An impulse (N s, world) on "bar" (at its centre), "uav1" or "uav2" before the next
        step (queued: safe from another thread). ValueError for another body."""
        if body not in ("bar", "uav1", "uav2") or len(impulse) != 3:
            raise ValueError(f"impulse: body {body!r} is not bar, uav1 or uav2 (3 components)")
        if not all(math.isfinite(float(j)) for j in impulse):
            raise ValueError("impulse: components must be finite")
        j = (float(impulse[0]), float(impulse[1]), float(impulse[2]))
        with self._lock:
            self._kicks.append((body, j))

    def advance(self, pwm: Sequence[Sequence[int]]) -> None:
        """One frame (1 / rate s) with each vehicle's four motor PWM (us, motors 1-4)."""
        with self._lock:
            kicks, self._kicks = self._kicks, []
        s = self.s.copy() if kicks else self.s
        for body, j in kicks:
            if body == "bar":
                s[3:6] += np.array(j) / self.plant.load_mass
            else:
                k = int(body[-1]) - 1
                s[24 + 3 * k : 27 + 3 * k] += np.array(j) / self.bodies[k].mass
        u = np.array([float(p) for motors in pwm for p in motors[:4]])
        x = self._step(s, u, self.t, self.frame, self.substeps, self._c, self._imu)
        elastic.project_rotation(x)
        self.s = x
        self.t += self.frame

    def sensors(self, k: int) -> bytes:
        """Vehicle k's JSON reply (`json_link.sensor_json`): the world time, its gyro and
        specific force (body FRD, with the config's noise), position and velocity NED about
        the arena's origin, its attitude."""
        s, o = self.s, _BODY + N_BODY * k
        imu = self._imu[6 * k : 6 * k + 6]
        if self._noise is not None:
            imu = imu + self._rng.standard_normal(6) * self._noise
        p = s[18 + 3 * k : 21 + 3 * k].tolist()
        v = s[24 + 3 * k : 27 + 3 * k].tolist()
        return sensor_json(
            self.t,
            imu[:3].tolist(),
            imu[3:].tolist(),
            (p[1], p[0], -p[2]),
            (v[1], v[0], -v[2]),
            (s[o + 3], s[o], s[o + 1], s[o + 2]),
        )

    def truth(self, t: float = 0.0) -> Mapping[str, tuple[tuple[float, ...], tuple[float, ...]]]:
        """The poses {"bar", "uav1", "uav2": (position m, quaternion x, y, z, w)}, world ENU
        (vehicles: body FLU); safe from another thread (the QTM server's `truth`)."""
        s = self.s  # replaced whole by each step: one snapshot
        rot = s[6:15].reshape(3, 3)
        out: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
            "bar": (
                tuple(float(a) for a in s[0:3]),
                quat_from_axes_xz(tuple(rot[:, 0]), tuple(rot[:, 2])),
            )
        }
        for k in range(2):
            o = _BODY + N_BODY * k
            r_enu = _NED_OF_ENU @ quat_to_matrix(s[o : o + 4]) @ _FRD_OF_FLU
            q = matrix_to_quat(r_enu)
            out[f"uav{k + 1}"] = (
                tuple(float(a) for a in s[18 + 3 * k : 21 + 3 * k]),
                (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            )
        return out

    def serve(
        self,
        ports: Sequence[JsonPort],
        stop: threading.Event,
        duration: float | None = None,
        alive: Callable[[], bool] = lambda: True,
        clock: Callable[[], float] = time.monotonic,
    ) -> LockstepStats:
        """Serve the firmware processes' JSON interfaces (ports[k]: vehicle k) in lockstep
        until `stop` is set, `duration` s of wall time pass or `alive()` turns False: when
        every port has a frame, one `advance` with their PWM, then each its `sensors`."""
        pending: list[tuple[float, tuple[int, ...]] | None] = [None] * len(ports)
        waits: list[list[float]] = [[] for _ in ports]
        compute: list[float] = []
        start = clock()
        first: float | None = None
        t_world0 = self.t
        next_check = start
        while not stop.is_set():
            now = clock()
            if duration is not None and now - start >= duration:
                break
            if now >= next_check:
                next_check = now + 0.5
                if not alive():
                    break
            ready, _, _ = select.select(ports, [], [], 0.05)
            arrived = clock()
            for port in ready:
                frame = port.receive()
                if frame is not None:
                    i = ports.index(port)
                    pending[i] = (arrived, frame.pwm)
            if any(p is None for p in pending):
                continue
            if first is None:
                first = arrived
                t_world0 = self.t
            began = clock()
            self.advance([p[1] for p in pending if p is not None])
            for i, port in enumerate(ports):
                port.reply(self.sensors(i))
            done = clock()
            compute.append(done - began)
            for i, p in enumerate(pending):
                if p is not None:
                    waits[i].append(done - p[0])
            pending = [None] * len(ports)
        wall = clock() - (first if first is not None else start)
        return LockstepStats(
            steps=len(compute),
            wall=wall,
            world=self.t - t_world0,
            wait=tuple(
                (*_percentiles(w), float(np.mean(np.asarray(w) > 1e-3)) if w else math.nan)
                for w in waits
            ),
            compute=_percentiles(compute),
            malformed=tuple(p.malformed for p in ports),
            resent=tuple(p.resent for p in ports),
        )
