"""`warm_flight_kernels`: every kernel a flight runs, compiled (or loaded) and frozen at once.

A flight calls it once before any link opens: a first compile takes seconds on a fresh
machine and a cache load about half a second, either of which, mid-flight, starves the links
and fires the failsafes. After it, no tick compiles (`sitl.kernels.freeze`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from groundstation.control.actuation import compiled_actuation_kernel, compiled_throttle_pwm
from groundstation.control.admittance import compiled_forcing, compiled_tick
from groundstation.control.estimator import compiled_estimate
from groundstation.control.pid_law import compiled_pid_kernel, compiled_setpoints_kernel

__all__ = ["FLIGHT_KERNELS", "warm_flight_kernels"]

FLIGHT_KERNELS: tuple[Callable[[], Any], ...] = (
    compiled_estimate,
    compiled_pid_kernel,
    compiled_setpoints_kernel,
    compiled_tick,
    compiled_forcing,
    compiled_actuation_kernel,
    compiled_throttle_pwm,
)
"""The builders of the flight's kernels (each `functools.cache`-d: built once a process)."""


def warm_flight_kernels() -> None:
    """Build, compile (or load from numba's cache) and freeze every kernel of
    `FLIGHT_KERNELS`: the estimator, both laws, the actuation and `level_channels`."""
    for build in FLIGHT_KERNELS:
        build()
