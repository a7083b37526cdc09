"""The world ArduPilot's own firmware flies: the project's bar, cables, floor and battery (the
elastic plant of T (1)-(2) with ground contact, sitl/model/elastic.py) with each vehicle a
6-DoF rigid body with four rotors (sitl/model/quad6dof.py), serving the JSON physics
interface of one firmware process per vehicle (sitl/firmware/json_link.py) in lockstep: one
world step when both have sent their frame, then each its sensors.

The vehicles' translation is the elastic plant's own robot equation, m v' = T r - f - d v +
contact (`elastic.derivative_flat`, r the body's up axis and T the sum of its rotors'
thrusts), so the bar, the cables and the floor are the same equations as the Python vehicles'
world; the rotation and the rotors are the body's. The whole step is one compiled kernel
(`world_step`): the rotors' commands from the PWM, RK4 over the frame in `substeps`, the
quaternions renormalised and R_L brought back to SO(3) (one Newton step of the polar
decomposition, R (3 I - R^T R) / 2), then the IMU.

State (one float array, `N_STATE`): the elastic plant's first 30 floats (`elastic.to_flat`:
load, robot positions and velocities, world ENU), then per vehicle its body (q FRD -> NED,
w FRD, rotor thrusts; `quad6dof.N_BODY`). The firmware sees NED about the arena's origin and
body FRD; the mocap sees world ENU and the body FLU (x forward, z up).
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

from mocap.geometry import matrix_to_quat, quat_from_axes_xz
from sitl.config import WorldConfig
from sitl.firmware.json_link import JsonPort, sensor_json
from sitl.model import elastic
from sitl.model.compiled import compiled
from sitl.model.elastic import derivative_flat
from sitl.model.params import MAX_CONTACT_STEP, elastic_params, quad_params
from sitl.model.quad6dof import (
    N_BODY,
    N_CONST,
    body_derivative,
    body_up,
    compiled_body,
    level_quaternion,
    quad_constants,
    rotor_thrust,
    specific_force,
)

__all__ = ["N_STATE", "FirmwareWorld", "LockstepStats", "world_derivative", "world_step"]

_BODY = 30  # offset of vehicle 0's body; vehicle k's at _BODY + N_BODY k
N_STATE = _BODY + 2 * N_BODY
"""Floats in the world's state."""
_NED_OF_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FRD_OF_FLU = np.diag([1.0, -1.0, -1.0])


def world_derivative(
    s: np.ndarray, cmd: np.ndarray, ce: np.ndarray, cq: np.ndarray, d: np.ndarray
) -> None:
    """d = the time derivative of the world state s with the rotors driven toward cmd (8,
    N, vehicle 0's four then vehicle 1's); ce: `elastic.plant_constants`, cq: (2, N_CONST)
    `quad6dof.quad_constants`."""
    xe = np.empty(36)
    ue = np.zeros(14)
    for i in range(30):
        xe[i] = s[i]
    for k in range(2):
        o = _BODY + N_BODY * k
        ux, uy, uz = body_up(s, o)
        xe[30 + 3 * k], xe[31 + 3 * k], xe[32 + 3 * k] = ux, uy, uz
        ue[2 + 3 * k], ue[3 + 3 * k], ue[4 + 3 * k] = ux, uy, uz
        ue[k] = ((s[o + 7] + s[o + 8]) + s[o + 9]) + s[o + 10]
    de = derivative_flat(xe, ue, ce)
    for i in range(30):
        d[i] = de[i]
    g = ce[0]
    for k in range(2):
        depth = ce[29] - s[20 + 3 * k]  # below the landing gear's rest height
        gear = 0.0
        if depth > 0.0:
            gear = ce[25] * depth / (cq[k, 0] * g)
            gear = 1.0 if gear > 1.0 else gear
        body_derivative(s, _BODY + N_BODY * k, cmd, 4 * k, cq[k], gear, d)


def world_step(
    s: np.ndarray,
    pwm: np.ndarray,
    t: float,
    h: float,
    substeps: int,
    ce: np.ndarray,
    cq: np.ndarray,
    imu: np.ndarray,
) -> np.ndarray:
    """One firmware frame of h s from time t: the rotors' commands from pwm (8, us; held over
    the frame), `substeps` RK4 steps, the quaternions renormalised, R_L projected; returns
    the new state and writes imu (12,): per vehicle its gyro (rad/s) and specific force
    (m/s^2), body FRD, at the frame's end."""
    n = s.size
    cmd = np.empty(8)
    for k in range(2):
        for i in range(4):
            cmd[4 * k + i] = rotor_thrust(pwm[4 * k + i], t, cq[k])
    x = s.copy()
    y = np.empty(n)
    k1, k2, k3, k4 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    dt = h / substeps
    for _ in range(substeps):
        world_derivative(x, cmd, ce, cq, k1)
        for i in range(n):
            y[i] = x[i] + 0.5 * dt * k1[i]
        world_derivative(y, cmd, ce, cq, k2)
        for i in range(n):
            y[i] = x[i] + 0.5 * dt * k2[i]
        world_derivative(y, cmd, ce, cq, k3)
        for i in range(n):
            y[i] = x[i] + dt * k3[i]
        world_derivative(y, cmd, ce, cq, k4)
        for i in range(n):
            x[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for k in range(2):
            o = _BODY + N_BODY * k
            norm = math.sqrt(x[o] ** 2 + x[o + 1] ** 2 + x[o + 2] ** 2 + x[o + 3] ** 2)
            for i in range(4):
                x[o + i] = x[o + i] / norm
        _project(x)
    world_derivative(x, cmd, ce, cq, k1)
    for k in range(2):
        o = _BODY + N_BODY * k
        imu[6 * k], imu[6 * k + 1], imu[6 * k + 2] = x[o + 4], x[o + 5], x[o + 6]
        a = 24 + 3 * k
        fx, fy, fz = specific_force(x, o, k1[a], k1[a + 1], k1[a + 2], ce[0])
        imu[6 * k + 3], imu[6 * k + 4], imu[6 * k + 5] = fx, fy, fz
    return x


def _project(x: np.ndarray) -> None:
    """R_L (x[6:15], row-major) <- R (3 I - R^T R) / 2: one Newton step toward the nearest
    rotation (the polar factor), exact to second order in R's error."""
    m = np.empty(9)
    for i in range(3):
        for j in range(3):
            m[3 * i + j] = x[6 + i] * x[6 + j] + x[9 + i] * x[9 + j] + x[12 + i] * x[12 + j]
    r = np.empty(9)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                a = (3.0 if k == j else 0.0) - m[3 * k + j]
                acc += x[6 + 3 * i + k] * a
            r[3 * i + j] = 0.5 * acc
    for i in range(9):
        x[6 + i] = r[i]


@functools.cache
def compiled_world_step() -> Callable[..., np.ndarray]:
    """`world_step` compiled, with the plant's and the bodies' kernels."""
    body = compiled_body()
    derivative = compiled(
        world_derivative,
        body_up=body.body_up,
        body_derivative=body.body_derivative,
        derivative_flat=elastic.compiled_derivative(),
    )
    return compiled(
        world_step,
        rotor_thrust=body.rotor_thrust,
        world_derivative=derivative,
        specific_force=body.specific_force,
        _project=compiled(_project),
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
    plain: run the kernel's plain Python (the same equations, for tests).
    """

    def __init__(self, cfg: WorldConfig, plain: bool = False) -> None:
        self.cfg = cfg
        self.rate = int(cfg.sim.firmware.rate_hz)
        self.frame = 1.0 / self.rate
        self.plant = elastic_params(cfg, ground=True)
        self.substeps = max(1, math.ceil(self.frame / MAX_CONTACT_STEP - 1e-9))
        self.bodies = (quad_params(cfg, 0), quad_params(cfg, 1))
        self._ce = elastic.plant_constants(self.plant)
        self._cq = np.array([quad_constants(b) for b in self.bodies])
        assert self._cq.shape[1] == N_CONST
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
        self._step = world_step if plain else compiled_world_step()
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
        self.s = self._step(s, u, self.t, self.frame, self.substeps, self._ce, self._cq, self._imu)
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
            s[o : o + 4].tolist(),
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
            w, x, y, z = s[o : o + 4]
            r_ned = np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                ]
            )
            r_enu = _NED_OF_ENU @ r_ned @ _FRD_OF_FLU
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
