"""identify's estimates of the chain around the law: the mocap's latency and noise, the
attitude loop actually achieved (the steady lean gain and k_theta of P&D (36)) and the
battery voltage's slope.
"""

from __future__ import annotations

import math

import numpy as np

from groundstation.analysis.identification.firmware import stick_targets, vehicle_params
from groundstation.analysis.identification.flight_data import FlightData
from groundstation.analysis.identification.regression import inflation
from groundstation.analysis.identification.smoothing import (
    DECIMATE,
    SMOOTH_WINDOW,
    airborne,
    savgol,
    smooth,
    spread_ok,
)
from sitl.model.arducopter import (
    thrust_direction,
)

__all__ = ["attitude_loop", "mocap_figures", "voltage_slope"]


def mocap_figures(d: FlightData) -> tuple[float, float, float, float]:
    """(median latency s, its spread s, position noise m, angle noise rad) of one log: the
    noise is the rms of the poses about their Savitzky-Golay fit, divided by sqrt(1 - h0)
    (h0 = the filter's centre weight, the share of white noise the fit keeps), over the
    windows where every body is airborne (a touchdown or a cable going taut is no smooth
    motion the fit follows: its residual is not noise)."""
    dt = float(np.median(np.diff(d.t)))
    half = max(2, round(0.5 * SMOOTH_WINDOW / dt))
    air = d.valid & airborne(d.pb[:, 2], d.pb[d.valid, 2])
    for q in d.q:
        air &= airborne(q[:, 2], q[d.valid, 2])
    ok = spread_ok(air, half)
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


def attitude_loop(d: FlightData) -> tuple[float, float, float, float] | str:
    """The attitude loop achieved, from the commanded thrust direction r_d (the RC's lean
    targets through `thrust_direction` at the measured heading) and the measured axis r:
    the steady lean gain (least squares of r_h on r_dh) and k_theta of (36) from
    r_h' = k_theta (r_dh - r_h). Returns (gain, its se, k_theta, its se) or what is missing."""
    dt = float(np.median(np.diff(d.t)))
    half = max(2, round(0.5 * SMOOTH_WINDOW / dt))
    ok = spread_ok(d.valid, half + 2)
    step = max(1, round(DECIMATE / dt))
    idx = np.flatnonzero(ok)[::step]
    vp = vehicle_params(d.config)
    xs, ys, es, rates = [], [], [], []
    for i in (0, 1):
        rs = smooth(np.where(d.valid[:, None], d.r[i], 0.0), half, dt)
        rdot = smooth(np.where(d.valid[:, None], d.r[i], 0.0), half, dt, 1)
        rd = np.array(
            [
                thrust_direction(tg.roll, tg.pitch, float(h))
                for tg, h in zip(stick_targets(d, i, vp[i]), d.heading[i], strict=True)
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
    se_g = float(np.std(rg)) * math.sqrt(inflation(rg) / float(x @ x))
    kt = float(e @ rd_ / (e @ e))
    rk = rd_ - kt * e
    se_k = float(np.std(rk)) * math.sqrt(inflation(rk) / float(e @ e))
    return gain, se_g, kt, se_k


def voltage_slope(d: FlightData) -> tuple[float, float] | None:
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
