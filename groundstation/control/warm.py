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


LAW_KERNELS: dict[str, tuple[Callable[[], Any], ...]] = {
    "pid": (compiled_pid_kernel, compiled_setpoints_kernel),
    "admittance": (compiled_tick, compiled_forcing),
}
"""Each law's own kernels (the rest of `FLIGHT_KERNELS` every flight runs)."""


def warm_flight_kernels(law: str | None = None) -> None:
    """Build, compile (or load from numba's cache) and freeze every kernel of
    `FLIGHT_KERNELS`: the estimator, the actuation, `level_channels` and the laws' kernels;
    with `law` ("pid", "admittance") only that law's (a run flies one law)."""
    skip = {k for name, ks in LAW_KERNELS.items() if law not in (None, name) for k in ks}
    for build in FLIGHT_KERNELS:
        if build not in skip:
            build()
