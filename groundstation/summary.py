"""The per-phase summary that `sim`, `sim --wire` and `fly` print: errors sampled 1 s before
each mission phase ends, peaks over the phase, kept as running statistics (`PhaseStats`)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from groundstation.config import Mission

__all__ = ["PhaseStats", "PhaseSummary", "format_phases", "phase_bounds"]


@dataclass(frozen=True)
class PhaseSummary:
    """One mission phase: the bar's errors 1 s before its end, its peaks over the phase."""

    start: float
    end: float
    sampled_at: float
    position_error: float  # m, |p - p*| of the bar at sampled_at
    attitude_error: float  # rad, angle between n and n* at sampled_at
    max_cable_angle: float  # rad from vertical, over the phase
    pwm_min: int
    pwm_max: int
    integral: tuple[float, float]


def phase_bounds(mission: Mission, duration: float) -> list[tuple[float, float]]:
    """Phases between consecutive mission events (target changes, disturbances)."""
    events = {t.t for t in mission.targets} | {d.t for d in mission.disturbances} | {0.0}
    cuts = [*sorted(e for e in events if e < duration), duration]
    return [(a, b) for a, b in pairwise(cuts) if b > a]


_T = 0  # a row: (t, p, n, sp_p, sp_n, xi)


class PhaseStats:
    """The per-phase summary of a run's ticks as running statistics, in constant memory.

    Per phase of `phase_bounds`: the tick sampled 1 s before its end (the first at or after
    max(start, end - 1 s), else the run's last tick) and the peaks over its ticks (the
    larger cable angle, a NaN winning as in `max` over arrays; the PWM range). A tick costs
    a few comparisons: the current phase's peaks are kept apart until the phase ends.

    `duration`: where the run ends, known in advance (`sim`). Open-ended (math.inf, `fly`),
    the run ends at `end_at` (its first landing: later ticks are left out) or else at its
    last tick, known only at the end: the last second's ticks are kept for the sample of
    the phase that end cuts, and a tick counts in its phase's peaks once the run goes on
    past it.
    """

    def __init__(self, mission: Mission, duration: float = math.inf) -> None:
        self.duration = duration
        self.bounds = phase_bounds(mission, duration)
        self.end = math.inf  # `end_at`'s
        self._at = [max(a, b - 1.0) for a, b in self.bounds]
        n = len(self.bounds)
        self._sample: list[tuple | None] = [None] * n
        self._cable = [-math.inf] * n
        self._lo = [math.inf] * n
        self._hi = [-math.inf] * n
        self._seen = [False] * n
        self._phase = -1
        self._pending = 0  # the first phase whose sample is not yet taken
        self._next_at = self._at[0] if n else math.inf
        self._start = self._end = -math.inf
        self._now_seen, self._now_cable, self._now_lo, self._now_hi = False, -math.inf, 0, 0
        self._newest_in = False  # the newest tick is in the current phase's peaks,
        self._before: tuple = ()  # which were these before it
        self._recent: deque[tuple] | None = deque() if duration == math.inf else None
        self._enter(-math.inf)
        self.last: tuple | None = None  # the newest row

    @property
    def rows_kept(self) -> int:
        """The ticks' rows held: the phases' samples and (open-ended) the last second's."""
        return sum(r is not None for r in self._sample) + len(self._recent or ())

    def end_at(self, t: float) -> None:
        """The run ends at t (the earliest such call counts): later ticks are left out."""
        self.end = min(self.end, t)

    def add(
        self,
        t: float,
        p: np.ndarray,
        n: np.ndarray,
        sp_p: np.ndarray,
        sp_n: np.ndarray,
        cable: float,
        pwm_lo: int,
        pwm_hi: int,
        xi: np.ndarray,
    ) -> None:
        """One tick (times increasing): the bar's p and n, the set-point p*, n*, the larger
        cable angle from vertical (rad), the PWM range and the integral xi. A sample keeps
        copies of the arrays; `last` (and, open-ended, the last second's rows) refer to them,
        so an open-ended run's arrays must not change after the call."""
        if t > self.end:
            return
        row = (t, p, n, sp_p, sp_n, xi)
        self.last = row
        if t >= self._next_at:
            kept = (t, np.array(p), np.array(n), np.array(sp_p), np.array(sp_n), np.array(xi))
            at = self._at
            while self._pending < len(at) and t >= at[self._pending]:
                self._sample[self._pending] = kept
                self._pending += 1
            self._next_at = at[self._pending] if self._pending < len(at) else math.inf
        if t >= self._end:
            self._enter(t)
        self._newest_in = t >= self._start
        if self._newest_in:  # max() and min() of the running peaks, in comparisons
            self._before = (self._now_seen, self._now_cable, self._now_lo, self._now_hi)
            self._now_seen = True
            if cable > self._now_cable or cable != cable:
                self._now_cable = cable
            if pwm_lo < self._now_lo:
                self._now_lo = pwm_lo
            if pwm_hi > self._now_hi:
                self._now_hi = pwm_hi
        recent = self._recent
        if recent is not None:
            recent.append(row)
            while recent[0][_T] < t - 1.0:
                recent.popleft()

    def _enter(self, t: float) -> None:
        """Close the current phase and make the one holding t (or the next) current."""
        k = self._phase
        if k >= 0:
            self._store(k)
        bounds = self.bounds
        k = max(k, 0)
        while k < len(bounds) and t >= bounds[k][1]:
            k += 1
        self._phase = k
        if k < len(bounds):
            self._start, self._end = bounds[k]
            self._now_seen, self._now_cable = self._seen[k], self._cable[k]
            self._now_lo, self._now_hi = self._lo[k], self._hi[k]  # type: ignore[assignment]
        else:
            self._start = self._end = math.inf

    def _store(self, k: int) -> None:
        if k < len(self.bounds):
            self._seen[k], self._cable[k] = self._now_seen, self._now_cable
            self._lo[k], self._hi[k] = self._now_lo, self._now_hi

    def phases(self) -> list[PhaseSummary]:
        """The summary of every phase that had a tick, up to the run's end."""
        last = self.last
        if last is None:
            return []
        end = min(self.end, self.duration)
        if end == math.inf:
            end = last[_T]  # open-ended, no `end_at`: the last tick
        if self._newest_in and last[_T] >= end:  # the newest tick is past the phases' ends
            self._newest_in = False
            self._now_seen, self._now_cable, self._now_lo, self._now_hi = self._before
        self._store(self._phase)
        out = []
        for k, (a, b) in enumerate(self.bounds):
            if a >= end:
                break
            if not self._seen[k]:
                continue
            if b > end:  # the phase the end cuts (open-ended): sampled 1 s before that end
                b, row = end, self._sampled(max(a, end - 1.0), end)
            else:
                row = self._sample[k] or last
            out.append(self._summary(a, b, row, k))
        return out

    def _sampled(self, at: float, end: float) -> tuple:
        for row in self._recent or ():
            if at <= row[_T] <= end:
                return row
        return self.last  # type: ignore[return-value]

    def _summary(self, a: float, b: float, row: tuple, k: int) -> PhaseSummary:
        t, p, n, sp_p, sp_n, xi = row
        return PhaseSummary(
            start=a,
            end=b,
            sampled_at=float(t),
            position_error=float(np.linalg.norm(np.asarray(p) - sp_p)),
            attitude_error=float(np.arccos(np.clip(np.dot(np.asarray(n), sp_n), -1.0, 1.0))),
            max_cable_angle=float(self._cable[k]),
            pwm_min=int(self._lo[k]),
            pwm_max=int(self._hi[k]),
            integral=(float(xi[0]), float(xi[1])),
        )


#: The table's columns: title, width, cell of a phase. Every header and row has the same width
#: (under 80 columns), one space apart, numbers right-aligned under their titles.
_COLUMNS: tuple[tuple[str, int, Callable[[Any], str]], ...] = (
    ("phase", 13, lambda ph: f"{ph.start:5.1f}-{ph.end:5.1f} s"),
    ("at s", 7, lambda ph: f"{ph.sampled_at:.2f}"),
    ("|p-p*| cm", 9, lambda ph: f"{100 * ph.position_error:.2f}"),
    ("|n,n*| deg", 10, lambda ph: f"{math.degrees(ph.attitude_error):.2f}"),
    ("cable deg", 9, lambda ph: f"{math.degrees(ph.max_cable_angle):.2f}"),
    ("PWM range", 9, lambda ph: f"{ph.pwm_min:4d}-{ph.pwm_max:4d}"),
    ("xi1", 7, lambda ph: f"{ph.integral[0]:.3f}"),
    ("xi2", 7, lambda ph: f"{ph.integral[1]:.3f}"),
)


def format_phases(phases: Sequence[PhaseSummary], note: str = "") -> str:
    """One line per mission phase: errors 1 s before its end (at s), cable peak from vertical,
    PWM range, the integral states xi_i (P&D (43)); `note` on a line of its own above."""
    head = " ".join(
        title.ljust(width) if k == 0 else title.rjust(width)
        for k, (title, width, _) in enumerate(_COLUMNS)
    )
    lines = [f"({note})"] if note else []
    lines.append(head)
    for ph in phases:
        lines.append(" ".join(cell(ph).rjust(width) for _, width, cell in _COLUMNS))
    return "\n".join(lines)
