"""`groundstation bench`: how well the estimator tracks the bar's and the vehicles'
velocities, against the fast simulation's truth at the configured mocap rate and noise."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from groundstation.bench.table import Row
from groundstation.config import Config, Mission

__all__ = ["estimator_rows", "estimator_velocity_error"]


def estimator_velocity_error(config: Config, mission: Mission, duration: float) -> dict:
    """RMS error (m/s) of the estimator's bar and vehicle velocities against the fast
    simulation's truth, at the configured mocap rate, noise and latency."""
    from groundstation.sim.rigid import assemble_simulation

    a = assemble_simulation(config, mission, None, duration)
    bar, uav = [], []

    def observe(tick: Any) -> None:
        if tick.t < 1.0 or not tick.state.valid:
            return
        truth = a.world.state
        bar.append(float(np.linalg.norm(tick.state.v - truth.v)))
        uav.extend(np.linalg.norm(tick.state.v_uav - truth.v_uav, axis=1).tolist())

    a.loop.observers = (*a.loop.observers, observe)
    try:
        a.loop.run()
    finally:
        a.source.close()
    rms = lambda e: float(np.sqrt(np.mean(np.square(e)))) if e else math.nan  # noqa: E731
    return {"bar": rms(bar), "uav": rms(uav), "duration": duration}


def estimator_rows(config: Config, mission: Mission, duration: float) -> list[Row]:
    """The estimator's velocity error over `duration` s of the mission."""
    ev = estimator_velocity_error(config, mission, duration)
    return [
        (
            "estimator velocity error, 100 Hz",
            f"{100 * ev['bar']:.2f} / {100 * ev['uav']:.2f}",
            "cm/s RMS",
            f"bar / vehicles vs the plant's truth over {ev['duration']:g} s of the mission, "
            f"default noise ({1e3 * config.sim.mocap.position_noise:g} mm, "
            f"{1e3 * config.sim.mocap.latency:g} ms latency)",
        )
    ]
