"""The admittance law's assembly in the product: held mission targets, the elastic world of
`sim.plant: elastic`, and the ``/tognon`` log channel (T Section VI, Fig. 6; docs/tognon.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from groundstation.analysis.tognon import LoadPose, pitch_yaw, storage_function
from groundstation.config import Config, Mission
from groundstation.control.admittance import AdmittanceParams, admittance_params, equilibrium_forces
from groundstation.loop import Tick
from groundstation.signals import Setpoint
from sitl.model import elastic
from sitl.model.arducopter import BatteryParams
from sitl.world.elastic_world import ElasticWorld, ElasticWorldParams
from sitl.world.realtime import sim_vehicle_params
from sitl.world.rigid_world import Impulse

__all__ = [
    "MAX_CONTACT_STEP",
    "TargetSetpoints",
    "TognonRecorder",
    "build_elastic_world",
    "elastic_plant_params",
    "pose_of_axis",
    "tognon_record",
]

MAX_CONTACT_STEP = 0.002  # s: RK4 with floor contact (sitl/model/elastic.py)
_E3 = np.array([0.0, 0.0, 1.0])


class TargetSetpoints:
    """The mission's targets held, not blended: from each target's time its position and
    direction (None keeps the previous). The admittance law moves its forcing input from the
    old π̄_A to the new one by (19) itself, so the set-point may jump."""

    def __init__(self, mission: Mission) -> None:
        self.times: list[float] = []
        self.values: list[tuple[np.ndarray, np.ndarray]] = []
        p = n = None
        for tg in mission.targets:
            p = np.asarray(tg.position, dtype=float) if tg.position is not None else p
            if tg.direction is not None:
                d = np.asarray(tg.direction, dtype=float)
                n = d / np.linalg.norm(d)
            self.times.append(tg.t)
            self.values.append((p, n))

    def __call__(self, t: float) -> Setpoint:
        k = max(0, int(np.searchsorted(self.times, t, side="right")) - 1)
        p, n = self.values[k]
        return Setpoint(t, p, n)

    def rate(self, t: float) -> None:
        """Held targets have no rate (the law does not use one)."""
        return None


def pose_of_axis(position: Any, axis: Any) -> LoadPose:
    """The load pose with axis R e1 = `axis` and roll 0 (ZYX: R = Rz(yaw) Ry(pitch))."""
    n = np.asarray(axis, dtype=float)
    n = n / np.linalg.norm(n)
    pitch = -math.asin(max(-1.0, min(1.0, float(n[2]))))
    yaw = math.atan2(float(n[1]), float(n[0]))
    return LoadPose(np.asarray(position, dtype=float), elastic.rotation_zyx(0.0, pitch, yaw))


def elastic_plant_params(config: Config) -> elastic.ElasticParams:
    """The elastic plant's truth: `sim.elastic`, its nulls filled from `sim` and `system`
    (bar mass, inertia (J/1000, J, J) from system.bar_inertia, damping sim.bar_damping,
    attachments system.attachments along the load's x, stiffness sim.cable_stiffness,
    rest lengths and vehicle masses from sim or system). Vehicles are attitude-loop robots."""
    s, sim, e = config.system, config.sim, config.sim.elastic
    d1, d2 = s.attachments
    J = s.bar_inertia
    return elastic.ElasticParams(
        gravity=s.gravity,
        load_mass=e.load_mass or max(sim.bar_mass, 1e-3),
        load_inertia=e.load_inertia or (max(J * 1e-3, 1e-5), J, J),
        load_damping=e.load_damping or sim.bar_damping,
        attachments=e.attachments or ((d1, 0.0, 0.0), (d2, 0.0, 0.0)),
        stiffness=e.stiffness or (sim.cable_stiffness, sim.cable_stiffness),
        rest_lengths=e.rest_lengths or tuple(sim.cable_lengths or s.cable_lengths),
        cable_damping=e.cable_damping,
        robot_model="attitude_loop",
        robot_masses=tuple(sim.vehicle_masses or s.vehicle_masses),
        robot_drag=e.robot_drag,
        attitude_gain=sim.attitude_gain or s.attitude_gain,
        ground=e.ground,
        ground_stiffness=e.ground_stiffness,
        ground_damping=e.ground_damping,
        friction=e.friction,
        friction_speed=e.friction_speed,
        vehicle_rest_height=e.vehicle_rest_height,
        load_rest_height=e.load_rest_height,
    )


def _internal_force(config: Config) -> float:
    c = config.controller
    return c.admittance.internal_force if c.type == "admittance" else 0.0


def build_elastic_world(config: Config, mission: Mission) -> ElasticWorld:
    """The elastic world of `sim.plant: elastic`, at rest at `sim.elastic.initial` (default:
    the mission's first target with roll 0) with the robots where the cable forces f̄ of
    T (8) for the initial internal force put them (T (7)), each vehicle holding the thrust
    that balances its cable until the loop's first command."""
    sim, e = config.sim, config.sim.elastic
    plant = elastic_plant_params(config)
    b = sim.battery
    params = ElasticWorldParams(
        elastic=plant,
        vehicles=sim_vehicle_params(config.vehicles, sim),  # type: ignore[arg-type]
        battery=BatteryParams(
            b.thrust_loss_per_minute, b.voltage_full, b.voltage_empty, b.capacity_minutes
        ),
        headings=sim.headings,
        step=min(sim.step, MAX_CONTACT_STEP) if plant.ground else sim.step,
        robot_model=e.robot_model,
        impulses=tuple(Impulse(d.t, d.body, d.impulse) for d in mission.disturbances),
    )
    t_L = _internal_force(config)
    if e.initial is None:
        first = mission.targets[0]
        pose = pose_of_axis(first.position, first.direction)
        offsets = None
    else:
        ini = e.initial
        pose = LoadPose.from_euler(np.array(ini.position), *ini.euler_zyx)
        t_L = t_L if ini.internal_force is None else ini.internal_force
        offsets = np.asarray(ini.robot_offsets, dtype=float)
    axis = pose.axis
    sign = np.array([[1.0], [-1.0]])
    forces = 0.5 * plant.load_mass * plant.gravity * _E3 + t_L * sign * axis  # T (8)
    return ElasticWorld.at_rest(params, pose.position, pose.rotation, forces, offsets)


def tognon_record(
    world: ElasticWorld, setpoint: Setpoint, law: AdmittanceParams | None = None
) -> dict[str, Any]:
    """One ``/tognon`` message (plant truth; T's ZYX pitch/yaw): load position and pitch/yaw
    with the set-point's, Fig. 6's errors (|p_L - p̄_L| and |pitch err| + |yaw err|), robot
    positions, the cable forces f_i on the load and the internal force ½(f_1 - f_2)ᵀ R_L e1,
    and, given the law, the storage function V of (18) w.r.t. the set-point."""
    x = world.plant
    plant = world.params.elastic
    f = elastic.cable_forces(x, plant)
    axis = x.rot_load[:, 0]
    pitch, yaw = (float(a) for a in pitch_yaw(x.rot_load))
    desired = pose_of_axis(setpoint.p, setpoint.n)
    pitch_d, yaw_d = (float(a) for a in pitch_yaw(desired.rotation))
    dyaw = math.remainder(yaw - yaw_d, 2.0 * math.pi)
    msg: dict[str, Any] = {
        "load": {
            "position": _xyz(x.p_load),
            "velocity": _xyz(x.v_load),
            "pitch": pitch,
            "yaw": yaw,
            "axis": _xyz(axis),
        },
        "setpoint": {"position": _xyz(desired.position), "pitch": pitch_d, "yaw": yaw_d},
        "position_error": float(np.linalg.norm(x.p_load - desired.position)),
        "attitude_error": abs(pitch - pitch_d) + abs(dyaw),
        "robots": [_xyz(p) for p in x.p_robots],
        "cable_forces": [_xyz(fi) for fi in f],
        "tensions": [float(np.linalg.norm(fi)) for fi in f],
        "internal_force": float(0.5 * (f[0] - f[1]) @ axis),
    }
    if law is not None:
        t_L = law.internal_force
        msg["storage"] = float(storage_function(x, plant, law, desired, t_L))
        fb = equilibrium_forces(law, desired.axis, t_L)
        msg["internal_force_set"] = float(0.5 * (fb[0] - fb[1]) @ desired.axis)
    return msg


def _xyz(v: Any) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


class TognonRecorder:
    """A tick observer writing `tognon_record` to ``/tognon`` every `period` s of log time
    (default: every tick)."""

    def __init__(
        self, config: Config, world: ElasticWorld, recorder: Any, period: float = 0.0
    ) -> None:
        self.law = admittance_params(config) if config.controller.type == "admittance" else None
        self.world = world
        self.recorder = recorder
        self.period = period
        self._next = -math.inf

    def __call__(self, tick: Tick) -> None:
        if tick.t < self._next:
            return
        self._next = tick.t + self.period
        msg = tognon_record(self.world, tick.setpoint, self.law)
        self.recorder.write_json("/tognon", tick.t, msg, "groundstation.Tognon")
