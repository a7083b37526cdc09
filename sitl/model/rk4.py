"""One classical Runge-Kutta (RK4) step, written once for every plant.

`rk4_step` calls a module global `derivative(x, u, c)`; a plant compiles its own copy with its
vector field as that dependency (``compiled(rk4_step, derivative=compiled(its_field))``, see
sitl/kernels.py), so the rigid plant (sitl/model/rigid.py) and the elastic plant
(sitl/model/elastic_kernels.py) step with the same code. Uncompiled, the same function steps
a batch of states (rows of a 2-D `x`) with a Python `derivative` (the elastic plant's
closed loop, whose inputs are a function of the state at every stage).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["rk4_step"]


def derivative(x: Any, u: Any, c: Any) -> Any:  # pragma: no cover - replaced by each plant
    """The plant's vector field x' = f(x, u; c), bound by `sitl.kernels.compiled`."""
    raise NotImplementedError("rk4_step: compile it with the plant's derivative")


def rk4_step(x: Any, u0: Any, u_half: Any, u1: Any, h: float, c: Any) -> Any:
    """x advanced by one classical RK4 step of length h (s) of x' = derivative(x, u, c), the
    inputs u0, u_half, u1 at the step's start, middle and end (the same object three times
    for inputs held over the step). Returns a new array of x's shape:

        x + h/6 (k1 + 2 (k2 + k3) + k4).
    """
    hh = 0.5 * h
    y = np.empty_like(x)
    k1 = derivative(x, u0, c)
    for i in range(x.shape[0]):
        y[i] = x[i] + hh * k1[i]
    k2 = derivative(y, u_half, c)
    for i in range(x.shape[0]):
        y[i] = x[i] + hh * k2[i]
    k3 = derivative(y, u_half, c)
    for i in range(x.shape[0]):
        y[i] = x[i] + h * k3[i]
    k4 = derivative(y, u1, c)
    h6 = h / 6.0
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    return out
