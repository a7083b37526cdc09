"""The bar-yaw damping (beyond P&D, docs/control.md) over the wire: two flights against
`python -m sitl` (elastic cables, from the floor), the paper's law and k_psi = 0.8 1/s, each
kicked on uav1 tangentially (the paper's 100 s impulse, turned to the hover's n* = e2) with
the simulator's ``impulse`` command that `groundstation sim --wire` sends (`MissionKicks`).
The kick comes once the bar has hung still at its set-point for 2 s, and only the bar's yaw
after it is compared, timed from the kick: whatever the lift-off takes."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.config import Disturbance, load_config, load_mission
from groundstation.flight.command import MissionKicks
from groundstation.flight.sequence import fly
from tests.support.wire import WireSim


class KickWhenSettled:
    """Sends `line` once the estimated bar has been within 10 cm of its mission set-point for
    2 s (its yaw may still swing from the lift-off's turn); then records (t since the kick,
    |yaw error| deg)."""

    def __init__(self, send, line: str) -> None:
        self.send, self.line = send, line
        self.kicked_at: float | None = None
        self.still_since: float | None = None
        self.rows: list[tuple[float, float]] = []

    def __call__(self, tick) -> None:
        if not tick.state.valid:
            return
        n, s = tick.state.n, tick.setpoint.n
        yaw = abs(math.degrees(math.atan2(s[0] * n[1] - s[1] * n[0], s[0] * n[0] + s[1] * n[1])))
        if self.kicked_at is None:
            near = float(np.linalg.norm(tick.state.p - tick.setpoint.p)) < 0.10
            hover = abs(tick.setpoint.p[2] - 0.4) < 1e-9  # the mission's first target
            self.still_since = (self.still_since or tick.t) if near and hover else None
            if self.still_since is not None and tick.t - self.still_since >= 2.0:
                self.send(self.line)
                self.kicked_at = tick.t
            return
        self.rows.append((tick.t - self.kicked_at, yaw))


def _yaw_after_kick(tmp_path: Path, k_psi: float, attempts: int = 2) -> np.ndarray:
    """One flight; flown again (once) if its lift-off never brought the bar to its set-point.
    The lift-off over the wire is marginal on a loaded machine with either law (the paper's
    law, k_psi = 0, is the base's bit for bit), and this test is about what follows it."""
    for attempt in range(attempts):
        with WireSim([f"controller.gains.k_psi={k_psi}"]) as wire:
            config = wire.config()
            mission = load_mission(config.mission_path())
            mission = replace(mission, duration=28.0, targets=mission.targets[:1], disturbances=())
            kick = KickWhenSettled(wire.inject, "impulse uav1 -1 0 0")
            result = fly(config, mission, tmp_path / f"k{k_psi}-{attempt}.mcap", yes=True,
                         echo=lambda s: None, observers=(kick,))  # fmt: skip
        if kick.kicked_at is not None:
            assert result.exit_code == 0
            return np.array(kick.rows)
    raise AssertionError(f"k_psi = {k_psi}: the bar never hung at its set-point after lift-off")


def _decay_rate(rows: np.ndarray) -> float:
    """1/s: the log-linear fit to the swing's envelope (1 s maxima of |yaw error|) 1-13 s
    after the kick."""
    bins = np.arange(1.0, 13.0)
    env = [rows[(rows[:, 0] >= a) & (rows[:, 0] < a + 1.0), 1].max() for a in bins]
    return float(-np.polyfit(bins + 0.5, np.log(env), 1)[0])


@pytest.mark.slow
@pytest.mark.xdist_group("wire")
def test_bar_yaw_rings_without_the_term_and_settles_with_it(tmp_path: Path) -> None:
    paper = _yaw_after_kick(tmp_path, 0.0)
    damped = _yaw_after_kick(tmp_path, 0.8)
    for a in (paper, damped):
        assert a[-1, 0] > 13.0, "the flight ended too soon after the kick"
        assert a[a[:, 0] < 2.0, 1].max() > 3.0  # the kick swung the bar
    # the paper's law: about its certified 0.042/s (plus the wire world's own losses); the
    # term: several times faster (0.39/s linearised; less under the wire world's slow
    # height limit cycle on a loaded machine)
    rate0, rate1 = _decay_rate(paper), _decay_rate(damped)
    assert rate1 > 0.12
    assert rate1 > 2.0 * rate0


def test_mission_kicks_follow_the_mission_clock() -> None:
    """`MissionKicks` (unit, with stand-in ticks): the mission starts `liftoff_mission`'s
    offset after the first valid tick (15.5 s for a bar resting 0.4 m below its first
    target), and each disturbance is sent once, at its mission time."""
    config = load_config()
    mission = load_mission(config.mission_path())
    assert [d.t for d in mission.disturbances] == [90.0, 100.0]
    mission = replace(mission, disturbances=(*mission.disturbances, Disturbance(5.0, "bar")))
    sent: list[str] = []
    kicks = MissionKicks(mission, sent.append, config)

    def tick(t: float, valid: bool = True) -> SimpleNamespace:
        state = SimpleNamespace(valid=valid, p=np.zeros(3), n=np.array([1.0, 0.0, 0.0]))
        return SimpleNamespace(t=t, state=state)

    kicks(tick(10.0, valid=False))
    assert kicks.start is None
    for t in np.arange(11.0, 140.0, 0.01):
        kicks(tick(float(t)))
    assert kicks.start == pytest.approx(11.0 + 15.5)
    assert (
        [line for _, line in kicks.sent]
        == sent
        == [
            "impulse bar 0.0 0.0 0.0",
            "impulse bar 0.0 0.4 0.0",
            "impulse uav1 0.0 1.0 0.0",
        ]
    )
    times = [t - kicks.start for t, _ in kicks.sent]
    assert times == pytest.approx([5.0, 90.0, 100.0], abs=0.011)
