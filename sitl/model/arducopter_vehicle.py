"""One simulated vehicle's truth from a world config: its firmware parameters, RC receiver,
thrust and air density (what the wire simulator's `CopterFirmware` and the fast simulation's
STABILIZE model fly)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

from sitl.config import SimConfig, SimVehicleConfig, VehicleConfig
from sitl.model.arducopter import ArduCopterParams
from sitl.model.arducopter_params import (
    FIRMWARE_DEFAULTS,
    air_density_ratio,
    density_compensation_gain,
    params_with,
    vehicle_params,
)

__all__ = ["RC_CHANNEL_COUNT", "SimulatedVehicle", "receiver_channels", "simulated_vehicle"]

RC_CHANNEL_COUNT = 18


def receiver_channels(params: Mapping[str, float], sticks: Mapping[str, int]) -> tuple[int, ...]:
    """The 18 PWM values a receiver delivers for transmitter sticks {roll, pitch, throttle,
    yaw} (each on its RCMAP channel); other channels of its 8 read 1500, 9-18 nothing (0)."""
    values = [1500] * 8 + [0] * (RC_CHANNEL_COUNT - 8)
    for stick in ("roll", "pitch", "throttle", "yaw"):
        values[int(params[f"RCMAP_{stick.upper()}"]) - 1] = int(sticks[stick])
    return tuple(values)


@dataclass(frozen=True)
class SimulatedVehicle:
    """One simulated vehicle's truth from a world config (`simulated_vehicle`).

    params: its full parameter table.  receiver: its receiver's 18 channel values, or None.
    thrust_max: N, the true full-throttle thrust.  model: the STABILIZE model of `params`
    with the density compensation (what the fast simulation's vehicles fly).
    compensation: the motors' air-density gain at sim.field_elevation.
    """

    params: Mapping[str, float]
    receiver: tuple[int, ...] | None
    thrust_max: float
    model: ArduCopterParams
    compensation: float


class _WorldLike(Protocol):
    """The sections `simulated_vehicle` reads (a WorldConfig or the ground station's Config)."""

    @property
    def sim(self) -> SimConfig: ...

    @property
    def vehicles(self) -> Sequence[VehicleConfig]: ...


def simulated_vehicle(cfg: _WorldLike, index: int) -> SimulatedVehicle:
    """Vehicle `index`'s truth: sim.vehicles[index] (missing = an entry with nothing set:
    firmware defaults, no receiver), SYSID_THISMAV = vehicles[index].sysid, thrust_max from
    sim.vehicles[index].thrust_max, else sim.thrust_max[index], else vehicles[index]; the
    propulsion's curve sim.vehicles[index].thrust_expo (default 0.65) against MOT_THST_EXPO."""
    entry = cfg.sim.vehicles[index] if index < len(cfg.sim.vehicles) else SimVehicleConfig()
    thrust = entry.thrust_max
    if thrust is None and cfg.sim.thrust_max is not None:
        thrust = cfg.sim.thrust_max[index]
    if thrust is None:
        thrust = cfg.vehicles[index].thrust_max
    params = params_with({**entry.params, "SYSID_THISMAV": cfg.vehicles[index].sysid})
    receiver = None
    if entry.receiver is not None:
        r = entry.receiver
        sticks = {"roll": r.roll, "pitch": r.pitch, "throttle": r.throttle, "yaw": r.yaw}
        receiver = receiver_channels(params, sticks)
    gain = density_compensation_gain(air_density_ratio(cfg.sim.field_elevation))
    true_expo = (
        FIRMWARE_DEFAULTS["MOT_THST_EXPO"] if entry.thrust_expo is None else entry.thrust_expo
    )
    model = vehicle_params(params, thrust)
    mismatch = None if true_expo == model.thrust_expo else true_expo
    return SimulatedVehicle(
        params=params,
        receiver=receiver,
        thrust_max=thrust,
        model=replace(model, compensation=gain, true_thrust_expo=mismatch),
        compensation=gain,
    )
