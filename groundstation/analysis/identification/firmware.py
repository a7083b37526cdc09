"""The vehicles' firmware as identify models it (sitl/model/arducopter.py): the log's
vehicle parameters, the STABILIZE targets of the logged overrides and the pilot throttle
curve.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from groundstation.analysis.identification.flight_data import FlightData
from groundstation.config import Config
from groundstation.pipeline import arducopter_params
from sitl.model.arducopter import (
    ArduCopterParams,
    pilot_desired_throttle,
    stabilize_targets,
)

__all__ = ["stick_targets", "throttle_table", "vehicle_params"]


def vehicle_params(config: Config) -> tuple[ArduCopterParams, ArduCopterParams]:
    """The firmware model of the log's vehicles as the config describes them (the map
    groundstation/control/actuation.py inverts)."""
    return arducopter_params(config.vehicles[0]), arducopter_params(config.vehicles[1])


def stick_targets(d: FlightData, i: int, p: ArduCopterParams) -> list:
    """stabilize_targets of vehicle i's override at every sample (memoised by sticks)."""
    memo: dict[tuple, object] = {}
    out = []
    for ch in d.rc[i]:
        key = tuple(int(c) for c in ch)
        hit = memo.get(key)
        if hit is None:
            hit = memo[key] = stabilize_targets(key, p)
        out.append(hit)
    return out


def throttle_table(p: ArduCopterParams, hover: float) -> np.ndarray:
    """Pilot throttle of every control_in 0..1000 with MOT_THST_HOVER = hover."""
    q = replace(p, hover_throttle=hover)
    return np.array([pilot_desired_throttle(c, q) for c in range(1001)])
