"""Foxglove 3-D scene of the system: foxglove.SceneUpdate and foxglove.FrameTransforms.

Pure builders of JSON-ready dicts (the recorder writes them to ``/scene`` and ``/tf``), z up,
metres. Drawn from the estimate (`SystemState`) and the set-point:

Transforms (``/tf``): world -> bar (body x along n, no roll: `mocap.geometry.quat_of_axis`),
uav1, uav2 (at the vehicle positions, yawed to their headings), setpoint (p*, along n*).

Entities (``/scene``), each drawn in its own frame of ``/tf`` at its origin (so the poses are
written once, in ``/tf``; logs of the earlier format drew them in ``world``, poses inline):

- ``bar``: a cube of the bar's length along its x axis, in frame ``bar``;
- ``cables``: one line per cable in ``world``, attachment point p + d_i n to the vehicle;
- ``uav1``, ``uav2``: flat cylinders in frames ``uav1``, ``uav2``;
- ``setpoint``: a translucent ghost bar in frame ``setpoint``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

from groundstation.logs.encode import Template, V, xyz, xyzw
from groundstation.signals import Setpoint, SystemState
from mocap.geometry import quat_from_yaw, quat_of_axis

__all__ = [
    "TF_TEMPLATE",
    "WORLD_FRAME",
    "frame_transforms",
    "scene_json",
    "scene_poses",
    "scene_template",
    "scene_update",
    "scene_values",
    "stamp",
    "tf_values",
]

WORLD_FRAME = "world"
_BAR_COLOR = {"r": 0.95, "g": 0.55, "b": 0.1, "a": 1.0}
_GHOST_COLOR = {"r": 0.2, "g": 0.9, "b": 0.3, "a": 0.3}
_CABLE_COLOR = {"r": 0.9, "g": 0.9, "b": 0.9, "a": 1.0}
_UAV_COLORS = (
    {"r": 0.2, "g": 0.45, "b": 1.0, "a": 1.0},
    {"r": 0.85, "g": 0.2, "b": 0.85, "a": 1.0},
)
_ZERO = {"sec": 0, "nsec": 0}
_TS = {"sec": V, "nsec": V}  # a varying time stamp in a shape


def stamp(ns: int) -> dict:
    """Foxglove time {sec, nsec} of a non-negative time in nanoseconds."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec(a: Sequence[float]) -> dict:
    return {"x": a[0], "y": a[1], "z": a[2]}


def _pose(position: Sequence[float], q: Sequence[float]) -> dict:
    return {"position": _vec(position), "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}


def _entity(ts: dict, entity_id: str, frame_id: str, **primitives: list) -> dict:
    out = {
        "timestamp": ts,
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": _ZERO,
        "frame_locked": False,
        "metadata": [],
    }
    for kind in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        out[kind] = primitives.get(kind, [])
    return out


def _bar_cube(p: Sequence[float], q: Sequence[float], length: float, color: dict) -> dict:
    return {"pose": _pose(p, q), "size": {"x": length, "y": 0.03, "z": 0.03}, "color": color}


def scene_poses(
    state: SystemState, setpoint: Setpoint
) -> dict[str, tuple[list[float], Sequence[float]]]:
    """Name -> (position, quaternion x y z w) of the bar, the vehicles and the set-point."""
    p_uav = state.p_uav.tolist()
    yaw = state.yaw_uav.tolist()
    return {
        "bar": (state.p.tolist(), quat_of_axis(state.n.tolist())),
        "uav1": (p_uav[0], quat_from_yaw(float(yaw[0]))),
        "uav2": (p_uav[1], quat_from_yaw(float(yaw[1]))),
        "setpoint": (setpoint.p.tolist(), quat_of_axis(setpoint.n.tolist())),
    }


_ORIGIN = ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])  # an entity at its frame's origin


def _scene_shape(ts: dict, points: list[dict], bar_length: float, vehicle_diameter: float) -> dict:
    """The SceneUpdate of the given time stamp and cable points (values or `V`)."""
    cables = {
        "type": 2,  # LINE_LIST: one segment per pair of points
        "pose": _pose(*_ORIGIN),
        "thickness": 0.01,
        "scale_invariant": False,
        "points": points,
        "color": _CABLE_COLOR,
        "colors": [],
        "indices": [],
    }
    entities = [
        _entity(ts, "bar", "bar", cubes=[_bar_cube(*_ORIGIN, bar_length, _BAR_COLOR)]),
        _entity(ts, "cables", WORLD_FRAME, lines=[cables]),
    ]
    for i, name in enumerate(("uav1", "uav2")):
        cylinder = {
            "pose": _pose(*_ORIGIN),
            "size": {"x": vehicle_diameter, "y": vehicle_diameter, "z": 0.08},
            "bottom_scale": 1.0,
            "top_scale": 1.0,
            "color": _UAV_COLORS[i],
        }
        entities.append(_entity(ts, name, name, cylinders=[cylinder]))
    ghost = _bar_cube(*_ORIGIN, bar_length, _GHOST_COLOR)
    entities.append(_entity(ts, "setpoint", "setpoint", cubes=[ghost]))
    return {"deletions": [], "entities": entities}


@functools.lru_cache(maxsize=8)
def scene_template(bar_length: float, vehicle_diameter: float = 0.4) -> Template:
    """The JSON template of `scene_update` (its values: `scene_values`)."""
    return Template(_scene_shape(_TS, [xyz() for _ in range(4)], bar_length, vehicle_diameter))


def scene_values(
    ns: int, state: SystemState, attachments: Sequence[float], p_uav: list | None = None
) -> list:
    """The varying leaves of `scene_update` in order: the time stamp of each entity and the
    cable points (attachment point p + d_i n, vehicle i). `p_uav`: the vehicle positions
    (`state.p_uav` as lists) if already at hand."""
    sec, nsec = divmod(ns, 1_000_000_000)
    p = state.p.tolist()
    n = state.n.tolist()
    uav = state.p_uav.tolist() if p_uav is None else p_uav
    out = [sec, nsec, sec, nsec]
    for i in (0, 1):
        d = attachments[i]
        out += (p[0] + d * n[0], p[1] + d * n[1], p[2] + d * n[2], *uav[i])
    out += (sec, nsec, sec, nsec, sec, nsec)
    return out


def scene_update(
    ns: int,
    state: SystemState,
    setpoint: Setpoint,
    attachments: Sequence[float],
    bar_length: float,
    vehicle_diameter: float = 0.4,
) -> dict:
    """foxglove.SceneUpdate of the estimate at time `ns` (ns, loop clock).

    attachments: d_i (m), signed positions of the cable attachment points along n (P&D (3)).
    bar_length: m, the drawn length of the bar.
    """
    values = scene_values(ns, state, attachments)
    return scene_template(bar_length, vehicle_diameter).fill(values)


TF_TEMPLATE = Template(
    {
        "transforms": [
            {
                "timestamp": _TS,
                "parent_frame_id": WORLD_FRAME,
                "child_frame_id": child,
                "translation": xyz(),
                "rotation": xyzw(),
            }
            for child in ("bar", "uav1", "uav2", "setpoint")
        ]
    }
)


def tf_values(ns: int, poses: dict[str, tuple[list[float], Sequence[float]]]) -> list:
    """The varying leaves of `frame_transforms` in order (`poses`: `scene_poses`)."""
    sec, nsec = divmod(ns, 1_000_000_000)
    out: list = []
    for name in ("bar", "uav1", "uav2", "setpoint"):
        p, q = poses[name]
        out += (sec, nsec, *p, *q)
    return out


def frame_transforms(ns: int, state: SystemState, setpoint: Setpoint) -> dict:
    """foxglove.FrameTransforms world -> bar, uav1, uav2, setpoint at time `ns`."""
    return TF_TEMPLATE.fill(tf_values(ns, scene_poses(state, setpoint)))


def scene_json(
    ns: int,
    state: SystemState,
    setpoint: Setpoint,
    attachments: Sequence[float],
    bar_length: float,
) -> tuple[bytes, bytes]:
    """The JSON of `scene_update` and of `frame_transforms` (the same bytes orjson writes of
    those dicts)."""
    scene_bytes = scene_template(bar_length).json(scene_values(ns, state, attachments))
    return scene_bytes, TF_TEMPLATE.json(tf_values(ns, scene_poses(state, setpoint)))
