"""The force model of identify: the vehicles' hover throttles and thrust scales, the bar's
mass and the battery's thrust loss fitted to P&D (6) with the cable tensions eliminated (the
vertical force balance of the three bodies, each vehicle's horizontal balance), by weighted
Gauss-Newton with a cluster-robust covariance (docs/identify.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.analysis.identification.firmware import (
    stick_targets,
    throttle_table,
    vehicle_params,
)
from groundstation.analysis.identification.flight_data import FlightData
from groundstation.analysis.identification.regression import sandwich, t95
from groundstation.analysis.identification.sensing import mocap_figures
from groundstation.analysis.identification.smoothing import (
    DECIMATE,
    SMOOTH_WINDOW,
    airborne,
    hann,
    smooth,
    spread_ok,
)
from groundstation.config import Config
from sitl.model.arducopter import (
    ArduCopterParams,
    angle_boost,
    throttle_control_in,
)

__all__ = [
    "BLOCK",
    "MIN_DRIFT_SPAN",
    "MIN_SAMPLES",
    "MIN_SWING",
    "MIN_THROTTLE_RANGE",
    "Fit",
    "Samples",
    "Theta",
    "fit_samples",
    "force_fit",
    "theta_of",
]

MIN_SAMPLES = 100  # decimated samples (10 s) the force fit needs

BLOCK = 5.0  # s, blocks of the cluster-robust covariance

MIN_DRIFT_SPAN = 20.0  # s of flight before the force model fits a battery drift

MIN_SWING = 0.002  # rms of tan(thrust tilt) - tan(cable angle) that separates bar and thrust

MIN_THROTTLE_RANGE = 0.15  # motor-throttle spread (5-95 %) that excites the curve's shape


@dataclass(frozen=True)
class Samples:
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


def fit_samples(d: FlightData) -> Samples | None:
    """Smooth poses to accelerations, cable directions and thrust axes, decimate."""
    dt = float(np.median(np.diff(d.t)))
    half = max(2, round(0.5 * SMOOTH_WINDOW / dt))
    even = np.abs(np.diff(d.t, prepend=d.t[0] - dt) - dt) < 0.5 * dt
    ok = spread_ok(d.valid & even, half + 2)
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
    vp = vehicle_params(d.config)
    control = np.zeros((2, len(d.t)), dtype=int)
    boost = np.ones((2, len(d.t)))
    for i in (0, 1):
        p = vp[i]
        thr = d.rc[i, :, p.throttle.channel - 1]
        control[i] = [throttle_control_in(int(v), p.throttle) for v in thr]
        if p.angle_boost:
            boost[i] = [angle_boost(1.0, tg.roll, tg.pitch) for tg in stick_targets(d, i, p)]
    bar_air = airborne(pbs[:, 2], d.pb[d.valid, 2])[idx]
    veh_air = (airborne(qz[0], d.q[0][d.valid, 2]) & airborne(qz[1], d.q[1][d.valid, 2]))[idx]
    kappa = _attenuation(d, half, [r[idx] for r in rs], [c[idx] for c in nc], veh_air)
    return Samples(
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


def _attenuation(
    d: FlightData, half: int, rs: list[np.ndarray], nc: list[np.ndarray], air: np.ndarray
) -> np.ndarray:
    """kappa (2, 2), the errors-in-variables factor of each vehicle's and axis' regressor
    tan(thrust tilt) - tan(cable angle) at the samples: the smoothed tilt keeps h0 sigma_a^2
    of the mocap's angle noise; scaling the regressor by kappa = 1 - that / its mean square
    undoes the attenuation."""
    noise = float(np.sum(hann(half) ** 2)) * mocap_figures(d)[3] ** 2
    kappa = np.ones((2, 2))
    for i in (0, 1):
        reg = rs[i][:, :2] / rs[i][:, 2:3] - nc[i][:, :2] / nc[i][:, 2:3]
        ms = np.mean(reg[air] ** 2, axis=0) if air.any() else np.ones(2)
        kappa[i] = np.clip(1.0 - noise / np.maximum(ms, 1e-12), 0.05, 1.0)
    return kappa


@dataclass(frozen=True)
class Theta:
    """The force model's parameters: bar mass m (kg), hover throttles h_i, thrust scales
    s_i (thrust_max / the config's), battery thrust loss lam (fraction per minute)."""

    m: float
    h: tuple[float, float]
    s: tuple[float, float]
    lam: float


def _vertical_thrust(x: Samples, th: Theta, i: int) -> np.ndarray:
    """F_i e3 (N): thrust_max s_i (1 - lam t / 60) motor(PWM; h_i) r_i e3 (the firmware's
    STABILIZE throttle path, sitl/model/arducopter.py; battery full at the log's start)."""
    p = x.vehicles[i]
    pilot = throttle_table(p, th.h[i])[x.control[i]]
    motor = np.clip(pilot * x.boost[i], 0.0, 1.0)
    k = 1.0 - th.lam * x.t_full / 60.0
    f = p.thrust_max * th.s[i] * k * motor * x.rz[i]
    return smooth(f, x.half, x.dt)[x.idx]


def _residuals(x: Samples, th: Theta) -> list[np.ndarray]:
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


def _swing(x: Samples) -> float:
    """rms of tan(thrust tilt) - tan(cable angle), over both vehicles and axes: what lets the
    vehicles' horizontal balance weigh their thrust apart from the bar."""
    d = [x.r[i][:, :2] / x.r[i][:, 2:3] - x.nc[i][:, :2] / x.nc[i][:, 2:3] for i in (0, 1)]
    dd = np.concatenate(d)[np.concatenate([x.veh_air, x.veh_air])]
    dd = dd - dd.mean(axis=0) if len(dd) else dd
    return float(np.sqrt(np.mean(dd**2))) if len(dd) else 0.0


@dataclass(frozen=True)
class Fit:
    theta: Theta
    names: tuple[str, ...]
    values: np.ndarray
    cov: np.ndarray
    rms: tuple[float, ...]
    samples: int
    quantile: float  # the 95 % two-sided Student t quantile of the cluster-robust covariance


def theta_of(free: Sequence[str], v: np.ndarray, start: Theta) -> Theta:
    """`start` with the free parameters (names m, h1, h2, s1, s2, lam) set to v."""
    d = dict(zip(free, (float(a) for a in v), strict=True))
    return Theta(
        m=d.get("m", start.m),
        h=(d.get("h1", start.h[0]), d.get("h2", start.h[1])),
        s=(d.get("s1", start.s[0]), d.get("s2", start.s[1])),
        lam=d.get("lam", start.lam),
    )


def _fit(runs: Sequence[Samples], free: Sequence[str], start: Theta) -> Fit:
    """Weighted Gauss-Newton over the free parameters (each group weighted by its residual
    variance, re-estimated twice); covariance from the weighted normal equations with each
    group's autocorrelation inflation."""

    def build(v: np.ndarray) -> Theta:
        return theta_of(free, v, start)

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
            cov = sandwich(groups, v, free, steps, sig, blocks)
    n = sum(int(np.isfinite(r).sum()) for r in groups(v))
    dof = max(len(np.unique(np.concatenate(blocks))) - len(free), 1)
    return Fit(build(v), tuple(free), v, cov, rms, n, t95(dof))


def _clamp(free: Sequence[str], v: np.ndarray) -> np.ndarray:
    lo = {"m": 0.0, "h1": 0.125, "h2": 0.125, "s1": 0.2, "s2": 0.2, "lam": -1.0}
    hi = {"m": 50.0, "h1": 0.6875, "h2": 0.6875, "s1": 5.0, "s2": 5.0, "lam": 1.0}
    return np.array([min(max(x, lo[k]), hi[k]) for k, x in zip(free, v, strict=True)])


def force_fit(runs: Sequence[Samples], base: Config) -> tuple[Fit | None, str, float]:
    """The force model's fit (or what is missing) and the motor-throttle spread."""
    if not runs:
        return None, "needs tracked mocap frames with all three bodies", 0.0
    air = sum(int(x.bar_air.sum()) for x in runs)
    span = sum(float(np.ptp(x.t)) for x in runs)
    motor = np.concatenate(
        [
            throttle_table(x.vehicles[i], x.vehicles[i].hover_throttle)[x.control[i][x.idx]]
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
    start = Theta(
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
