"""The bar-yaw damping gain k_psi (beyond P&D): the gain that makes the linearised loop's
slowest mode fastest (`check --suggest k_psi`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from groundstation.analysis.certificate.analytic import assumption2_holds, yaw_damping_interval
from groundstation.analysis.certificate.closed_loop import ClosedLoop, numerical_modes
from groundstation.analysis.certificate.inputs import CertInputs
from groundstation.analysis.certificate.results import Mode

__all__ = ["YawSuggestion", "suggest_k_psi"]


@dataclass(frozen=True)
class YawSuggestion:
    """`suggest_k_psi`'s answer (1/s). k_psi: the suggested gain.  slowest: the loop's
    slowest mode there; paper: at k_psi = 0.  yaw: the slowest psi mode there.  plateau:
    (lo, hi), the gains whose slowest mode is within `rtol` of the fastest reachable.
    unstable_end: the smallest gain (numerical, to 1e-4) whose loop is not Hurwitz, None if
    none below `k_max`.  analytic_end: `yaw_damping_interval`'s upper end (Assumption 2)."""

    k_psi: float
    slowest: Mode
    paper: Mode
    yaw: Mode | None
    plateau: tuple[float, float]
    unstable_end: float | None
    analytic_end: float | None
    evaluated: int

    @property
    def speedup(self) -> float:
        """How many times faster the slowest mode decays than with k_psi = 0."""
        return self.slowest.eigenvalue.real / self.paper.eigenvalue.real

    @property
    def margin(self) -> float | None:
        """unstable_end / k_psi (above 1: the suggested gain is stable)."""
        return None if self.unstable_end is None else self.unstable_end / self.k_psi


def suggest_k_psi(
    inp: CertInputs, points: int = 48, k_max: float = 32.0, rtol: float = 1e-3
) -> YawSuggestion:
    """Sweep k_psi on the numerical linearisation (`numerical_modes`) and suggest the gain
    that makes the loop's slowest mode fastest.

    The unstable end is bracketed by doubling from 1/4 and bisected. Once the yaw mode is
    faster than every other motion the slowest mode is one k_psi does not touch (the z pair
    for the paper's system), so the best value is a plateau: the suggestion is its middle
    (rounded to 0.01 1/s), the gain farthest from both gains where yaw is the slowest mode
    again, which leaves margin for what the linearisation omits (estimator lag, latency).
    Where the optimum is a single gain the plateau shrinks to it. ValueError if the loop is
    not Hurwitz at k_psi = 0 or has no equilibrium."""
    evals = 0

    def modes_at(k: float) -> list[Mode]:
        nonlocal evals
        evals += 1
        return numerical_modes(ClosedLoop(replace(inp, k_psi=k)))[0]

    def slowest(modes: list[Mode], motion: str | None = None) -> Mode | None:
        picked = [md for md in modes if motion is None or md.motion == motion]
        return max(picked, key=lambda md: md.eigenvalue.real) if picked else None

    def rate(k: float) -> float:
        return slowest(modes_at(k)).eigenvalue.real  # type: ignore[union-attr]

    paper = slowest(modes_at(0.0))
    if paper is None or paper.eigenvalue.real >= -1e-9:
        raise ValueError("the loop is not Hurwitz at k_psi = 0: certify the other gains first")
    end: float | None = None
    lo, hi = 0.0, 0.25
    while hi <= k_max:
        if rate(hi) >= -1e-9:
            end = hi
            break
        lo, hi = hi, 2.0 * hi
    if end is not None:
        while hi - lo > 1e-4 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if rate(mid) < -1e-9 else (lo, mid)
        end = hi
    top = lo if end is None else end
    grid = [top * j / points for j in range(points)]
    rates = [rate(k) for k in grid]
    best = min(rates)
    level = best + rtol * abs(best)
    inside = [j for j, r in enumerate(rates) if r <= level]
    j0, j1 = inside[0], inside[-1]

    def edge(a: float, b: float) -> float:  # r(a) and r(b) on either side of level
        ra = rate(a) <= level
        for _ in range(20):
            mid = 0.5 * (a + b)
            if (rate(mid) <= level) == ra:
                a = mid
            else:
                b = mid
        return 0.5 * (a + b)

    left = edge(grid[j0 - 1], grid[j0]) if j0 > 0 else 0.0
    right = edge(grid[j1], grid[j1 + 1]) if j1 + 1 < points else top
    k = round(0.5 * (left + right), 2) or 0.01
    modes = modes_at(k)
    analytic = yaw_damping_interval(inp)[1] if assumption2_holds(inp) else None
    return YawSuggestion(
        k_psi=k,
        slowest=slowest(modes),  # type: ignore[arg-type]
        paper=paper,
        yaw=slowest(modes, "psi"),
        plateau=(left, right),
        unstable_end=end,
        analytic_end=analytic,
        evaluated=evals,
    )
