"""The hot records' shapes and the numbers they take: ``/mocap/<body>`` and ``/sim/truth/*``
poses (foxglove.PoseInFrame), ``/mocap/frame``, ``/rc/<vehicle>`` and ``/control/state``, as
`Template`s (groundstation/logs/encode.py), with the flat value lists that fill them.

Times: Foxglove ``timestamp`` fields hold the record's own time (capture time for mocap),
clamped to 0 before the loop's epoch (Foxglove times are unsigned), while exact float
seconds travel in our own fields.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from groundstation.logs import scene
from groundstation.logs.encode import Template, V, ns, xyz, xyzw
from groundstation.signals import ControlOutput, Setpoint, SystemState
from mocap.geometry import cable_angle

__all__ = [
    "CONTROL_FLOATS",
    "CONTROL_TEMPLATE",
    "EMPTY",
    "FRAME_TEMPLATE",
    "POSE_TEMPLATE",
    "RC_TEMPLATE",
    "control_arrays",
    "control_leaves",
    "control_message",
    "control_values",
    "finite_or_none",
    "pose_message",
]

_TS = {"sec": V, "nsec": V}
POSE_TEMPLATE = Template(
    {
        "timestamp": _TS,
        "frame_id": scene.WORLD_FRAME,
        "pose": {"position": xyz(), "orientation": xyzw()},
    }
)
FRAME_TEMPLATE = Template(
    {
        "timestamp": _TS,
        "frame_number": V,
        "capture_time": V,
        "receive_time": V,
        "bodies": V,
        "valid": V,
    }
)
RC_TEMPLATE = Template({"timestamp": _TS, "vehicle": V, "channels": V})
_UAV_CONTROL = {
    "position": xyz(),
    "velocity": xyz(),
    "yaw": V,
    "cable_dir": xyz(),
    "cable_angle": V,
    "force": xyz(),
    "position_error": xyz(),
    "velocity_error": xyz(),
    "integral": V,
}
CONTROL_TEMPLATE = Template(
    {
        "timestamp": _TS,
        "t": V,
        "capture_time": V,
        "valid": V,
        "bar": {
            "position": xyz(),
            "velocity": xyz(),
            "n": xyz(),
            "omega": xyz(),
            "pitch": V,
            "yaw": V,
        },
        "setpoint": {"position": xyz(), "n": xyz(), "yaw": V},
        "uav1": _UAV_CONTROL,
        "uav2": _UAV_CONTROL,
        "extra": V,
    }
)
#: The JSON of an empty ``extra``.
EMPTY = b"{}"
#: How many numbers `control_arrays` holds.
CONTROL_FLOATS = 58
_E9 = 1_000_000_000


def finite_or_none(obj: Any) -> Any:
    """`obj` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    return obj


def pose_message(ts: dict, position: np.ndarray, orientation: np.ndarray) -> dict:
    """A foxglove.PoseInFrame in ``world`` as a dict (what `POSE_TEMPLATE` writes as JSON)."""
    values = [ts["sec"], ts["nsec"], *position.tolist(), *orientation.tolist()]
    return POSE_TEMPLATE.fill(values)


def control_arrays(state: SystemState, setpoint: Setpoint, out: ControlOutput) -> tuple:
    """The float64 arrays of a ``/control/state`` record in the order `control_leaves` reads
    their numbers (`CONTROL_FLOATS` in all)."""
    return (
        state.p, state.v, state.n, state.omega, setpoint.p, setpoint.n, state.p_uav,
        state.v_uav, state.cable_dirs, state.yaw_uav, out.force, out.position_error,
        out.velocity_error, out.integral,
    )  # fmt: skip


def control_leaves(out_t: float, capture: float, valid: bool, f: Sequence[float], k: int) -> list:
    """The ``/control/state`` leaves in order, ``extra`` excepted (`CONTROL_TEMPLATE`), from the
    numbers of `control_arrays` at f[k:k + CONTROL_FLOATS]. Bar pitch and yaw follow
    n = (cos(theta) cos(psi), cos(theta) sin(psi), sin(theta)); cable angles from vertical."""
    sec, nsec = divmod(ns(out_t), _E9)
    nx, ny, nz = f[k + 6 : k + 9]
    sx, sy, sz = f[k + 15 : k + 18]
    values = [
        sec,
        nsec,
        out_t,
        capture,
        valid,
        *f[k : k + 6],
        nx,
        ny,
        nz,
        *f[k + 9 : k + 12],
        math.asin(max(-1.0, min(1.0, nz))) if math.isfinite(nz) else None,
        math.atan2(ny, nx),
        *f[k + 12 : k + 15],
        sx,
        sy,
        sz,
        math.atan2(sy, sx),
    ]
    for i in (0, 1):
        j = k + 3 * i
        cz = f[j + 32]
        values += (
            *f[j + 18 : j + 21],
            *f[j + 24 : j + 27],
            f[k + 36 + i],
            *f[j + 30 : j + 33],
            cable_angle(cz) if math.isfinite(cz) else None,
            *f[j + 38 : j + 41],
            *f[j + 44 : j + 47],
            *f[j + 50 : j + 53],
            f[k + 56 + i],
        )
    return values


def control_values(state: SystemState, setpoint: Setpoint, out: ControlOutput) -> list:
    """The ``/control/state`` leaves in order, ``extra`` excepted (`CONTROL_TEMPLATE`)."""
    f = np.concatenate(control_arrays(state, setpoint, out), axis=None).tolist()
    return control_leaves(float(out.t), float(state.capture_time), bool(state.valid), f, 0)


def control_message(
    state: SystemState,
    setpoint: Setpoint,
    out: ControlOutput,
    extra: Mapping[str, float] | None,
) -> dict:
    """The ``/control/state`` message as a dict (what `CONTROL_TEMPLATE` writes as JSON).

    Bar pitch and yaw follow n = (cos(theta) cos(psi), cos(theta) sin(psi), sin(theta));
    cable angles are from vertical."""
    extra_dict = {k: float(v) for k, v in extra.items()} if extra else {}
    return CONTROL_TEMPLATE.fill([*control_values(state, setpoint, out), extra_dict])
