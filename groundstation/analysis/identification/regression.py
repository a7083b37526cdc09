"""The statistics of identify's estimates: 95 % quantiles, the variance inflation of
correlated residuals, the cluster-robust covariance of a weighted fit, and the pooled mean of
several logs' estimates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["Z95", "inflation", "pooled", "sandwich", "t95"]

Z95 = 1.96  # two-sided 95 % normal quantile: the stated intervals are +- Z95 standard errors


def t95(dof: int) -> float:
    """The two-sided 95 % quantile of Student's t with `dof` degrees of freedom
    (Cornish-Fisher expansion about 1.96; 2.306 at 8, 2.086 at 20): a cluster-robust
    covariance from B blocks is used with B - p of them."""
    z, n = Z95, float(dof)
    return z + (z**3 + z) / (4 * n) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * n * n)


def inflation(res: np.ndarray, lags: int = 10) -> float:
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


def sandwich(groups, v, free, steps, sig, blocks) -> np.ndarray:  # type: ignore[no-untyped-def]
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


def pooled(values: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """Inverse-variance mean of (value, standard error) pairs and its standard error."""
    w = np.array([1.0 / max(se, 1e-12) ** 2 for _, se in values])
    v = np.array([x for x, _ in values])
    return float(w @ v / w.sum()), math.sqrt(1.0 / float(w.sum()))
