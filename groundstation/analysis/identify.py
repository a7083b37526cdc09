"""`groundstation identify`: the vehicles' thrust maps and the bar from flight logs.

From the mocap poses, the RC overrides sent and the law's integral states of one or more logs
(flight, `sim` or `sim --wire` dry runs) this estimates, each with a 95 % interval and its
residual (docs/identify.md):

- each vehicle's hover throttle (MOT_THST_HOVER of its STABILIZE throttle curve) and, when
  the throttle range excites the curve's shape, its thrust at full throttle;
- the bar's mass two ways: the vertical force balance of the three bodies (P&D (6) summed:
  the cable tensions are internal) with the vehicles' own equations (6) to separate the bar
  from the thrust maps; and the integral's steady value through Theorem 5 extended to the
  law's bar mass m^ (docs/stability.md), corrected by the identified thrust map;
- the battery's thrust loss per minute: in the force model, and from the integral's drift at
  a still set-point, beside the logged voltage's slope;
- the mocap latency (receive - capture) and noise, and the attitude loop actually achieved
  (the steady lean gain and k_theta of (36), commanded vs measured tilt).

A log that lacks what an estimate needs gets a message naming what is missing instead of a
number. Frames: world, z up; ArduPilot's NED angles only inside `stabilize_targets`.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml
from mcap.exceptions import McapError

from groundstation.config import Config, config_from_plain
from groundstation.control.pid_law import (
    PidGains,
    PidLaw,
    PidSaturation,
    bar_shares,
    sat,
    sat_slope,
)
from groundstation.logs.read import LogError, read_config, read_messages
from groundstation.pipeline import arducopter_params, law_model
from mocap.geometry import body_axis, quat_to_matrix
from sitl.model.arducopter import (
    ArduCopterParams,
    angle_boost,
    pilot_desired_throttle,
    stabilize_targets,
    throttle_control_in,
    thrust_direction,
)

__all__ = [
    "Estimate",
    "FlightData",
    "Identification",
    "format_identification",
    "identify",
    "integral_settling",
    "load_flight",
    "load_patch",
    "patch_overrides",
    "previous_flight_log",
    "previous_integral_warning",
    "t95",
    "write_patch",
]

Z95 = 1.96  # two-sided 95 % normal quantile: the stated intervals are +- Z95 standard errors
SMOOTH_WINDOW = 1.0  # s, Savitzky-Golay window for poses and their derivatives
DECIMATE = 0.1  # s between the samples the fit uses (about independent after smoothing)
MIN_SAMPLES = 100  # decimated samples (10 s) the force fit needs
SETTLED_ERROR = 0.03  # m: |p_iz - p_iz*| below this counts as settled (with the settle time)
BLOCK = 5.0  # s, blocks of the cluster-robust covariance
MIN_DRIFT_SPAN = 20.0  # s of flight before the force model fits a battery drift
MIN_HOVER = 8.0  # s of settled still set-point the integral and drift estimates need
MIN_SWING = 0.002  # rms of tan(thrust tilt) - tan(cable angle) that separates bar and thrust
MIN_THROTTLE_RANGE = 0.15  # motor-throttle spread (5-95 %) that excites the curve's shape
MAX_GAP = 10.0  # frame periods: a longer gap between tracked frames is not interpolated
AIRBORNE = 0.05  # m above a body's lowest logged height: off the floor
FLOOR = 0.25  # m: a body whose lowest logged height is below this rested on the floor


@dataclass(frozen=True)
class Estimate:
    """One identified quantity: its config key (None: not a config value), the config's
    value, the estimate and the half-width of its 95 % interval (None with `note` saying
    what the log lacks), the unit, and the fit's rms residual (or None)."""

    name: str
    key: str | None
    config: float | None
    value: float | None
    interval: float | None
    unit: str
    note: str = ""
    residual: float | None = None


@dataclass(frozen=True)
class Identification:
    estimates: tuple[Estimate, ...]
    logs: tuple[str, ...]

    def get(self, name: str) -> Estimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)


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


# --- reading ---------------------------------------------------------------------------------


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


def _load_flight(path: Path | str) -> FlightData:
    plain = read_config(path)  # LogError: not found / no /config
    try:
        config = config_from_plain(plain)
    except (KeyError, ValueError) as exc:
        raise LogError(f"{path}: no usable /config record ({exc})") from None
    bodies = ("bar", "uav1", "uav2")
    frames: list[tuple[float, float, list[bool]]] = []
    poses: dict[str, dict[int, tuple[list[float], list[float]]]] = {b: {} for b in bodies}
    rc: list[list[tuple[float, list[int]]]] = [[], []]
    ctrl: list[tuple[float, float, float, float, float]] = []
    ticks: list[tuple[float, bool]] = []
    volts: list[list[tuple[float, float]]] = [[], []]
    topics = [f"/mocap/{b}" for b in bodies] + ["/mocap/frame", "/rc/uav1", "/rc/uav2"]
    topics += ["/control/state", "/loop/tick", "/link/uav1", "/link/uav2", "/events"]
    # (t, ok) series whose latest values say the vehicles fly STABILIZE on our override:
    # the tick's override not released; each link STABILIZE and armed; no landing event
    flying: dict[str, list[tuple[float, bool]]] = {"tick": [], "uav1": [], "uav2": [], "ev": []}
    for topic, _log_ns, pub_ns, msg in read_messages(path, topics):
        if topic == "/mocap/frame":
            frames.append((msg["capture_time"], msg["receive_time"], list(msg["valid"])))
        elif topic.startswith("/mocap/"):
            poses[topic[7:]][pub_ns] = _pose(msg)
        elif topic.startswith("/rc/"):
            rc[int(topic[-1]) - 1].append((pub_ns * 1e-9, list(msg["channels"])))
        elif topic == "/control/state":
            x1, x2 = msg["uav1"].get("integral"), msg["uav2"].get("integral")
            e1 = (msg["uav1"].get("position_error") or {}).get("z")
            e2 = (msg["uav2"].get("position_error") or {}).get("z")
            if msg.get("valid") and None not in (x1, x2, e1, e2):
                ctrl.append((msg["t"], float(x1), float(x2), float(e1), float(e2)))  # type: ignore[arg-type]
        elif topic == "/loop/tick":
            sp = msg.get("setpoint") or {}
            v = sp.get("v")
            moving = v is not None and any(abs(a) > 1e-9 for a in v)
            nd = sp.get("n_dot")
            moving = moving or (nd is not None and any(abs(a) > 1e-9 for a in nd))
            ok = bool(msg.get("valid")) and bool(msg.get("integrate")) and not msg.get("released")
            ticks.append((pub_ns * 1e-9, ok and not moving))
            flying["tick"].append((pub_ns * 1e-9, not msg.get("released")))
        elif topic == "/events":
            name = msg.get("name")
            if name in ("land", "descend", "killed", "fly"):
                flying["ev"].append((pub_ns * 1e-9, name == "fly"))
        else:
            ok_link = msg.get("mode") in (None, "STABILIZE") and msg.get("armed") is not False
            flying[topic[6:]].append((pub_ns * 1e-9, ok_link))
            v = msg.get("battery_voltage")
            if v is not None:
                ts = msg["timestamp"]
                volts[int(topic[-1]) - 1].append((ts["sec"] + 1e-9 * ts["nsec"], float(v)))
    if len(frames) < 10:
        raise LogError(f"{path}: fewer than 10 mocap frames (/mocap/frame)")
    raw = np.array([f[0] for f in frames])
    latency = np.array([f[1] - f[0] for f in frames])
    keys = [max(0, round(c * 1e9)) for c in raw]
    ok = np.array([all(f[2]) for f in frames]) & np.array(
        [all(k in poses[b] for b in bodies) for k in keys]
    )
    # each capture once, tracked; then a uniform grid at the mocap rate (a flight's loop
    # hands over the newest frame only, so frames are missed and repeated)
    first = np.unique(raw[ok], return_index=True)[1]
    take = np.flatnonzero(ok)[first]
    # a frame whose poses repeat the previous one's exactly is a stale repeat, not a capture
    same = [
        k > 0 and all(poses[b][keys[take[k]]] == poses[b][keys[take[k - 1]]] for b in bodies)
        for k in range(len(take))
    ]
    take = take[~np.array(same, dtype=bool)]
    if len(take) < 10:
        raise LogError(f"{path}: fewer than 10 mocap frames with all bodies tracked")
    tk = raw[take]
    dt = 1.0 / config.mocap.rate
    cap = np.arange(tk[0], tk[-1] + 0.5 * dt, dt)
    j = np.clip(np.searchsorted(tk, cap), 1, len(tk) - 1)
    valid = (tk[j] - tk[j - 1]) <= MAX_GAP * dt + 1e-9
    arr = {}
    for b in bodies:
        pos = np.array([poses[b][keys[k]][0] for k in take])
        quat = np.array([poses[b][keys[k]][1] for k in take])
        flip = np.concatenate([[1.0], np.sign(np.sum(quat[1:] * quat[:-1], axis=1))])
        quat = quat * np.cumprod(np.where(flip == 0.0, 1.0, flip))[:, None]  # one hemisphere
        arr[b] = (
            np.stack([np.interp(cap, tk, pos[:, a]) for a in range(3)], axis=1),
            np.stack([np.interp(cap, tk, quat[:, a]) for a in range(4)], axis=1),
        )
    # body-to-world matrices of the normalised quaternions, (N, 3, 3) per body
    rot = {
        b: quat_to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True)) for b, (_, q) in arr.items()
    }
    axis, sign = body_axis(config.mocap.bar_axis)
    n = sign * rot["bar"][:, :, axis]
    q = np.stack([arr["uav1"][0], arr["uav2"][0]])
    uavs = [rot["uav1"], rot["uav2"]]
    r = np.stack([m[:, :, 2] for m in uavs])
    heading = np.stack([np.arctan2(m[:, 1, 0], m[:, 0, 0]) for m in uavs])
    rc_grid = np.zeros((2, len(cap), 18), dtype=int)
    for i in (0, 1):
        if not rc[i]:
            raise LogError(f"{path}: no RC overrides of uav{i + 1} (/rc/uav{i + 1})")
        tc = np.array([c[0] for c in rc[i]])
        ch = np.array([c[1] for c in rc[i]], dtype=int)
        k = np.searchsorted(tc, cap, side="right") - 1  # the override in force at capture
        rc_grid[i] = ch[np.clip(k, 0, None)]
        valid &= k >= 0
    xi = np.full((2, len(cap)), math.nan)
    ez = np.full((2, len(cap)), math.nan)
    still = np.zeros(len(cap), dtype=bool)
    if ctrl:
        c = np.array(ctrl)
        xi = np.stack([np.interp(cap, c[:, 0], c[:, 1]), np.interp(cap, c[:, 0], c[:, 2])])
        ez = np.stack([np.interp(cap, c[:, 0], c[:, 3]), np.interp(cap, c[:, 0], c[:, 4])])
        xi[:, (cap < c[0, 0]) | (cap > c[-1, 0])] = math.nan
    if ticks:
        tt = np.array([a for a, _ in ticks])
        ts = np.array([b for _, b in ticks])
        k = np.searchsorted(tt, cap, side="right") - 1
        still = np.where(k >= 0, ts[np.clip(k, 0, None)], False)
    # from a landing (event), a released override or a link not in STABILIZE / disarmed on,
    # the thrust is not the override's: those samples are not used
    for series in flying.values():
        if series:
            tf = np.array([a for a, _ in series])
            of = np.array([b for _, b in series])
            k = np.searchsorted(tf, cap, side="right") - 1
            valid &= np.where(k >= 0, of[np.clip(k, 0, None)], True)
    return FlightData(
        path=str(path),
        config=config,
        t=cap,
        pb=arr["bar"][0],
        n=n,
        q=q,
        r=r,
        heading=heading,
        rc=rc_grid,
        xi=xi,
        ez=ez,
        still=still,
        valid=valid,
        latency=latency,
        voltage=tuple((np.array([a for a, _ in v]), np.array([b for _, b in v])) for v in volts),
    )


# --- smoothing -------------------------------------------------------------------------------


def savgol(x: np.ndarray, half: int, dt: float, deriv: int = 0, order: int = 3) -> np.ndarray:
    """Savitzky-Golay filter along axis 0 (window 2 half + 1 samples of spacing dt): the
    value (deriv 0) or derivative of the local least-squares polynomial; the first and last
    `half` samples are NaN."""
    k = np.arange(-half, half + 1, dtype=float)
    a = np.vander(k, order + 1, increasing=True)
    coef = np.linalg.pinv(a)[deriv] * math.factorial(deriv) / dt**deriv
    x = np.asarray(x, dtype=float)
    flat = x.reshape(len(x), -1)
    out = np.full_like(flat, math.nan)
    for j in range(flat.shape[1]):
        out[half : len(x) - half, j] = np.correlate(flat[:, j], coef, mode="valid")
    return out.reshape(x.shape)


def hann(half: int) -> np.ndarray:
    """The smoothing kernel of the fits: a Hann window of 2 half + 1 samples, summing to 1."""
    w = np.hanning(2 * half + 3)[1:-1]
    return w / w.sum()


def smooth(x: np.ndarray, half: int, dt: float, deriv: int = 0) -> np.ndarray:
    """x (along axis 0) smoothed by `hann`, or the smoothed first / second differences / dt
    (deriv 1, 2): every signal of a fit goes through the same kernel, so a linear relation
    between them (the force balance) holds between the smoothed ones too. NaN at the ends."""
    x = np.asarray(x, dtype=float)
    if deriv == 1:
        x = np.concatenate([np.diff(x, axis=0), x[-1:] * np.nan]) / dt  # forward difference
        x = np.concatenate([x[-1:] * np.nan, x[:-1]]) * 0.5 + x * 0.5  # centred
    elif deriv == 2:
        d2 = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / (dt * dt)
        x = np.concatenate([x[:1] * np.nan, d2, x[:1] * np.nan])
    w = hann(half)
    flat = x.reshape(len(x), -1)
    out = np.full_like(flat, math.nan)
    for j in range(flat.shape[1]):
        col = np.nan_to_num(flat[:, j])
        out[half + 1 : len(x) - half - 1, j] = np.correlate(col, w, mode="valid")[1:-1]
    return out.reshape(x.shape)


def _spread_ok(valid: np.ndarray, half: int) -> np.ndarray:
    """Samples whose whole smoothing window is valid."""
    bad = (~valid).astype(float)
    window = np.convolve(bad, np.ones(2 * half + 1), mode="same")
    ok = window == 0.0
    ok[:half] = False
    ok[len(ok) - half :] = False
    return ok


# --- the model -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Samples:
    """One log's samples for the force fit: smoothed (Savitzky-Golay, `SMOOTH_WINDOW`) and
    taken every `DECIMATE` s at `idx`; the throttle path is kept at full rate so the
    modelled thrust is smoothed by the same filter as the accelerations."""

    t: np.ndarray  # (S,) s
    ab: np.ndarray  # bar acceleration (S, 3)
    aq: np.ndarray  # vehicle accelerations (2, S, 3)
    r: np.ndarray  # thrust axes (2, S, 3)
    nc: np.ndarray  # cable directions, attachment -> vehicle (2, S, 3)
    bar_air: np.ndarray  # the bar is off the floor (S,)
    veh_air: np.ndarray  # the vehicles are off the floor (S,)
    idx: np.ndarray  # (S,) indices into the full-rate arrays
    t_full: np.ndarray  # (N,) s
    control: np.ndarray  # throttle control_in (2, N) int
    boost: np.ndarray  # motor / pilot throttle of the target tilt (2, N)
    rz: np.ndarray  # measured r_i e3 (2, N)
    half: int
    dt: float
    kappa: np.ndarray  # (2, 2) errors-in-variables factor of each vehicle's and axis' regressor
    masses: tuple[float, float]
    gravity: float
    vehicles: tuple[ArduCopterParams, ArduCopterParams]


def _vehicle_params(config: Config) -> tuple[ArduCopterParams, ArduCopterParams]:
    """The firmware model of the log's vehicles as the config describes them (the map
    groundstation/control/actuation.py inverts)."""
    return arducopter_params(config.vehicles[0]), arducopter_params(config.vehicles[1])


def _targets(d: FlightData, i: int, p: ArduCopterParams) -> list:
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


def _samples(d: FlightData) -> _Samples | None:
    """Smooth poses to accelerations, cable directions and thrust axes, decimate."""
    dt = float(np.median(np.diff(d.t)))
    half = max(2, round(0.5 * SMOOTH_WINDOW / dt))
    even = np.abs(np.diff(d.t, prepend=d.t[0] - dt) - dt) < 0.5 * dt
    ok = _spread_ok(d.valid & even, half + 2)
    s = d.config.system
    pb = np.where(d.valid[:, None], d.pb, 0.0)
    ab = smooth(pb, half, dt, 2)
    pbs = smooth(pb, half, dt)
    ns = smooth(np.where(d.valid[:, None], d.n, 0.0), half, dt)
    ns /= np.linalg.norm(ns, axis=1, keepdims=True)
    aq, rs, nc, qz = [], [], [], []
    for i in (0, 1):
        qi = np.where(d.valid[:, None], d.q[i], 0.0)
        aq.append(smooth(qi, half, dt, 2))
        qs = smooth(qi, half, dt)
        qz.append(qs[:, 2])
        ri = smooth(np.where(d.valid[:, None], d.r[i], 0.0), half, dt)
        rs.append(ri / np.linalg.norm(ri, axis=1, keepdims=True))
        rel = qs - (pbs + s.attachments[i] * ns)
        nc.append(rel / np.linalg.norm(rel, axis=1, keepdims=True))
    step = max(1, round(DECIMATE / dt))
    idx = np.flatnonzero(ok)[::step]
    if len(idx) == 0:
        return None
    vp = _vehicle_params(d.config)
    control = np.zeros((2, len(d.t)), dtype=int)
    boost = np.ones((2, len(d.t)))
    for i in (0, 1):
        p = vp[i]
        thr = d.rc[i, :, p.throttle.channel - 1]
        control[i] = [throttle_control_in(int(v), p.throttle) for v in thr]
        if p.angle_boost:
            boost[i] = [angle_boost(1.0, tg.roll, tg.pitch) for tg in _targets(d, i, p)]
    bar_air = _airborne(pbs[:, 2], d.pb[d.valid, 2])[idx]
    veh_air = (_airborne(qz[0], d.q[0][d.valid, 2]) & _airborne(qz[1], d.q[1][d.valid, 2]))[idx]
    # errors in variables: the smoothed tilt keeps h0 sigma_a^2 of the mocap's angle noise;
    # scaling the regressor by kappa = 1 - that / its mean square undoes the attenuation
    noise = float(np.sum(hann(half) ** 2)) * _mocap(d)[3] ** 2
    kappa = np.ones((2, 2))
    for i in (0, 1):
        reg = rs[i][idx, :2] / rs[i][idx, 2:3] - nc[i][idx, :2] / nc[i][idx, 2:3]
        ms = np.mean(reg[veh_air] ** 2, axis=0) if veh_air.any() else np.ones(2)
        kappa[i] = np.clip(1.0 - noise / np.maximum(ms, 1e-12), 0.05, 1.0)
    return _Samples(
        t=d.t[idx],
        ab=ab[idx],
        aq=np.stack([a[idx] for a in aq]),
        r=np.stack([a[idx] for a in rs]),
        nc=np.stack([a[idx] for a in nc]),
        bar_air=bar_air,
        veh_air=veh_air,
        idx=idx,
        t_full=d.t,
        control=control,
        boost=boost,
        rz=np.where(d.valid, d.r[:, :, 2], 1.0),
        half=half,
        dt=dt,
        kappa=kappa,
        masses=(float(s.vehicle_masses[0]), float(s.vehicle_masses[1])),
        gravity=float(s.gravity),
        vehicles=vp,
    )


def _airborne(z: np.ndarray, logged: np.ndarray) -> np.ndarray:
    """Off the floor: more than AIRBORNE above the lowest logged height when that is within
    FLOOR of z = 0 (the body rested on the floor), else always (it never landed)."""
    low = float(np.nanmin(logged)) if len(logged) else 0.0
    if low > FLOOR:
        return np.isfinite(z)
    return np.nan_to_num(z, nan=-np.inf) > low + AIRBORNE


def _throttle_table(p: ArduCopterParams, hover: float) -> np.ndarray:
    """Pilot throttle of every control_in 0..1000 with MOT_THST_HOVER = hover."""
    q = replace(p, hover_throttle=hover)
    return np.array([pilot_desired_throttle(c, q) for c in range(1001)])


@dataclass(frozen=True)
class _Theta:
    """The force model's parameters: bar mass m (kg), hover throttles h_i, thrust scales
    s_i (thrust_max / the config's), battery thrust loss lam (fraction per minute)."""

    m: float
    h: tuple[float, float]
    s: tuple[float, float]
    lam: float


def _vertical_thrust(x: _Samples, th: _Theta, i: int) -> np.ndarray:
    """F_i e3 (N): thrust_max s_i (1 - lam t / 60) motor(PWM; h_i) r_i e3 (the firmware's
    STABILIZE throttle path, sitl/model/arducopter.py; battery full at the log's start)."""
    p = x.vehicles[i]
    pilot = _throttle_table(p, th.h[i])[x.control[i]]
    motor = np.clip(pilot * x.boost[i], 0.0, 1.0)
    k = 1.0 - th.lam * x.t_full / 60.0
    f = p.thrust_max * th.s[i] * k * motor * x.rz[i]
    return smooth(f, x.half, x.dt)[x.idx]


def _residuals(x: _Samples, th: _Theta) -> list[np.ndarray]:
    """The two groups of equations (N), P&D (6) with the cable tensions eliminated:
    0: the vertical force balance of bar and vehicles (bar airborne),
       sum_i F_i e3 = sum_i M_i (a_i + g) e3 + m (a_b + g) e3;
    1: each vehicle's horizontal balance, its tension T_i n_i e3 = F_iz - M_i (a_iz + g) from
       its vertical one: M_i (a_ih - (a_iz + g) n_ih / n_iz) = F_iz (r_ih / r_iz - n_ih / n_iz).
    Group 1 weighs each vehicle's thrust without the bar (the cables must swing); group 0
    then weighs the bar.
    """
    g = x.gravity
    fz = [_vertical_thrust(x, th, i) for i in (0, 1)]
    M = x.masses
    vert = fz[0] + fz[1] - sum(M[i] * (x.aq[i][:, 2] + g) for i in (0, 1)) - th.m * (x.ab[:, 2] + g)
    hor = []
    for i in (0, 1):
        nz, rz = x.nc[i][:, 2], x.r[i][:, 2]
        lhs = M[i] * (x.aq[i][:, :2] - (x.aq[i][:, 2:3] + g) * x.nc[i][:, :2] / nz[:, None])
        reg = (x.r[i][:, :2] / rz[:, None] - x.nc[i][:, :2] / nz[:, None]) * x.kappa[i]
        rhs = fz[i][:, None] * reg
        hor.append(np.where(x.veh_air[:, None], lhs - rhs, np.nan))
    return [np.where(x.bar_air, vert, np.nan), np.concatenate(hor, axis=1).ravel()]


def _swing(x: _Samples) -> float:
    """rms of tan(thrust tilt) - tan(cable angle), over both vehicles and axes: what lets the
    vehicles' horizontal balance weigh their thrust apart from the bar."""
    d = [x.r[i][:, :2] / x.r[i][:, 2:3] - x.nc[i][:, :2] / x.nc[i][:, 2:3] for i in (0, 1)]
    dd = np.concatenate(d)[np.concatenate([x.veh_air, x.veh_air])]
    dd = dd - dd.mean(axis=0) if len(dd) else dd
    return float(np.sqrt(np.mean(dd**2))) if len(dd) else 0.0


def _inflation(res: np.ndarray, lags: int = 10) -> float:
    """1 + 2 sum of the residual's autocorrelations (lags 1..lags, while positive): the
    variance factor of a mean of correlated samples (at least 1)."""
    r = res[np.isfinite(res)]
    if len(r) < 3 * lags:
        return 1.0
    r = r - r.mean()
    v = float(r @ r)
    if v <= 0.0:
        return 1.0
    f = 1.0
    for k in range(1, lags + 1):
        rho = float(r[:-k] @ r[k:]) / v
        if rho <= 0.0:
            break
        f += 2.0 * rho
    return f


@dataclass(frozen=True)
class _Fit:
    theta: _Theta
    names: tuple[str, ...]
    values: np.ndarray
    cov: np.ndarray
    rms: tuple[float, ...]
    samples: int
    quantile: float  # the 95 % two-sided Student t quantile of the cluster-robust covariance


def _theta_of(free: Sequence[str], v: np.ndarray, start: _Theta) -> _Theta:
    """`start` with the free parameters (names m, h1, h2, s1, s2, lam) set to v."""
    d = dict(zip(free, (float(a) for a in v), strict=True))
    return _Theta(
        m=d.get("m", start.m),
        h=(d.get("h1", start.h[0]), d.get("h2", start.h[1])),
        s=(d.get("s1", start.s[0]), d.get("s2", start.s[1])),
        lam=d.get("lam", start.lam),
    )


def _fit(runs: Sequence[_Samples], free: Sequence[str], start: _Theta) -> _Fit:
    """Weighted Gauss-Newton over the free parameters (each group weighted by its residual
    variance, re-estimated twice); covariance from the weighted normal equations with each
    group's autocorrelation inflation."""

    def build(v: np.ndarray) -> _Theta:
        return _theta_of(free, v, start)

    v0 = {"m": start.m, "h1": start.h[0], "h2": start.h[1]}
    v0 |= {"s1": start.s[0], "s2": start.s[1], "lam": start.lam}
    v = np.array([v0[k] for k in free])
    steps = {"m": 1e-3, "h1": 1e-4, "h2": 1e-4, "s1": 1e-4, "s2": 1e-4, "lam": 1e-4}

    def groups(v: np.ndarray) -> list[np.ndarray]:
        th = build(v)
        per = [_residuals(x, th) for x in runs]
        return [np.concatenate([p[g] for p in per]) for g in range(2)]

    weights = [1.0, 1.0]
    cov = np.full((len(free), len(free)), np.inf)
    # blocks of BLOCK s (per log) for the covariance: residuals correlate within a block
    bid = []
    for j, x in enumerate(runs):
        bid.append(j * 100000 + np.floor((x.t - x.t[0]) / BLOCK).astype(int))
    b0 = np.concatenate(bid)
    blocks = [b0, np.repeat(b0, 4)]
    rms: tuple[float, ...] = ()
    for outer in range(3):
        for _ in range(8):
            g0 = groups(v)
            res = np.concatenate([w * r for w, r in zip(weights, g0, strict=True)])
            mask = np.isfinite(res)
            jac = np.zeros((mask.sum(), len(free)))
            for j, k in enumerate(free):
                dv = np.zeros(len(free))
                dv[j] = steps[k]
                gp = groups(v + dv)
                rp = np.concatenate([w * r for w, r in zip(weights, gp, strict=True)])
                jac[:, j] = (rp[mask] - res[mask]) / steps[k]
            delta, *_ = np.linalg.lstsq(jac, -res[mask], rcond=None)
            v = v + delta
            v = _clamp(free, v)
            if np.all(np.abs(delta) < [0.1 * steps[k] for k in free]):
                break
        g0 = groups(v)
        sig = [float(np.sqrt(np.nanmean(r**2))) if np.isfinite(r).any() else 1.0 for r in g0]
        sig = [max(s, 1e-6) for s in sig]
        rms = tuple(sig)
        weights = [1.0 / s for s in sig]
        if outer == 2:
            cov = _sandwich(groups, v, free, steps, sig, blocks)
    n = sum(int(np.isfinite(r).sum()) for r in groups(v))
    dof = max(len(np.unique(np.concatenate(blocks))) - len(free), 1)
    return _Fit(build(v), tuple(free), v, cov, rms, n, t95(dof))


def t95(dof: int) -> float:
    """The two-sided 95 % quantile of Student's t with `dof` degrees of freedom
    (Cornish-Fisher expansion about 1.96; 2.306 at 8, 2.086 at 20): a cluster-robust
    covariance from B blocks is used with B - p of them."""
    z, n = Z95, float(dof)
    return z + (z**3 + z) / (4 * n) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * n * n)


def _sandwich(groups, v, free, steps, sig, blocks) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Cluster-robust covariance H^-1 (sum_b s_b s_b^T) H^-1 of the weighted fit: H = J^T W J,
    s_b = J_b^T W r_b over blocks b (residuals may correlate within a block and differ in
    size between hover and transitions); scaled by B / (B - p) for the parameters fitted."""
    g0 = groups(v)
    jac = []
    for j, k in enumerate(free):
        dv = np.zeros(len(free))
        dv[j] = steps[k]
        jac.append([(gp - r0) / steps[k] for gp, r0 in zip(groups(v + dv), g0, strict=True)])
    hess = np.zeros((len(free), len(free)))
    scores: dict[int, np.ndarray] = {}
    for gi, r0 in enumerate(g0):
        m = np.isfinite(r0)
        jg = np.stack([jac[j][gi][m] for j in range(len(free))], axis=1) / sig[gi]
        rw = r0[m] / sig[gi]
        hess += jg.T @ jg
        for b in np.unique(blocks[gi][m]):
            sel = blocks[gi][m] == b
            scores[int(b)] = scores.get(int(b), 0.0) + jg[sel].T @ rw[sel]
    s = np.array(list(scores.values()))
    nb = len(s)
    meat = s.T @ s * (nb / max(nb - len(free), 1))
    hinv = np.linalg.pinv(hess)
    return hinv @ meat @ hinv


def _clamp(free: Sequence[str], v: np.ndarray) -> np.ndarray:
    lo = {"m": 0.0, "h1": 0.125, "h2": 0.125, "s1": 0.2, "s2": 0.2, "lam": -1.0}
    hi = {"m": 50.0, "h1": 0.6875, "h2": 0.6875, "s1": 5.0, "s2": 5.0, "lam": 1.0}
    return np.array([min(max(x, lo[k]), hi[k]) for k, x in zip(free, v, strict=True)])


# --- Theorem 5 and the drift ---------------------------------------------------------------


def _settled_still(d: FlightData, settle: float) -> np.ndarray:
    """Samples of still set-point windows, `settle` s after each window starts."""
    out = np.zeros(len(d.t), dtype=bool)
    ok = d.still & d.valid & np.all(np.isfinite(d.xi), axis=0)
    ok &= np.all(np.abs(np.nan_to_num(d.ez, nan=1.0)) < SETTLED_ERROR, axis=0)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        t0 = d.t[a]
        out[a:b] = d.t[a:b] >= t0 + settle
    return out


def _settle_time(config: Config, gamma: float) -> float:
    """4 time constants of the slowest vertical mode, s^3 + c(k_dz s^2 + k_pz s + k_iz
    sigma'(gamma)) (docs/stability.md, c about 1), and at least 5 s."""
    c = config.controller
    kp, kd, ki = c.gains.kp[2], c.gains.kd[2], c.gains.ki_z
    poles = np.roots([1.0, kd, kp, ki * float(sat_slope(gamma, c.saturation.i_z))])
    slow = min(-p.real for p in poles) if ki > 0 else 1.0
    return max(5.0, 4.0 / max(slow, 1e-3))


def _actuation_ratio(d: FlightData, th: _Theta, sel: np.ndarray, i: int) -> np.ndarray:
    """Delivered / commanded thrust of vehicle i at the samples `sel`: the identified
    firmware throttle curve over the config's (what actuation.py inverted), battery included."""
    p = _vehicle_params(d.config)[i]
    thr = d.rc[i, sel, p.throttle.channel - 1]
    c = np.array([throttle_control_in(int(v), p.throttle) for v in thr])
    true = _throttle_table(p, th.h[i])[c] * th.s[i] * (1.0 - th.lam * d.t[sel] / 60.0)
    cfg = _throttle_table(p, p.hover_throttle)[c]
    return true / np.maximum(cfg, 1e-6)


def _theorem5(d: FlightData, fit: _Fit) -> tuple[float, float, float] | str:
    """Bar mass from the integral's steady value (Theorem 5 extended to m^,
    docs/stability.md): at rest vehicle i is commanded (M_i + s_i m^)(g + sigma(k_iz xi_i)
    - k_pz sigma(e_iz)) (the P part is the small offset the battery's ramp leaves) and
    delivers c_i times that (c_i: the identified throttle curve over the config's, the
    battery included), which holds its share (M_i + s_i m) g, so
    m = sum_i [c_i (M_i + s_i m^)(g + ...) / g - M_i] (sum_i s_i = 1).
    Returns (m, standard error, settled seconds) or what is missing."""
    c = d.config.controller
    if c.type != "pid" or c.gains.ki_z <= 0.0:
        return "needs the PID law with k_iz > 0"
    s = d.config.system
    g = s.gravity
    shares = bar_shares(s.attachments)
    xi_typ = np.nanmedian(d.xi[:, d.still]) if d.still.any() else 0.0
    settle = _settle_time(d.config, c.gains.ki_z * float(xi_typ) if np.isfinite(xi_typ) else 0.0)
    sel = _settled_still(d, settle)
    dt = float(np.median(np.diff(d.t)))
    if sel.sum() * dt < MIN_HOVER:
        return (
            f"needs >= {MIN_HOVER:.0f} s of still set-point, settled ({settle:.0f} s after a "
            f"move, |p_iz - p_iz*| < {100 * SETTLED_ERROR:.0f} cm); the log has "
            f"{sel.sum() * dt:.1f} s"
        )
    cmd = [
        (s.vehicle_masses[i] + shares[i] * c.bar_mass) * _commanded_accel(d, i, sel) / g
        for i in (0, 1)
    ]

    def mass(th: _Theta) -> np.ndarray:
        first, second = (
            _actuation_ratio(d, th, sel, i) * cmd[i] - s.vehicle_masses[i] for i in (0, 1)
        )
        return first + second

    m = mass(fit.theta)
    se_noise = float(np.std(m)) * math.sqrt(_inflation(m, 200) / len(m))
    grad = np.zeros(len(fit.names))
    for j, k in enumerate(fit.names):
        if k == "m":
            continue
        dv = fit.values.copy()
        dv[j] += 1e-4
        th = _theta_of(fit.names, dv, fit.theta)
        grad[j] = (float(np.mean(mass(th))) - float(np.mean(m))) / 1e-4
    se_map = math.sqrt(max(float(grad @ fit.cov @ grad), 0.0))
    return float(np.mean(m)), math.hypot(se_noise, se_map), float(sel.sum() * dt)


def _commanded_accel(d: FlightData, i: int, sel: slice | np.ndarray) -> np.ndarray:
    """g + sigma(k_iz xi_i) - k_pz sigma(e_iz): the law's vertical command per unit of its
    assumed mass at a still set-point (43), the integral plus the P part the battery's ramp
    leaves (one integrator under a ramp keeps an offset; D is zero at rest)."""
    c = d.config.controller
    acc = np.asarray(sat(c.gains.ki_z * d.xi[i, sel], c.saturation.i_z))
    acc = acc - c.gains.kp[2] * np.asarray(sat(d.ez[i, sel], c.saturation.p[2]))
    return d.config.system.gravity + acc


def _drift(d: FlightData, th: _Theta | None) -> tuple[float, float] | str:
    """Thrust loss per minute from the integral's drift at still set-points. At rest the
    delivered thrust c_i(t) u_i(t) is constant, u_i the law's command (`_commanded_accel`,
    its integral and the P offset) and c_i = (1 - lam t / 60) P_h(x) / P_cfg(x) (the
    identified throttle curve over the config's, at the PWM x sent; 1 without a fit), so
    ln(u_i P_h / P_cfg) rises at lam / 60 (to first order). A straight line per settled
    still window (its own intercept), the slope pooled over both vehicles and windows."""
    c = d.config.controller
    if c.type != "pid" or c.gains.ki_z <= 0.0:
        return "needs the PID law with k_iz > 0"
    xi_typ = np.nanmedian(d.xi[:, d.still]) if d.still.any() else 0.0
    settle = _settle_time(d.config, c.gains.ki_z * float(xi_typ) if np.isfinite(xi_typ) else 0.0)
    sel = _settled_still(d, settle)
    dt = float(np.median(np.diff(d.t)))
    if sel.sum() * dt < MIN_HOVER:
        return f"needs >= {MIN_HOVER:.0f} s of settled still set-point (has {sel.sum() * dt:.1f} s)"
    edges = np.flatnonzero(np.diff(np.concatenate([[0], sel.astype(int), [0]])))
    windows = [(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if (b - a) * dt >= 3.0]
    if not windows:
        return "needs a settled still window of >= 3 s"
    pieces = []
    for a, b in windows:
        t = d.t[a:b] - d.t[a:b].mean()
        for i in (0, 1):
            y = np.log(_commanded_accel(d, i, slice(a, b)))
            if th is not None:
                w = np.zeros(len(d.t), dtype=bool)
                w[a:b] = True
                y = y + np.log(_actuation_ratio(d, replace(th, lam=0.0), w, i))
            pieces.append((t, y - y.mean()))
    den = sum(float(t @ t) for t, _ in pieces)
    slope = sum(float(t @ y) for t, y in pieces) / den
    r = np.concatenate([y - slope * t for t, y in pieces])
    se = float(np.std(r)) * math.sqrt(_inflation(r, 200) / den)
    return 60.0 * slope, 60.0 * se


# --- the rest: mocap, attitude loop, voltage --------------------------------------------------


def _mocap(d: FlightData) -> tuple[float, float, float, float]:
    """(median latency s, its spread s, position noise m, angle noise rad) of one log: the
    noise is the rms of the poses about their Savitzky-Golay fit, divided by sqrt(1 - h0)
    (h0 = the filter's centre weight, the share of white noise the fit keeps)."""
    dt = float(np.median(np.diff(d.t)))
    half = max(2, round(0.5 * SMOOTH_WINDOW / dt))
    ok = _spread_ok(d.valid, half)
    k = np.arange(-half, half + 1, dtype=float)
    h0 = float(np.linalg.pinv(np.vander(k, 4, increasing=True))[0][half])
    pos = [d.pb, d.q[0], d.q[1]]
    res = np.concatenate(
        [(p - savgol(np.where(d.valid[:, None], p, 0.0), half, dt))[ok] for p in pos]
    )
    ang = np.concatenate(
        [
            (d.r[i] - savgol(np.where(d.valid[:, None], d.r[i], 0.0), half, dt))[ok][:, :2]
            for i in (0, 1)
        ]
    )
    scale = 1.0 / math.sqrt(1.0 - h0)
    lat = d.latency
    return (
        float(np.median(lat)),
        float(np.percentile(lat, 97.5) - np.percentile(lat, 2.5)),
        float(np.sqrt(np.mean(res**2))) * scale,
        float(np.sqrt(np.mean(ang**2))) * scale,
    )


def _attitude(d: FlightData) -> tuple[float, float, float, float] | str:
    """The attitude loop achieved, from the commanded thrust direction r_d (the RC's lean
    targets through `thrust_direction` at the measured heading) and the measured axis r:
    the steady lean gain (least squares of r_h on r_dh) and k_theta of (36) from
    r_h' = k_theta (r_dh - r_h). Returns (gain, its se, k_theta, its se) or what is missing."""
    dt = float(np.median(np.diff(d.t)))
    half = max(2, round(0.5 * SMOOTH_WINDOW / dt))
    ok = _spread_ok(d.valid, half + 2)
    step = max(1, round(DECIMATE / dt))
    idx = np.flatnonzero(ok)[::step]
    vp = _vehicle_params(d.config)
    xs, ys, es, rates = [], [], [], []
    for i in (0, 1):
        rs = smooth(np.where(d.valid[:, None], d.r[i], 0.0), half, dt)
        rdot = smooth(np.where(d.valid[:, None], d.r[i], 0.0), half, dt, 1)
        rd = np.array(
            [
                thrust_direction(tg.roll, tg.pitch, float(h))
                for tg, h in zip(_targets(d, i, vp[i]), d.heading[i], strict=True)
            ]
        )
        rd = smooth(np.where(d.valid[:, None], rd, 0.0), half, dt)[idx, :2]
        xs.append(rd)
        ys.append(rs[idx, :2])
        es.append(rd - rs[idx, :2])
        rates.append(rdot[idx, :2])
    x, y, e, rd_ = (np.concatenate(a).ravel() for a in (xs, ys, es, rates))
    if len(x) < 50 or float(np.std(x)) < 0.002:
        return "needs lean commands: a transition tilting the vehicles >= 0.1 deg rms"
    gain = float(x @ y / (x @ x))
    rg = y - gain * x
    se_g = float(np.std(rg)) * math.sqrt(_inflation(rg) / float(x @ x))
    kt = float(e @ rd_ / (e @ e))
    rk = rd_ - kt * e
    se_k = float(np.std(rk)) * math.sqrt(_inflation(rk) / float(e @ e))
    return gain, se_g, kt, se_k


def _voltage(d: FlightData) -> tuple[float, float] | None:
    """The pack voltage's slope (V/min) and its se, pooled over the links; None without."""
    num = den = 0.0
    res = []
    slopes = []
    for t, v in d.voltage:
        if len(t) < 5 or np.ptp(t) < 5.0:
            continue
        tc = t - t.mean()
        b = float(tc @ (v - v.mean()) / (tc @ tc))
        slopes.append((b, tc))
        num += float(tc @ (v - v.mean()))
        den += float(tc @ tc)
        res.append(v - v.mean() - b * tc)
    if den <= 0.0:
        return None
    r = np.concatenate(res)
    return 60.0 * num / den, 60.0 * float(np.std(r)) / math.sqrt(den)


# --- the whole identification ---------------------------------------------------------------


def _pooled(values: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """Inverse-variance mean of (value, standard error) pairs and its standard error."""
    w = np.array([1.0 / max(se, 1e-12) ** 2 for _, se in values])
    v = np.array([x for x, _ in values])
    return float(w @ v / w.sum()), math.sqrt(1.0 / float(w.sum()))


def _force_fit(runs: Sequence[_Samples], base: Config) -> tuple[_Fit | None, str, float]:
    """The force model's fit (or what is missing) and the motor-throttle spread."""
    if not runs:
        return None, "needs tracked mocap frames with all three bodies", 0.0
    air = sum(int(x.bar_air.sum()) for x in runs)
    span = sum(float(np.ptp(x.t)) for x in runs)
    motor = np.concatenate(
        [
            _throttle_table(x.vehicles[i], x.vehicles[i].hover_throttle)[x.control[i][x.idx]]
            * x.boost[i][x.idx]
            for x in runs
            for i in (0, 1)
        ]
    )
    spread = float(np.percentile(motor, 95) - np.percentile(motor, 5))
    if air < MIN_SAMPLES:
        return (
            None,
            f"needs >= {MIN_SAMPLES * DECIMATE:.0f} s of tracked flight with the bar off the "
            f"floor (the logs have {air * DECIMATE:.1f} s)",
            spread,
        )
    swing = max(_swing(x) for x in runs)
    if swing < MIN_SWING:
        return (
            None,
            "needs a horizontal transition that swings the cables (rms tilt-cable difference "
            f"{swing:.4f} < {MIN_SWING}); in a still hover the bar's weight and the thrust "
            "maps are one number",
            spread,
        )
    v = base.vehicles
    start = _Theta(
        m=base.controller.integral_init_bar_mass or 0.1,
        h=(v[0].hover_throttle, v[1].hover_throttle),
        s=(1.0, 1.0),
        lam=0.0,
    )
    free = ["m", "h1", "h2"]
    if span >= MIN_DRIFT_SPAN:
        free.append("lam")
    if spread >= MIN_THROTTLE_RANGE:
        free += ["s1", "s2"]
    return _fit(runs, free, start), "", spread


def identify(paths: Sequence[Path | str], config: Config | None = None) -> Identification:
    """Identify from the logs (docs/identify.md). `config`: the config the table compares
    with and the patch amends (default: the first log's). Lost frames are NaN inside; the
    estimates that lack data say so (numpy's warnings about them are silenced)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _identify(paths, config)


def _identify(paths: Sequence[Path | str], config: Config | None) -> Identification:
    if not paths:
        raise LogError("identify needs at least one log")
    flights = [load_flight(p) for p in paths]
    base = config or flights[0].config
    runs = [x for x in (_samples(d) for d in flights) if x is not None]
    fit, missing, spread = _force_fit(runs, base)
    se = (
        {}
        if fit is None
        else {k: math.sqrt(max(fit.cov[j, j], 0.0)) for j, k in enumerate(fit.names)}
    )
    out: list[Estimate] = []
    v = base.vehicles
    for i in (0, 1):
        name, key = f"uav{i + 1} hover throttle", f"vehicles.{i}.hover_throttle"
        if fit is None:
            out.append(Estimate(name, key, v[i].hover_throttle, None, None, "", missing))
            continue
        note = "" if f"s{i + 1}" in se else "thrust_max held at the config's"
        out.append(
            Estimate(
                name,
                key,
                v[i].hover_throttle,
                fit.theta.h[i],
                fit.quantile * se[f"h{i + 1}"],
                "",
                note,
                fit.rms[1],
            )
        )
    for i in (0, 1):
        name = f"uav{i + 1} thrust max"
        if fit is not None and f"s{i + 1}" in se:
            out.append(
                Estimate(
                    name,
                    f"vehicles.{i}.thrust_max",
                    v[i].thrust_max,
                    fit.theta.s[i] * v[i].thrust_max,
                    fit.quantile * se[f"s{i + 1}"] * v[i].thrust_max,
                    "N",
                )
            )
            continue
        why = missing or (
            f"not separable from the hover throttle: needs a motor-throttle spread >= "
            f"{MIN_THROTTLE_RANGE} (the logs span {spread:.3f}); climbs and descents at "
            "different loads excite the curve's shape (its expo)"
        )
        out.append(Estimate(name, None, v[i].thrust_max, None, None, "N", why))
    c = base.controller
    if fit is None:
        out.append(
            Estimate("bar mass (force balance)", None, c.bar_mass, None, None, "kg", missing)
        )
        out.append(Estimate("bar mass (Theorem 5)", None, c.bar_mass, None, None, "kg", missing))
    else:
        out.append(
            Estimate(
                "bar mass (force balance)",
                None,
                c.bar_mass,
                fit.theta.m,
                fit.quantile * se["m"],
                "kg",
                "P&D (6) summed",
                fit.rms[0],
            )
        )
        t5 = [_theorem5(d, fit) for d in flights]
        ok = [(r[0], r[1]) for r in t5 if not isinstance(r, str)]
        if ok:
            m5, se5 = _pooled(ok)
            out.append(
                Estimate(
                    "bar mass (Theorem 5)",
                    None,
                    c.bar_mass,
                    m5,
                    fit.quantile * se5,
                    "kg",
                    "the integral's steady value",
                )
            )
        else:
            why = "; ".join(sorted({r for r in t5 if isinstance(r, str)}))
            out.append(Estimate("bar mass (Theorem 5)", None, c.bar_mass, None, None, "kg", why))
    loss = base.sim.battery.thrust_loss_per_minute
    if fit is not None and "lam" in se:
        out.append(
            Estimate(
                "thrust loss (force model)",
                None,
                loss,
                fit.theta.lam,
                fit.quantile * se["lam"],
                "1/min",
            )
        )
    else:
        why = missing or f"needs >= {MIN_DRIFT_SPAN:.0f} s of flight"
        out.append(Estimate("thrust loss (force model)", None, loss, None, None, "1/min", why))
    drifts = [_drift(d, None if fit is None else fit.theta) for d in flights]
    ok_d = [x for x in drifts if not isinstance(x, str)]
    if ok_d:
        lam, se_l = _pooled(ok_d)
        out.append(Estimate("thrust loss (integral drift)", None, loss, lam, Z95 * se_l, "1/min"))
    else:
        why = "; ".join(sorted({x for x in drifts if isinstance(x, str)}))
        out.append(Estimate("thrust loss (integral drift)", None, loss, None, None, "1/min", why))
    volts = [x for x in (_voltage(d) for d in flights) if x is not None]
    if volts:
        vs, vse = _pooled(volts)
        out.append(
            Estimate(
                "battery voltage slope", None, None, vs, Z95 * vse, "V/min", "/link battery voltage"
            )
        )
    else:
        why = "no /link battery voltage in the logs (fly and sim --wire logs have it)"
        out.append(Estimate("battery voltage slope", None, None, None, None, "V/min", why))
    mo = [_mocap(d) for d in flights]
    sm = base.sim.mocap
    out.append(
        Estimate(
            "mocap latency",
            None,
            sm.latency,
            float(np.median([m[0] for m in mo])),
            max(m[1] for m in mo) / 2,
            "s",
            "receive - capture, 95 % spread",
        )
    )
    out.append(
        Estimate(
            "mocap position noise",
            None,
            sm.position_noise,
            float(np.mean([m[2] for m in mo])),
            None,
            "m",
            "about the smoothed poses",
        )
    )
    out.append(
        Estimate(
            "mocap angle noise",
            None,
            sm.angle_noise,
            float(np.mean([m[3] for m in mo])),
            None,
            "rad",
            "vehicle axes",
        )
    )
    att = [_attitude(d) for d in flights]
    ok_a = [a for a in att if not isinstance(a, str)]
    if ok_a:
        gain, se_g = _pooled([(a[0], a[1]) for a in ok_a])
        kt, se_k = _pooled([(a[2], a[3]) for a in ok_a])
        out.append(
            Estimate(
                "lean gain (steady)", None, 1.0, gain, Z95 * se_g, "", "measured / commanded tilt"
            )
        )
        out.append(
            Estimate(
                "attitude gain k_theta",
                None,
                base.system.attitude_gain,
                kt,
                Z95 * se_k,
                "1/s",
                "(36), system.attitude_gain (not patched)",
            )
        )
    else:
        why = "; ".join(sorted({a for a in att if isinstance(a, str)}))
        out.append(Estimate("lean gain (steady)", None, 1.0, None, None, "", why))
        out.append(
            Estimate(
                "attitude gain k_theta", None, base.system.attitude_gain, None, None, "1/s", why
            )
        )
    return Identification(tuple(out), tuple(str(p) for p in paths))


# --- output ----------------------------------------------------------------------------------


def format_identification(ident: Identification) -> str:
    """The table: config value, estimate, 95 % interval, change, residual or what is missing."""
    lines = [
        f"identify: {len(ident.logs)} log(s): " + ", ".join(ident.logs),
        f"{'quantity':30s} {'config':>10s} {'estimate':>10s} {'95% +-':>9s} {'change':>8s}  note",
    ]

    def num(x: float | None) -> str:
        return "-" if x is None else f"{x:10.4g}"

    for e in ident.estimates:
        change = ""
        if e.value is not None and e.config not in (None, 0.0):
            change = f"{100 * (e.value - e.config) / abs(e.config):+7.1f}%"
        note = e.note
        if e.residual is not None:
            note = (note + "; " if note else "") + f"residual rms {e.residual:.3g}"
        unit = f" {e.unit}" if e.unit else ""
        lines.append(
            f"{e.name + unit:30s} {num(e.config):>10s} {num(e.value):>10s} "
            f"{(f'{e.interval:9.2g}' if e.interval is not None else '-'):>9s} {change:>8s}  {note}"
        )
    ov = patch_overrides(ident)
    lines.append("patch: " + (" ".join(f"--set {o}" for o in ov) if ov else "nothing identified"))
    return "\n".join(lines)


def patch_values(ident: Identification) -> dict[str, float]:
    """Dotted config key -> estimate, for the estimates that are config values."""
    out: dict[str, float] = {}
    for e in ident.estimates:
        if e.key is not None and e.value is not None:
            out[e.key] = round(float(e.value), 5)
    bars = [
        (e.value, e.interval / Z95)
        for e in ident.estimates
        if e.name.startswith("bar mass") and e.value is not None and e.interval
    ]
    if bars:  # the warm start: the integral starts where it holds this bar (Theorem 5)
        out["controller.integral_init_bar_mass"] = round(_pooled(bars)[0], 5)
    return out


def patch_overrides(ident: Identification) -> list[str]:
    """The patch as `--set`-style ``key=value`` items."""
    return [f"{k}={v}" for k, v in patch_values(ident).items()]


def write_patch(ident: Identification, path: Path | str) -> None:
    """A YAML mapping of dotted keys (``--set`` keys) to the estimates."""
    text = "# groundstation identify: " + ", ".join(ident.logs) + "\n"
    text += "# apply with: groundstation sim --set KEY=VALUE for each line\n"
    text += yaml.safe_dump(patch_values(ident), sort_keys=False)
    Path(path).write_text(text)


def load_patch(path: Path | str) -> list[str]:
    """A patch file as `--set` overrides (ConfigError-free: keys are validated on use)."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    return [f"{k}={v}" for k, v in data.items()]


# --- the pre-flight check ----------------------------------------------------------------


def integral_settling(
    path: Path | str, reference: Config | None = None
) -> tuple[float, float, float] | None:
    """(start, settled, sigma_iz) of a log's integral as forces sigma(k_iz xi), m/s^2: the
    median over its first settled still set-point window, against its start: the
    warm start's steady_integral(integral_init_bar_mass) of the log's config, or, when that
    is null (fly builds the integral from 0 on the floor), of `reference`'s, else the first
    logged xi. The vehicle with the larger difference. None when the log has no integral."""
    d = load_flight(path)
    c = d.config.controller
    if c.type != "pid" or c.gains.ki_z <= 0.0 or not np.isfinite(d.xi).any():
        return None
    xi_typ = np.nanmedian(d.xi[:, d.still]) if d.still.any() else 0.0
    ok = _settled_still(d, _settle_time(d.config, c.gains.ki_z * float(np.nan_to_num(xi_typ))))
    if not ok.any():
        return None
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    settled = np.median(d.xi[:, edges[0] : edges[1]], axis=1)  # the first: least battery drain
    start = d.xi[:, np.flatnonzero(np.all(np.isfinite(d.xi), axis=0))[0]]
    init = c.integral_init_bar_mass
    if init is None and reference is not None:
        init = reference.controller.integral_init_bar_mass
    if init is not None:
        law = PidLaw(
            PidGains(c.gains.kp, c.gains.kd, c.gains.ki_z),
            PidSaturation(c.saturation.p, c.saturation.d, c.saturation.i_z),
            law_model(d.config),
            windup_fraction=c.windup_fraction,
        )
        with contextlib.suppress(ValueError):  # beyond the integral's authority: as logged
            start = law.steady_integral(init)
    fs = np.asarray(sat(c.gains.ki_z * np.asarray(start), c.saturation.i_z))
    fe = np.asarray(sat(c.gains.ki_z * settled, c.saturation.i_z))
    k = int(np.argmax(np.abs(fe - fs)))
    return float(fs[k]), float(fe[k]), float(c.saturation.i_z)


def previous_integral_warning(config: Config) -> tuple[bool, str]:
    """The pre-flight check on the previous flight (the newest fly-*.mcap in
    recorder.directory): (warn, detail); warn when its integral settled more than
    supervisor.integral_warning sigma_iz from its start."""
    log = previous_flight_log(config.recorder.directory)
    if log is None:
        return False, "no previous flight log"
    try:
        got = integral_settling(log, config)
    except (LogError, McapError, ValueError, KeyError, IndexError, TypeError, OSError) as exc:
        return False, f"{log.name}: not readable ({exc})"  # an old or torn log: no verdict
    if got is None:
        return False, f"{log.name}: no settled integral"
    start, settled, bound = got
    frac = abs(settled - start) / bound
    limit = config.supervisor.integral_warning
    detail = (
        f"{log.name}: sigma(k_iz xi) settled at {settled:.2f} m/s^2 from {start:.2f} "
        f"({100 * frac:.0f}% of sigma_iz, limit {100 * limit:.0f}%)"
    )
    if frac > limit:
        detail += ": the model is off, run groundstation identify on it"
    return frac > limit, detail


def previous_flight_log(directory: Path | str) -> Path | None:
    """The newest ``fly-*.mcap`` in `directory` (None if there is none)."""
    logs = sorted(Path(directory).glob("fly-*.mcap"), key=lambda p: p.stat().st_mtime)
    return logs[-1] if logs else None
