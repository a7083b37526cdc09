"""P&D Section V: companion matrices C_n (13), the polynomials Gamma_3..5 (16)-(18) and Routh's
criterion (14), (19).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["companion", "gamma3", "gamma4", "gamma5", "is_hurwitz", "routh_first_column"]


def companion(a: Sequence[float]) -> np.ndarray:
    """C_n(a) of (13): ones on the superdiagonal, -a in the last row; its characteristic
    polynomial is s^n + a_{n-1} s^{n-1} + ... + a_0."""
    coeffs = np.asarray(a, dtype=float)
    n = coeffs.size
    c = np.zeros((n, n))
    c[np.arange(n - 1), np.arange(1, n)] = 1.0
    c[-1, :] = -coeffs
    return c


def gamma3(p: Sequence[float], k: Sequence[float]) -> tuple[float, ...]:
    """Coefficients (a0, a1, a2) of Gamma_3 (16): (p3 kp + p3 p2, p3 kd + p2, p3)."""
    _p1, p2, p3 = p
    kp, kd = k
    return (p3 * kp + p3 * p2, p3 * kd + p2, p3)


def gamma4(p: Sequence[float], k: Sequence[float]) -> tuple[float, ...]:
    """Coefficients of Gamma_4 (17): (p1 kp, p1 kd, kp + p1 + p2, kd)."""
    p1, p2, _p3 = p
    kp, kd = k
    return (p1 * kp, p1 * kd, kp + p1 + p2, kd)


def gamma5(p: Sequence[float], k: Sequence[float]) -> tuple[float, ...]:
    """Coefficients of Gamma_5 (18): p3 e + (p1 + p2) e_4, e = (p1 kp, p1 kd, kp+p1+p2, kd, 1)."""
    p1, p2, p3 = p
    kp, kd = k
    e = (p1 * kp, p1 * kd, kp + p1 + p2, kd, 1.0)
    return tuple(p3 * ei + (p1 + p2) * (i == 3) for i, ei in enumerate(e))


def routh_first_column(a: Sequence[float]) -> np.ndarray:
    """First column of the Routh table of s^n + a_{n-1} s^{n-1} + ... + a_0 ((19) in general).

    A zero pivot yields -inf/nan entries (not Hurwitz)."""
    poly = [1.0, *reversed([float(x) for x in a])]
    n = len(poly)
    rows = [poly[0::2], poly[1::2]]
    width = len(rows[0])
    rows = [r + [0.0] * (width - len(r)) for r in rows]
    for _ in range(n - 2):
        r1, r2 = rows[-2], rows[-1]
        if r2[0] == 0.0:
            rows.append([-math.inf] * width)
            break
        nxt = [(r2[0] * r1[j + 1] - r1[0] * r2[j + 1]) / r2[0] for j in range(width - 1)]
        rows.append([*nxt, 0.0])
    return np.array([r[0] for r in rows[:n]])


def is_hurwitz(a: Sequence[float]) -> bool:
    """C_n(a) Hurwitz by Routh's criterion: the first column all positive."""
    col = routh_first_column(a)
    return bool(np.all(np.isfinite(col)) and np.all(col > 0.0))
