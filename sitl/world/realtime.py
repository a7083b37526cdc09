"""The real-time world behind ``python -m sitl``: the elastic-cable plant with ground contact
(Tognon et al. (1)-(2), sitl/model/elastic.py, attitude-loop robots P&D (36)) stepped at a fixed
rate paced to the wall clock, each vehicle served as a `SimArduCopter` MAVLink endpoint and
the truth offered to the emulated QTM server.

Per step, for each vehicle: disarmed -> zero thrust; STABILIZE -> the RC channels through
sitl/model/arducopter.py (`stabilize_targets`, `thrust_direction`, `delivered_thrust`); LAND -> a
descent controller on the vehicle's own state (vertical speed -LAND_SPEED by a PI on
thrust, horizontal velocity damped by tilting, at most 10 deg), as ArduCopter's LAND without
GPS with centred sticks. The world starts as a real flight: disarmed, everything at rest on
the floor, cables slack (`elastic.on_floor_state`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from sitl.config import SimConfig, VehicleConfig, WorldConfig
from sitl.model import elastic
from sitl.model.arducopter import (
    ArduCopterParams,
    BatteryParams,
    RcChannelMap,
    battery_voltage,
    delivered_thrust,
    stabilize_targets,
    thrust_direction,
)
from sitl.wire.mavlink_vehicle import SimArduCopter, ned_euler
from sitl.world.rigid_world import quat_from_axes_xz

__all__ = [
    "RealtimeWorld",
    "RunStats",
    "arducopter_params",
    "elastic_params",
    "sim_vehicle_params",
    "vehicle_bind",
]

_E3 = np.array([0.0, 0.0, 1.0])
MAX_CONTACT_STEP = 0.002  # s: RK4 with the floor's penalty contact (elastic.py: <= ~4e-3)


def arducopter_params(v: VehicleConfig, thrust_max: float | None = None) -> ArduCopterParams:
    """sitl.model.arducopter parameters of one configured vehicle."""

    def ch(c: object) -> RcChannelMap:
        return RcChannelMap(c.channel, c.min, c.trim, c.max, c.reversed, c.dead_zone)

    return ArduCopterParams(
        roll=ch(v.rc.roll),
        pitch=ch(v.rc.pitch),
        throttle=ch(v.rc.throttle),
        yaw=ch(v.rc.yaw),
        angle_max=v.angle_max,
        hover_throttle=v.hover_throttle,
        thrust_max=v.thrust_max if thrust_max is None else thrust_max,
        pilot_yaw_rate=v.pilot_yaw_rate,
    )


def sim_vehicle_params(
    vehicles: Sequence[VehicleConfig], sim: SimConfig
) -> tuple[ArduCopterParams, ...]:
    """The simulated vehicles' truth (issue 16's minimal `sim.vehicles`, to merge with 13a):
    vehicles[k] with MOT_THST_HOVER from sim.vehicles[k].params and thrust_max from
    sim.vehicles[k].thrust_max, else sim.thrust_max[k], else vehicles[k] itself. The law's
    actuation keeps using vehicles[k] (the config's belief)."""
    out = []
    for k, v in enumerate(vehicles):
        truth = sim.vehicles[k] if k < len(sim.vehicles) else None
        thrust = sim.thrust_max[k] if sim.thrust_max is not None else None
        if truth is not None and truth.thrust_max is not None:
            thrust = truth.thrust_max
        p = arducopter_params(v, thrust)
        if truth is not None and "MOT_THST_HOVER" in truth.params:
            p = replace(p, hover_throttle=float(truth.params["MOT_THST_HOVER"]))
        out.append(p)
    return tuple(out)


def elastic_params(cfg: WorldConfig) -> elastic.ElasticParams:
    """The elastic plant of a world config: the true bar (sim.bar_mass, inertia scaled from
    system.bar_inertia), cables of stiffness sim.cable_stiffness and rest length l_i,
    attitude-loop robots, the floor on."""
    s, sim = cfg.system, cfg.sim
    lengths = sim.cable_lengths or s.cable_lengths
    masses = sim.vehicle_masses or s.vehicle_masses
    d1, d2 = s.attachments
    J = s.bar_inertia * (sim.bar_mass / 0.33 if sim.bar_mass > 0 else 1.0)
    return elastic.ElasticParams(
        gravity=s.gravity,
        load_mass=max(sim.bar_mass, 1e-3),
        load_inertia=(max(J * 1e-3, 1e-5), J, J),
        load_damping=sim.bar_damping,
        attachments=((d1, 0.0, 0.0), (d2, 0.0, 0.0)),
        stiffness=(sim.cable_stiffness, sim.cable_stiffness),
        rest_lengths=tuple(lengths),
        robot_model="attitude_loop",
        robot_masses=tuple(masses),
        attitude_gain=sim.attitude_gain or s.attitude_gain,
        ground=True,
    )


def vehicle_bind(v: VehicleConfig, k: int) -> tuple[str, int]:
    """Where simulated vehicle k (1-based) listens: the host:port of its ``udpout:`` link,
    else 127.0.0.1:14560+k."""
    for prefix in ("udpout:", "udp:"):
        if v.link.startswith(prefix):
            host, _, port = v.link[len(prefix) :].rpartition(":")
            if port.isdigit():
                return host or "127.0.0.1", int(port)
    return "127.0.0.1", 14560 + k


@dataclass(frozen=True)
class RunStats:
    """Pacing of the real-time loop: steps taken, steps skipped when the loop fell more than
    `max_lag` behind, and the worst lag seen (s)."""

    steps: int
    skipped: int
    worst_lag: float


class RealtimeWorld:
    """The elastic plant and its MAVLink vehicles, stepped at `step` s paced to `clock`.

    Parameters
    ----------
    cfg: the world config (system, vehicles, sim).
    vehicles: one `SimArduCopter` per configured vehicle, in order (uav1, uav2).
    clock: monotonic wall clock, s.
    step: physics step, s (default min(sim.step, 2 ms): the floor contact needs it).
    land_speed: LAND_SPEED, m/s (ArduCopter default 0.5).
    """

    def __init__(
        self,
        cfg: WorldConfig,
        vehicles: Sequence[SimArduCopter],
        clock: Callable[[], float] = time.monotonic,
        step: float | None = None,
        land_speed: float = 0.5,
        max_lag: float = 0.1,
    ) -> None:
        self.cfg = cfg
        self.vehicles = tuple(vehicles)
        self.params = elastic_params(cfg)
        self.step_size = min(cfg.sim.step, MAX_CONTACT_STEP) if step is None else step
        self._clock = clock
        self._vp = sim_vehicle_params(cfg.vehicles, cfg.sim)
        b = cfg.sim.battery
        self._battery = BatteryParams(
            b.thrust_loss_per_minute, b.voltage_full, b.voltage_empty, b.capacity_minutes
        )
        self.land_speed = land_speed
        self.max_lag = max_lag
        self.state = elastic.on_floor_state(self.params)
        self.t = 0.0
        self._heading = [float(h) for h in cfg.sim.headings]
        self._land_i = [0.0, 0.0]
        self._last_thrust = [0.0, 0.0]
        self._truth: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {}
        self._steps = 0
        self._skipped = 0
        self._worst = 0.0
        self._publish()

    # --- physics ----------------------------------------------------------------------------
    def _inputs(self) -> elastic.ElasticInputs:
        thrust = np.zeros(2)
        direction = np.tile(_E3, (2, 1))
        for i, sim in enumerate(self.vehicles[:2]):
            st = sim.status()
            if not st.armed:
                self._land_i[i] = 0.0
                self._last_thrust[i] = 0.0
                continue
            if st.mode == "LAND":
                thrust[i], direction[i] = self._land(i)
            else:
                tg = stabilize_targets(st.channels, self._vp[i])
                thrust[i] = delivered_thrust(tg.throttle, self.t, self._vp[i], self._battery)
                direction[i] = thrust_direction(tg.roll, tg.pitch, self._heading[i])
                self._heading[i] -= tg.yaw_rate * self.step_size  # NED yaw rate -> ENU
                self._land_i[i] = thrust[i] - self.params.robot_masses[i] * self.params.gravity
            self._last_thrust[i] = thrust[i]
        return elastic.ElasticInputs(thrust=thrust, direction=direction)

    def _land(self, i: int) -> tuple[float, np.ndarray]:
        """LAND: PI on vertical speed toward -land_speed, horizontal velocity damped."""
        m, g = self.params.robot_masses[i], self.params.gravity
        v = self.state.v_robots[i]
        err = -self.land_speed - v[2]
        self._land_i[i] += 2.0 * m * err * self.step_size
        vertical = max(m * (g + 3.0 * err) + self._land_i[i], 0.0)
        lateral = -1.0 * m * v[:2]
        limit = vertical * math.tan(math.radians(10.0))
        norm = float(np.hypot(*lateral))
        if norm > limit:
            lateral *= limit / max(norm, 1e-12)
        force = np.array([lateral[0], lateral[1], vertical])
        total = float(np.linalg.norm(force))
        thrust_max = self._vp[i].thrust_max
        return min(total, thrust_max), force / max(total, 1e-12) if total > 0 else _E3

    def advance(self) -> None:
        """One physics step; then the vehicles get their state back."""
        self.state = elastic.step(self.state, self._inputs(), self.step_size, self.params, self.t)
        self.t += self.step_size
        self._feedback()

    def _on_ground(self, i: int) -> bool:
        p, v = self.state.p_robots[i], self.state.v_robots[i]
        rest = self.params.vehicle_rest_height
        return bool(p[2] <= rest + 0.02 and abs(v[2]) < 0.2)

    def _feedback(self) -> None:
        volts = battery_voltage(self.t, self._battery)
        for i, sim in enumerate(self.vehicles[:2]):
            q = self._vehicle_quat(i)
            p, v = self.state.p_robots[i], self.state.v_robots[i]
            sim.set_state(
                ned_euler(q),
                self._on_ground(i),
                volts,
                position_ned=(p[1], p[0], -p[2]),  # ENU -> NED
                velocity_ned=(v[1], v[0], -v[2]),
            )
        self._publish()

    def _vehicle_quat(self, i: int) -> tuple[float, float, float, float]:
        r = self.state.thrust_dirs[i]
        h = self._heading[i]
        fwd = np.array([math.cos(h), math.sin(h), 0.0])
        x = fwd - float(fwd @ r) * r
        x /= np.linalg.norm(x)
        return quat_from_axes_xz(tuple(x), tuple(r))

    def _publish(self) -> None:
        s = self.state
        bar_q = quat_from_axes_xz(tuple(s.rot_load[:, 0]), tuple(s.rot_load[:, 2]))
        truth = {"bar": (tuple(float(a) for a in s.p_load), bar_q)}
        for i in range(2):
            truth[f"uav{i + 1}"] = (tuple(float(a) for a in s.p_robots[i]), self._vehicle_quat(i))
        self._truth = truth  # replaced whole: readers in other threads see one snapshot

    def truth(self, t: float = 0.0) -> Mapping[str, tuple[tuple[float, ...], tuple[float, ...]]]:
        """Latest poses {"bar", "uav1", "uav2": (position m, quaternion x, y, z, w)};
        thread-safe (the QTM server's `truth` callback)."""
        return self._truth

    # --- pacing -----------------------------------------------------------------------------
    def stats(self) -> RunStats:
        """Pacing counters so far."""
        return RunStats(self._steps, self._skipped, self._worst)

    def run(self, stop: threading.Event, duration: float | None = None) -> RunStats:
        """Step in real time until `stop` is set (or `duration` s): serve every vehicle, step
        the plant as many times as the wall clock asks (skipping ahead past `max_lag`)."""
        start = self._clock()
        sim_start = self.t
        while not stop.is_set():
            now = self._clock()
            if duration is not None and now - start >= duration:
                break
            for v in self.vehicles:
                v.service()
            due = sim_start + (now - start)
            lag = due - self.t
            self._worst = max(self._worst, lag)
            if lag > self.max_lag:
                n_skip = int((lag - self.step_size) / self.step_size)
                self._skipped += n_skip
                sim_start -= n_skip * self.step_size
                due -= n_skip * self.step_size
            while self.t + self.step_size <= due + 1e-12:
                self.advance()
                self._steps += 1
            wait = self.t + self.step_size - due
            if wait > 0:
                stop.wait(min(wait, 0.01))
        return self.stats()
