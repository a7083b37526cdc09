"""identify's estimates from the law's integral at a still set-point: the bar's mass through
Theorem 5 extended to the law's bar mass m^ (docs/stability.md) and the battery's thrust loss
from the integral's drift.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from groundstation.analysis.identification.firmware import throttle_table, vehicle_params
from groundstation.analysis.identification.flight_data import FlightData
from groundstation.analysis.identification.force_balance import Fit, Theta, theta_of
from groundstation.analysis.identification.regression import inflation
from groundstation.config import Config
from groundstation.control.pid_law import (
    bar_shares,
    sat,
    sat_slope,
)
from sitl.model.arducopter import (
    throttle_control_in,
)

__all__ = [
    "MIN_HOVER",
    "SETTLED_ERROR",
    "integral_drift",
    "settle_time",
    "settled_still",
    "theorem5_bar_mass",
]

SETTLED_ERROR = 0.03  # m: |p_iz - p_iz*| below this counts as settled (with the settle time)

MIN_HOVER = 8.0  # s of settled still set-point the integral and drift estimates need


def settled_still(d: FlightData, settle: float) -> np.ndarray:
    """Samples of still set-point windows, `settle` s after each window starts."""
    out = np.zeros(len(d.t), dtype=bool)
    ok = d.still & d.valid & np.all(np.isfinite(d.xi), axis=0)
    ok &= np.all(np.abs(np.nan_to_num(d.ez, nan=1.0)) < SETTLED_ERROR, axis=0)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        t0 = d.t[a]
        out[a:b] = d.t[a:b] >= t0 + settle
    return out


def settle_time(config: Config, gamma: float) -> float:
    """4 time constants of the slowest vertical mode, s^3 + c(k_dz s^2 + k_pz s + k_iz
    sigma'(gamma)) (docs/stability.md, c about 1), and at least 5 s."""
    c = config.controller
    kp, kd, ki = c.gains.kp[2], c.gains.kd[2], c.gains.ki_z
    poles = np.roots([1.0, kd, kp, ki * float(sat_slope(gamma, c.saturation.i_z))])
    slow = min(-p.real for p in poles) if ki > 0 else 1.0
    return max(5.0, 4.0 / max(slow, 1e-3))


def _actuation_ratio(d: FlightData, th: Theta, sel: np.ndarray, i: int) -> np.ndarray:
    """Delivered / commanded thrust of vehicle i at the samples `sel`: the identified
    firmware throttle curve over the config's (what actuation.py inverted), battery included."""
    p = vehicle_params(d.config)[i]
    thr = d.rc[i, sel, p.throttle.channel - 1]
    c = np.array([throttle_control_in(int(v), p.throttle) for v in thr])
    true = throttle_table(p, th.h[i])[c] * th.s[i] * (1.0 - th.lam * d.t[sel] / 60.0)
    cfg = throttle_table(p, p.hover_throttle)[c]
    return true / np.maximum(cfg, 1e-6)


def theorem5_bar_mass(d: FlightData, fit: Fit) -> tuple[float, float, float] | str:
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
    settle = settle_time(d.config, c.gains.ki_z * float(xi_typ) if np.isfinite(xi_typ) else 0.0)
    sel = settled_still(d, settle)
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

    def mass(th: Theta) -> np.ndarray:
        first, second = (
            _actuation_ratio(d, th, sel, i) * cmd[i] - s.vehicle_masses[i] for i in (0, 1)
        )
        return first + second

    m = mass(fit.theta)
    se_noise = float(np.std(m)) * math.sqrt(inflation(m, 200) / len(m))
    grad = np.zeros(len(fit.names))
    for j, k in enumerate(fit.names):
        if k == "m":
            continue
        dv = fit.values.copy()
        dv[j] += 1e-4
        th = theta_of(fit.names, dv, fit.theta)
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


def integral_drift(d: FlightData, th: Theta | None) -> tuple[float, float] | str:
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
    settle = settle_time(d.config, c.gains.ki_z * float(xi_typ) if np.isfinite(xi_typ) else 0.0)
    sel = settled_still(d, settle)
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
    se = float(np.std(r)) * math.sqrt(inflation(r, 200) / den)
    return 60.0 * slope, 60.0 * se
