"""The real-time world behind ``python -m sitl``: the elastic-cable plant with ground contact
(Tognon et al. (1)-(2), sitl/model/elastic.py, attitude-loop robots P&D (36)) stepped at a fixed
rate paced to the wall clock, each vehicle served as a `SimArduCopter` MAVLink endpoint and
the truth offered to the emulated QTM server.

Per step, for each vehicle, its firmware's motor targets (`SimArduCopter.status().output`,
sitl/model/arducopter_firmware.py): disarmed, motors stopped or idling -> zero thrust;
manual throttle (STABILIZE) -> the motor throttle through `delivered_thrust` along
`thrust_direction` of the roll and pitch targets; an altitude-controller climb rate (LAND,
``ModeLand::nogps_run``) -> a PI on vertical speed toward that rate (0 during the failsafe's
pause, -LAND_SPEED after), the thrust along the level-or-pilot-lean attitude target with no
horizontal damping (LAND has no position source), never above the spool's limit. The
world starts as a real flight: disarmed, everything at rest on the floor, cables slack
(`elastic.on_floor_state`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from mocap.geometry import ned_euler, quat_from_axes_xz, quat_from_z_heading
from sitl.config import VehicleConfig, WorldConfig
from sitl.model import elastic
from sitl.model.arducopter import (
    battery_voltage,
    delivered_thrust,
    thrust_direction,
)
from sitl.model.params import battery_params, elastic_params, elastic_step, vehicle_params
from sitl.wire.mavlink_vehicle import SimArduCopter

__all__ = [
    "RealtimeWorld",
    "RunStats",
    "vehicle_bind",
]

_E3 = np.array([0.0, 0.0, 1.0])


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
    """

    def __init__(
        self,
        cfg: WorldConfig,
        vehicles: Sequence[SimArduCopter],
        clock: Callable[[], float] = time.monotonic,
        step: float | None = None,
        max_lag: float = 0.1,
    ) -> None:
        self.cfg = cfg
        self.vehicles = tuple(vehicles)
        self.params = elastic_params(cfg, ground=True)  # the world starts on the floor
        self.step_size = elastic_step(cfg.sim, self.params) if step is None else step
        self._clock = clock
        self.vehicle_params = vehicle_params(cfg)
        self.battery = battery_params(cfg.sim)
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
        self._kicks: list[tuple[str, tuple[float, ...]]] = []
        self._publish()

    def kick(self, body: str, impulse: Sequence[float]) -> None:
        """An impulse disturbance (N s, world) on "bar" (at its centre of mass), "uav1" or
        "uav2", applied before the next step (queued: safe from the control thread), as the
        fast simulation's `rigid_world.Impulse`. ValueError for another body."""
        if body not in ("bar", "uav1", "uav2") or len(impulse) != 3:
            raise ValueError(f"impulse: body {body!r} is not bar, uav1 or uav2 (3 components)")
        if not all(math.isfinite(float(j)) for j in impulse):
            raise ValueError("impulse: components must be finite")
        self._kicks.append((body, tuple(float(j) for j in impulse)))

    # --- physics ----------------------------------------------------------------------------
    def _inputs(self) -> elastic.ElasticInputs:
        thrust = np.zeros(2)
        direction = np.tile(_E3, (2, 1))
        for i, sim in enumerate(self.vehicles[:2]):
            out = sim.status().output
            m, g = self.params.robot_masses[i], self.params.gravity
            if not out.armed:
                self._land_i[i] = 0.0
                self._last_thrust[i] = 0.0
                continue
            direction[i] = thrust_direction(out.roll, out.pitch, self._heading[i])
            self._heading[i] -= out.yaw_rate * self.step_size  # NED yaw rate -> ENU
            if out.climb_rate is None:
                thrust[i] = delivered_thrust(
                    out.throttle, self.t, self.vehicle_params[i], self.battery
                )
                self._land_i[i] = thrust[i] - m * g
            else:
                thrust[i] = self._altitude_controller(i, out.climb_rate, direction[i][2])
                full = delivered_thrust(1.0, self.t, self.vehicle_params[i], self.battery)
                thrust[i] = min(thrust[i], out.throttle_limit * full)
                sim.firmware.note_throttle(thrust[i] / max(full * out.compensation, 1e-9))
            self._last_thrust[i] = thrust[i]
        return elastic.ElasticInputs(thrust=thrust, direction=direction)

    def _altitude_controller(self, i: int, climb_rate: float, cos_tilt: float) -> float:
        """ArduCopter's vertical position controller as a PI on vertical speed (m/s, up)
        toward `climb_rate`; thrust (N) along the tilted axis, divided by the tilt's cosine
        (the throttle's angle boost), the integral starting at the last manual thrust. The
        velocity gain is the firmware's PSC_VELZ_P default, 5 1/s (POSCONTROL_VEL_Z_P,
        libraries/AC_AttitudeControl/AC_PosControl.cpp); its faster acceleration loop is
        taken as exact. (With 3 1/s LAND's 0.5 m/s was still a transient over a 0.8 m
        descent: 0.42-0.49 m/s against the firmware's 0.53-0.57.)"""
        m, g = self.params.robot_masses[i], self.params.gravity
        err = climb_rate - float(self.state.v_robots[i][2])
        self._land_i[i] += 2.0 * m * err * self.step_size
        vertical = max(m * (g + 5.0 * err) + self._land_i[i], 0.0)
        return vertical / max(cos_tilt, 0.1)

    def advance(self) -> None:
        """One physics step (after any queued `kick`); then the vehicles get their state back."""
        while self._kicks:
            body, j = self._kicks.pop(0)
            s = self.state
            if body == "bar":
                self.state = replace(s, v_load=s.v_load + np.array(j) / self.params.load_mass)
            else:
                i = int(body[-1]) - 1
                v = s.v_robots.copy()
                v[i] += np.array(j) / self.params.robot_masses[i]
                self.state = replace(s, v_robots=v)
        self.state = elastic.step(self.state, self._inputs(), self.step_size, self.params, self.t)
        self.t += self.step_size
        self._feedback()

    def _on_ground(self, i: int) -> bool:
        p, v = self.state.p_robots[i], self.state.v_robots[i]
        rest = self.params.vehicle_rest_height
        return bool(p[2] <= rest + 0.02 and abs(v[2]) < 0.2)

    def _feedback(self) -> None:
        volts = battery_voltage(self.t, self.battery)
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
        return quat_from_z_heading(self.state.thrust_dirs[i].tolist(), self._heading[i])

    def _publish(self) -> None:
        s = self.state
        bar_q = quat_from_axes_xz(tuple(s.rot_load[:, 0]), tuple(s.rot_load[:, 2]))
        truth: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
            "bar": (tuple(float(a) for a in s.p_load), bar_q)
        }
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

    def run(
        self, stop: threading.Event, duration: float | None = None, frozen: bool = False
    ) -> RunStats:
        """Step in real time until `stop` is set (or `duration` s): serve every vehicle, step
        the plant as many times as the wall clock asks (skipping ahead past `max_lag`).
        `frozen`: the plant is not stepped (it stays as it starts, the vehicles get its state
        once) and the vehicles are served at about 1 kHz (for measuring a ground station's own
        cost without the physics' load)."""
        start = self._clock()
        sim_start = self.t
        if frozen:
            self._feedback()
        while not stop.is_set():
            now = self._clock()
            if duration is not None and now - start >= duration:
                break
            for v in self.vehicles:
                v.service()
            if frozen:
                stop.wait(0.001)
                continue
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
