"""The smoothing of identify's signals: a Savitzky-Golay filter (the mocap noise), the Hann
kernel every fit's signals go through, the samples whose whole window is valid, and those
where a body is off the floor.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "AIRBORNE",
    "DECIMATE",
    "FLOOR",
    "SMOOTH_WINDOW",
    "airborne",
    "hann",
    "savgol",
    "smooth",
    "spread_ok",
]

SMOOTH_WINDOW = 1.0  # s, Savitzky-Golay window for poses and their derivatives

DECIMATE = 0.1  # s between the samples the fit uses (about independent after smoothing)

AIRBORNE = 0.05  # m above a body's lowest logged height: off the floor

FLOOR = 0.25  # m: a body whose lowest logged height is below this rested on the floor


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


def spread_ok(valid: np.ndarray, half: int) -> np.ndarray:
    """Samples whose whole smoothing window is valid."""
    bad = (~valid).astype(float)
    window = np.convolve(bad, np.ones(2 * half + 1), mode="same")
    ok = window == 0.0
    ok[:half] = False
    ok[len(ok) - half :] = False
    return ok


def airborne(z: np.ndarray, logged: np.ndarray) -> np.ndarray:
    """Off the floor: more than AIRBORNE above the lowest logged height when that is within
    FLOOR of z = 0 (the body rested on the floor), else always (it never landed)."""
    low = float(np.nanmin(logged)) if len(logged) else 0.0
    if low > FLOOR:
        return np.isfinite(z)
    return np.nan_to_num(z, nan=-np.inf) > low + AIRBORNE
