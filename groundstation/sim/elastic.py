"""The admittance law's assembly in the product: held mission targets, the elastic world of
`sim.plant: elastic`, and the ``/tognon`` log channel (T Section VI, Fig. 6; docs/tognon.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.analysis.tognon import (
    LoadPose,
    StorageTerms,
    pose_of_axis,
    storage_function,
    storage_terms,
)
from groundstation.config import Config, Mission
from groundstation.control.admittance import AdmittanceParams, admittance_params, equilibrium_forces
from groundstation.loop import Tick
from groundstation.signals import Setpoint
from mocap.geometry import zyx_pitch_yaw
from sitl.model import elastic
from sitl.model.params import battery_params, elastic_params, elastic_step, vehicle_params
from sitl.world.elastic_world import ElasticWorld, ElasticWorldParams
from sitl.world.rigid_world import Impulse

__all__ = [
    "TognonRecorder",
    "TognonTarget",
    "build_elastic_world",
    "tognon_record",
    "tognon_target",
]

_E3 = np.array([0.0, 0.0, 1.0])


def _internal_force(config: Config) -> float:
    c = config.controller
    return c.admittance.internal_force if c.type == "admittance" else 0.0


def build_elastic_world(config: Config, mission: Mission) -> ElasticWorld:
    """The elastic world of `sim.plant: elastic`, at rest at `sim.elastic.initial` (default:
    the mission's first target with roll 0) with the robots where the cable forces f̄ of
    T (8) for the initial internal force put them (T (7)), each vehicle holding the thrust
    that balances its cable until the loop's first command."""
    sim, e = config.sim, config.sim.elastic
    plant = elastic_params(config)
    params = ElasticWorldParams(
        elastic=plant,
        vehicles=vehicle_params(config),
        battery=battery_params(sim),
        headings=sim.headings,
        step=elastic_step(sim, plant),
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


@dataclass(frozen=True)
class TognonTarget:
    """What ``/tognon`` reports of one set-point (computed once per set-point): the desired
    pose, its ZYX pitch and yaw (rad), with a law the terms of its storage function V (18)
    and the internal force ½(f̄_1 - f̄_2)ᵀ R̄_L e1 of f̄ (8), N."""

    desired: LoadPose
    pitch: float
    yaw: float
    storage: StorageTerms | None
    internal_force_set: float | None


def tognon_target(
    setpoint: Setpoint, plant: elastic.ElasticParams, law: AdmittanceParams | None = None
) -> TognonTarget:
    """The `TognonTarget` of `setpoint` (the law's internal force t_L)."""
    desired = pose_of_axis(setpoint.p, setpoint.n)
    pitch_d, yaw_d = (float(a) for a in zyx_pitch_yaw(desired.axis))
    if law is None:
        return TognonTarget(desired, pitch_d, yaw_d, None, None)
    t_L = law.internal_force
    fb = equilibrium_forces(law, desired.axis, t_L)
    internal = float(0.5 * (fb[0] - fb[1]) @ desired.axis)
    return TognonTarget(desired, pitch_d, yaw_d, storage_terms(plant, law, desired, t_L), internal)


def tognon_record(
    world: ElasticWorld,
    setpoint: Setpoint,
    law: AdmittanceParams | None = None,
    target: TognonTarget | None = None,
) -> dict[str, Any]:
    """One ``/tognon`` message (plant truth; T's ZYX pitch/yaw): load position and pitch/yaw
    with the set-point's, Fig. 6's errors (|p_L - p̄_L| and |pitch err| + |yaw err|), robot
    positions, the cable forces f_i on the load and the internal force ½(f_1 - f_2)ᵀ R_L e1,
    and, given the law, the storage function V of (18) w.r.t. the set-point. `target`:
    `tognon_target(setpoint, world.params.elastic, law)` when already at hand."""
    x = world.plant
    plant = world.params.elastic
    if target is None:
        target = tognon_target(setpoint, plant, law)
    f = world.cable_forces()
    axis = x.rot_load[:, 0]
    pitch, yaw = (float(a) for a in zyx_pitch_yaw(axis))
    desired, pitch_d, yaw_d = target.desired, target.pitch, target.yaw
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
        msg["storage"] = float(storage_function(x, plant, law, desired, t_L, target.storage))
        msg["internal_force_set"] = target.internal_force_set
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
        self._target: tuple[tuple[float, ...], TognonTarget] | None = None

    def __call__(self, tick: Tick) -> None:
        if tick.t < self._next:
            return
        self._next = tick.t + self.period
        sp = tick.setpoint
        key = (*np.asarray(sp.p, dtype=float).tolist(), *np.asarray(sp.n, dtype=float).tolist())
        if self._target is None or self._target[0] != key:  # a new set-point
            self._target = (key, tognon_target(sp, self.world.params.elastic, self.law))
        msg = tognon_record(self.world, sp, self.law, self._target[1])
        self.recorder.write_json("/tognon", tick.t, msg, "groundstation.Tognon")
