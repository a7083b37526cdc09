"""The log's channel catalogue: the schema of each channel every log has, the event levels,
and the shipped JSON schemas (docs/log-schema.md lists every channel).

Channels of a Foxglove well-known type carry Foxglove's published JSON schema registered
under its full name (``foxglove.PoseInFrame`` ...) with encoding ``jsonschema``, so the log
opens in Foxglove; our own channels carry a JSON schema of ours (``groundstation.RcCommand``
...). Schemas ship in `groundstation/schemas/` and load through importlib.resources, so an
installed package finds them.
"""

from __future__ import annotations

from importlib import resources

__all__ = [
    "CONFIG",
    "CONTROL",
    "LOG",
    "LOG_LEVELS",
    "MOCAP_FRAME",
    "PHASE_EVENT_NAME",
    "POSE",
    "RC",
    "REQUIRED_TOPICS",
    "SCENE",
    "TF",
    "TICK",
    "load_schema",
]

POSE = "foxglove.PoseInFrame"
LOG = "foxglove.Log"
SCENE = "foxglove.SceneUpdate"
TF = "foxglove.FrameTransforms"
RC = "groundstation.RcCommand"
CONTROL = "groundstation.ControlState"
MOCAP_FRAME = "groundstation.MocapFrame"
CONFIG = "groundstation.Config"
TICK = "groundstation.Tick"

#: Foxglove log levels by name (foxglove.Log ``level``).
LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
#: `write_event` name of mission-phase events (plot and info draw them as phases).
PHASE_EVENT_NAME = "mission"

#: Channels every log has, registered at start in this order, with their schemas.
REQUIRED_TOPICS: dict[str, str] = {
    "/config": CONFIG,
    "/events": LOG,
    "/mocap/frame": MOCAP_FRAME,
    "/mocap/bar": POSE,
    "/mocap/uav1": POSE,
    "/mocap/uav2": POSE,
    "/sim/truth/bar": POSE,
    "/sim/truth/uav1": POSE,
    "/sim/truth/uav2": POSE,
    "/rc/uav1": RC,
    "/rc/uav2": RC,
    "/control/state": CONTROL,
    "/scene": SCENE,
    "/tf": TF,
}


def load_schema(name: str) -> bytes | None:
    """The shipped JSON schema text of `name` (``foxglove.X`` or ``groundstation.X``), or None."""
    package, _, leaf = name.partition(".")
    node = resources.files("groundstation").joinpath("schemas", package, f"{leaf}.json")
    return node.read_bytes() if node.is_file() else None
