"""One log as `identify` reads it: the poses, RC overrides, integral states, hover flags and
battery voltages on a uniform grid at the mocap rate (`load_flight`). Frames: world, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError

from groundstation.config import Config, config_from_plain
from groundstation.logs.read import LogError, read_config, read_messages
from groundstation.logs.tick_record import TOPIC as TICK_TOPIC
from groundstation.logs.tick_record import tick_released, tick_still
from mocap.geometry import body_axis, quat_to_matrix

__all__ = ["MAX_GAP", "FlightData", "load_flight"]

MAX_GAP = 10.0  # frame periods: a longer gap between tracked frames is not interpolated


@dataclass(frozen=True)
class FlightData:
    """One log on a uniform grid at the mocap rate (s, loop clock; capture times).

    t (N,); bar position pb (N, 3), bar axis n (N, 3); vehicle positions q (2, N, 3), thrust
    axes r (2, N, 3) (body z), headings (2, N); the RC override in force at each t
    (2, N, 18); integral xi (2, N); vertical position error p_i - p_i* ez (2, N, m); still
    (N,) (set-point not moving, integrating); valid (N,) (tracked frames on both sides, gap
    <= MAX_GAP periods). Also each frame's latency (receive - capture, s), the links'
    battery voltages (time s, volts) per vehicle, and the log's config.
    """

    path: str
    config: Config
    t: np.ndarray
    pb: np.ndarray
    n: np.ndarray
    q: np.ndarray
    r: np.ndarray
    heading: np.ndarray
    rc: np.ndarray
    xi: np.ndarray
    ez: np.ndarray
    still: np.ndarray
    valid: np.ndarray
    latency: np.ndarray
    voltage: tuple[tuple[np.ndarray, np.ndarray], ...]


def _pose(msg: dict) -> tuple[list[float], list[float]]:
    p, o = msg["pose"]["position"], msg["pose"]["orientation"]
    return [p["x"], p["y"], p["z"]], [o["x"], o["y"], o["z"], o["w"]]


def load_flight(path: Path | str) -> FlightData:
    """Read what identification needs from one log (LogError if it is not an MCAP log or
    has no config or mocap)."""
    try:
        return _load_flight(path)
    except McapError as exc:
        raise LogError(f"{path}: not a readable MCAP log ({exc})") from None


_BODIES = ("bar", "uav1", "uav2")
_TOPICS = [f"/mocap/{b}" for b in _BODIES] + ["/mocap/frame", "/rc/uav1", "/rc/uav2"]
_TOPICS += ["/control/state", TICK_TOPIC, "/link/uav1", "/link/uav2", "/events"]


@dataclass
class _Messages:
    """What a log's messages hold for identify, gathered in one pass (`add`): each frame's
    (capture, receive, valid flags), the poses by capture time (ns), the RC overrides, the
    integral states and vertical errors, the ticks' hover flags and the links' voltages."""

    frames: list[tuple[float, float, list[bool]]] = field(default_factory=list)
    poses: dict[str, dict[int, tuple[list[float], list[float]]]] = field(
        default_factory=lambda: {b: {} for b in _BODIES}
    )
    rc: list[list[tuple[float, list[int]]]] = field(default_factory=lambda: [[], []])
    ctrl: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    ticks: list[tuple[float, bool]] = field(default_factory=list)
    volts: list[list[tuple[float, float]]] = field(default_factory=lambda: [[], []])
    # (t, ok) series whose latest values say the vehicles fly STABILIZE on our override:
    # the tick's override not released; each link STABILIZE and armed; no landing event
    flying: dict[str, list[tuple[float, bool]]] = field(
        default_factory=lambda: {"tick": [], "uav1": [], "uav2": [], "ev": []}
    )

    def add(self, topic: str, pub_ns: int, msg: dict) -> None:
        t = pub_ns * 1e-9
        if topic == "/mocap/frame":
            self.frames.append((msg["capture_time"], msg["receive_time"], list(msg["valid"])))
        elif topic.startswith("/mocap/"):
            self.poses[topic[7:]][pub_ns] = _pose(msg)
        elif topic.startswith("/rc/"):
            self.rc[int(topic[-1]) - 1].append((t, list(msg["channels"])))
        elif topic == "/control/state":
            x1, x2 = msg["uav1"].get("integral"), msg["uav2"].get("integral")
            e1 = (msg["uav1"].get("position_error") or {}).get("z")
            e2 = (msg["uav2"].get("position_error") or {}).get("z")
            if msg.get("valid") and None not in (x1, x2, e1, e2):
                self.ctrl.append((msg["t"], float(x1), float(x2), float(e1), float(e2)))  # type: ignore[arg-type]
        elif topic == TICK_TOPIC:
            self.ticks.append((t, tick_still(msg)))
            self.flying["tick"].append((t, not tick_released(msg)))
        elif topic == "/events":
            name = msg.get("name")
            if name in ("land", "descend", "killed", "fly"):
                self.flying["ev"].append((t, name == "fly"))
        else:
            ok_link = msg.get("mode") in (None, "STABILIZE") and msg.get("armed") is not False
            self.flying[topic[6:]].append((t, ok_link))
            v = msg.get("battery_voltage")
            if v is not None:
                ts = msg["timestamp"]
                self.volts[int(topic[-1]) - 1].append((ts["sec"] + 1e-9 * ts["nsec"], float(v)))


def _load_flight(path: Path | str) -> FlightData:
    plain = read_config(path)  # LogError: not found / no /config
    try:
        config = config_from_plain(plain)
    except (KeyError, ValueError) as exc:
        raise LogError(f"{path}: no usable /config record ({exc})") from None
    got = _Messages()
    for topic, _log_ns, pub_ns, msg in read_messages(path, _TOPICS):
        got.add(topic, pub_ns, msg)
    raw, keys, take = _captures(path, got)
    tk = raw[take]
    dt = 1.0 / config.mocap.rate
    cap = np.arange(tk[0], tk[-1] + 0.5 * dt, dt)
    j = np.clip(np.searchsorted(tk, cap), 1, len(tk) - 1)
    valid = (tk[j] - tk[j - 1]) <= MAX_GAP * dt + 1e-9
    arr = {b: _pose_on(cap, tk, [got.poses[b][keys[k]] for k in take]) for b in _BODIES}
    # body-to-world matrices of the normalised quaternions, (N, 3, 3) per body
    rb, *rot = (
        quat_to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True))
        for _, q in (arr["bar"], arr["uav1"], arr["uav2"])
    )
    axis, sign = body_axis(config.mocap.bar_axis)
    rc_grid = np.zeros((2, len(cap), 18), dtype=int)
    for i in (0, 1):
        if not got.rc[i]:
            raise LogError(f"{path}: no RC overrides of uav{i + 1} (/rc/uav{i + 1})")
        tc = np.array([c[0] for c in got.rc[i]])
        ch = np.array([c[1] for c in got.rc[i]], dtype=int)
        k = np.searchsorted(tc, cap, side="right") - 1  # the override in force at capture
        rc_grid[i] = ch[np.clip(k, 0, None)]
        valid &= k >= 0
    xi, ez = _integral_on(cap, got.ctrl)
    still = _latest_on(cap, got.ticks, False) if got.ticks else np.zeros(len(cap), dtype=bool)
    # from a landing (event), a released override or a link not in STABILIZE / disarmed on,
    # the thrust is not the override's: those samples are not used
    for series in got.flying.values():
        if series:
            valid &= _latest_on(cap, series, True)
    return FlightData(
        path=str(path),
        config=config,
        t=cap,
        pb=arr["bar"][0],
        n=sign * rb[:, :, axis],
        q=np.stack([arr["uav1"][0], arr["uav2"][0]]),
        r=np.stack([m[:, :, 2] for m in rot]),
        heading=np.stack([np.arctan2(m[:, 1, 0], m[:, 0, 0]) for m in rot]),
        rc=rc_grid,
        xi=xi,
        ez=ez,
        still=still,
        valid=valid,
        latency=np.array([f[1] - f[0] for f in got.frames]),
        voltage=tuple(
            (np.array([a for a, _ in v]), np.array([b for _, b in v])) for v in got.volts
        ),
    )


def _captures(path: Path | str, got: _Messages) -> tuple[np.ndarray, list[int], np.ndarray]:
    """(capture times s, their pose keys ns, the frames taken): each capture once, with every
    body tracked, stale repeats left out (a flight's loop hands over the newest frame only,
    so frames are missed and repeated)."""
    frames, poses = got.frames, got.poses
    if len(frames) < 10:
        raise LogError(f"{path}: fewer than 10 mocap frames (/mocap/frame)")
    raw = np.array([f[0] for f in frames])
    keys = [max(0, round(c * 1e9)) for c in raw]
    ok = np.array([all(f[2]) for f in frames]) & np.array(
        [all(k in poses[b] for b in _BODIES) for k in keys]
    )
    first = np.unique(raw[ok], return_index=True)[1]
    take = np.flatnonzero(ok)[first]
    # a frame whose poses repeat the previous one's exactly is a stale repeat, not a capture
    same = [
        k > 0 and all(poses[b][keys[take[k]]] == poses[b][keys[take[k - 1]]] for b in _BODIES)
        for k in range(len(take))
    ]
    take = take[~np.array(same, dtype=bool)]
    if len(take) < 10:
        raise LogError(f"{path}: fewer than 10 mocap frames with all bodies tracked")
    return raw, keys, take


def _pose_on(
    cap: np.ndarray, tk: np.ndarray, poses: list[tuple[list[float], list[float]]]
) -> tuple[np.ndarray, np.ndarray]:
    """One body's (position, quaternion) captured at `tk`, interpolated to the grid `cap`, the
    quaternions first brought to one hemisphere."""
    pos = np.array([p for p, _ in poses])
    quat = np.array([q for _, q in poses])
    flip = np.concatenate([[1.0], np.sign(np.sum(quat[1:] * quat[:-1], axis=1))])
    quat = quat * np.cumprod(np.where(flip == 0.0, 1.0, flip))[:, None]  # one hemisphere
    return (
        np.stack([np.interp(cap, tk, pos[:, a]) for a in range(3)], axis=1),
        np.stack([np.interp(cap, tk, quat[:, a]) for a in range(4)], axis=1),
    )


def _integral_on(
    cap: np.ndarray, ctrl: list[tuple[float, float, float, float, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """The integral states xi (NaN outside the control records) and the vertical errors on
    the grid, (2, N) each (all NaN without control records)."""
    xi = np.full((2, len(cap)), math.nan)
    ez = np.full((2, len(cap)), math.nan)
    if ctrl:
        c = np.array(ctrl)
        xi = np.stack([np.interp(cap, c[:, 0], c[:, 1]), np.interp(cap, c[:, 0], c[:, 2])])
        ez = np.stack([np.interp(cap, c[:, 0], c[:, 3]), np.interp(cap, c[:, 0], c[:, 4])])
        xi[:, (cap < c[0, 0]) | (cap > c[-1, 0])] = math.nan
    return xi, ez


def _latest_on(cap: np.ndarray, series: list[tuple[float, bool]], before: bool) -> np.ndarray:
    """The latest flag of (t, flag) `series` at each grid time; `before` ahead of the first."""
    tf = np.array([a for a, _ in series])
    of = np.array([b for _, b in series])
    k = np.searchsorted(tf, cap, side="right") - 1
    return np.where(k >= 0, of[np.clip(k, 0, None)], before)
