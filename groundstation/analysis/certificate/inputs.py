"""What the P&D gain certificate depends on: the system, the law and its gains, the
set-point (`CertInputs`), from a config and mission (`inputs_from_config`). SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from groundstation.control.pid_law import (
    LawModel,
    PidGains,
    PidLaw,
    PidSaturation,
)
from groundstation.signals import Setpoint
from sitl.model.rigid import RigidParams

if TYPE_CHECKING:  # pragma: no cover
    from groundstation.config import Config, Mission

__all__ = ["CertInputs", "inputs_from_config"]


@dataclass(frozen=True)
class CertInputs:
    """Everything the certificate depends on (SI units).

    System (as configured): gravity m/s^2, vehicle_masses (m1, m2) kg, cable_lengths
    (l1, l2) m, attachments (d1, d2) m, bar_inertia J kg m^2, attitude_gain k_theta 1/s of
    (36).  true_bar_mass: m, kg, the bar actually carried (the equilibrium is the one of
    this mass).  law_bar_mass: m^, kg, what the law (43) assumes.  Gains kp, kd (x, y, z)
    1/s^2, 1/s and ki_z 1/s^3; saturations sat_p m, sat_d m/s, sat_iz m/s^2;
    windup_fraction: the law's integral clamp (|sigma(k_iz xi)| <= w sigma_iz).  p_star,
    n_star: the set-point (m, horizontal unit vector) the loop is linearised at.
    """

    gravity: float = 9.81
    vehicle_masses: tuple[float, float] = (1.442, 1.442)
    cable_lengths: tuple[float, float] = (1.4, 1.4)
    attachments: tuple[float, float] = (1.0, -1.0)
    bar_inertia: float = 0.11
    attitude_gain: float = 6.0
    true_bar_mass: float = 0.33
    law_bar_mass: float = 0.0
    kp: tuple[float, float, float] = (2.9, 2.9, 1.0)
    kd: tuple[float, float, float] = (2.4, 2.4, 1.2)
    ki_z: float = 0.5
    k_psi: float = 0.0
    sat_p: tuple[float, float, float] = (1.0, 1.0, 0.5)
    sat_d: tuple[float, float, float] = (1.0, 1.0, 0.5)
    sat_iz: float = 5.0
    windup_fraction: float = 0.95
    p_star: tuple[float, float, float] = (0.0, 0.0, 0.4)
    n_star: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def rigid_params(self) -> RigidParams:
        """The plant with the true bar mass."""
        return RigidParams(
            gravity=self.gravity,
            bar_mass=self.true_bar_mass,
            bar_inertia=self.bar_inertia,
            vehicle_masses=self.vehicle_masses,
            cable_lengths=self.cable_lengths,
            attachments=self.attachments,
        )

    def law(self) -> PidLaw:
        """The law (43) as implemented, with the law's bar mass."""
        return PidLaw(
            PidGains(kp=self.kp, kd=self.kd, ki_z=self.ki_z, k_psi=self.k_psi),
            PidSaturation(p=self.sat_p, d=self.sat_d, i_z=self.sat_iz),
            LawModel(
                gravity=self.gravity,
                vehicle_masses=self.vehicle_masses,
                cable_lengths=self.cable_lengths,
                attachments=self.attachments,
                bar_mass=self.law_bar_mass,
            ),
            windup_fraction=self.windup_fraction,
        )

    def setpoint(self) -> Setpoint:
        return Setpoint(t=0.0, p=np.array(self.p_star, float), n=np.array(self.n_star, float))


def inputs_from_config(config: Config, mission: Mission | None = None) -> CertInputs:
    """The certificate's inputs from a setup: `system` and `controller` as configured, the
    true bar mass from `sim.bar_mass` (the bar actually carried), the set-point from the
    mission's first target (the paper's (0, 0, 0.4), e2 if no mission is given)."""
    s, c = config.system, config.controller
    p_star: tuple[float, float, float] = (0.0, 0.0, 0.4)
    n_star: tuple[float, float, float] = (0.0, 1.0, 0.0)
    if mission is not None and mission.targets:
        first = mission.targets[0]
        p_star = first.position if first.position is not None else p_star
        n_star = first.direction if first.direction is not None else n_star
    return CertInputs(
        gravity=s.gravity,
        vehicle_masses=s.vehicle_masses,
        cable_lengths=s.cable_lengths,
        attachments=s.attachments,
        bar_inertia=s.bar_inertia,
        attitude_gain=s.attitude_gain,
        true_bar_mass=config.sim.bar_mass,
        law_bar_mass=c.bar_mass,
        kp=c.gains.kp,
        kd=c.gains.kd,
        ki_z=c.gains.ki_z,
        k_psi=c.gains.k_psi,
        sat_p=c.saturation.p,
        sat_d=c.saturation.d,
        sat_iz=c.saturation.i_z,
        windup_fraction=min(c.windup_fraction, 0.999999),
        p_star=p_star,
        n_star=n_star,
    )  # type: ignore[arg-type]
