"""Foxglove 3-D scene of the system: foxglove.SceneUpdate and foxglove.FrameTransforms.

Pure builders of JSON-ready dicts (the recorder writes them to ``/scene`` and ``/tf``). All in
frame ``world``, z up, metres. Drawn from the estimate (`SystemState`) and the set-point:

- ``bar``: a cube of the bar's length along n (body x along n, no roll:
  `mocap.geometry.quat_of_axis`);
- ``cables``: one line per cable, attachment point p + d_i n to the vehicle position;
- ``uav1``, ``uav2``: flat cylinders at the vehicle positions, yawed to their headings;
- ``setpoint``: a translucent ghost bar at p*, along n*.

Transforms: world -> bar, uav1, uav2, setpoint (the same poses as the entities).
"""

from __future__ import annotations

from collections.abc import Sequence

from groundstation.signals import Setpoint, SystemState
from mocap.geometry import quat_from_yaw, quat_of_axis

__all__ = ["WORLD_FRAME", "frame_transforms", "scene_update", "stamp"]

WORLD_FRAME = "world"
_BAR_COLOR = {"r": 0.95, "g": 0.55, "b": 0.1, "a": 1.0}
_GHOST_COLOR = {"r": 0.2, "g": 0.9, "b": 0.3, "a": 0.3}
_CABLE_COLOR = {"r": 0.9, "g": 0.9, "b": 0.9, "a": 1.0}
_UAV_COLORS = (
    {"r": 0.2, "g": 0.45, "b": 1.0, "a": 1.0},
    {"r": 0.85, "g": 0.2, "b": 0.85, "a": 1.0},
)
_ZERO = {"sec": 0, "nsec": 0}


def stamp(ns: int) -> dict:
    """Foxglove time {sec, nsec} of a non-negative time in nanoseconds."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec(a: Sequence[float]) -> dict:
    return {"x": a[0], "y": a[1], "z": a[2]}


def _pose(position: Sequence[float], q: Sequence[float]) -> dict:
    return {"position": _vec(position), "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}


def _entity(ts: dict, entity_id: str, **primitives: list) -> dict:
    out = {
        "timestamp": ts,
        "frame_id": WORLD_FRAME,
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


def _bar_cube(p: list[float], q: Sequence[float], length: float, color: dict) -> dict:
    return {"pose": _pose(p, q), "size": {"x": length, "y": 0.03, "z": 0.03}, "color": color}


def _poses(
    state: SystemState, setpoint: Setpoint
) -> dict[str, tuple[list[float], Sequence[float]]]:
    """Name -> (position, quaternion x y z w) of the bar, the vehicles and the set-point."""
    out: dict[str, tuple[list[float], Sequence[float]]] = {
        "bar": (state.p.tolist(), quat_of_axis(state.n.tolist()))
    }
    for i, name in enumerate(("uav1", "uav2")):
        out[name] = (state.p_uav[i].tolist(), quat_from_yaw(float(state.yaw_uav[i])))
    out["setpoint"] = (setpoint.p.tolist(), quat_of_axis(setpoint.n.tolist()))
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
    ts = stamp(ns)
    poses = _poses(state, setpoint)
    p = poses["bar"][0]
    n = state.n.tolist()
    points = []
    for i, name in enumerate(("uav1", "uav2")):
        d = attachments[i]
        points.append({"x": p[0] + d * n[0], "y": p[1] + d * n[1], "z": p[2] + d * n[2]})
        points.append(_vec(poses[name][0]))
    cables = {
        "type": 2,  # LINE_LIST: one segment per pair of points
        "pose": _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
        "thickness": 0.01,
        "scale_invariant": False,
        "points": points,
        "color": _CABLE_COLOR,
        "colors": [],
        "indices": [],
    }
    entities = [
        _entity(ts, "bar", cubes=[_bar_cube(*poses["bar"], bar_length, _BAR_COLOR)]),
        _entity(ts, "cables", lines=[cables]),
    ]
    for i, name in enumerate(("uav1", "uav2")):
        cylinder = {
            "pose": _pose(*poses[name]),
            "size": {"x": vehicle_diameter, "y": vehicle_diameter, "z": 0.08},
            "bottom_scale": 1.0,
            "top_scale": 1.0,
            "color": _UAV_COLORS[i],
        }
        entities.append(_entity(ts, name, cylinders=[cylinder]))
    ghost = _bar_cube(*poses["setpoint"], bar_length, _GHOST_COLOR)
    entities.append(_entity(ts, "setpoint", cubes=[ghost]))
    return {"deletions": [], "entities": entities}


def frame_transforms(ns: int, state: SystemState, setpoint: Setpoint) -> dict:
    """foxglove.FrameTransforms world -> bar, uav1, uav2, setpoint at time `ns`."""
    ts = stamp(ns)
    transforms = []
    for child, (p, q) in _poses(state, setpoint).items():
        transforms.append(
            {
                "timestamp": ts,
                "parent_frame_id": WORLD_FRAME,
                "child_frame_id": child,
                "translation": _vec(p),
                "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]},
            }
        )
    return {"transforms": transforms}
