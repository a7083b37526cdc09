"""The bar-yaw damping (beyond P&D, docs/control.md) over the wire: two flights against
`python -m sitl` (elastic cables, from the floor), the paper's law and k_psi = 0.8 1/s, each
kicked on uav1 tangentially (the paper's 100 s impulse, turned to the hover's n* = e2) by the
`MissionKicks` that `groundstation sim --wire` uses. Only the bar's yaw after the kick is
compared (timed from the kick itself, whatever the lift-off takes)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from groundstation.config import Disturbance, load_mission
from groundstation.flight.command import MissionKicks
from groundstation.flight.sequence import fly
from tests.support.wire import WireSim

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

KICK = 4.0  # s of mission time (the hover at the first target)
WINDOW = (8.0, 12.0)  # s after the kick


def _yaw_after_kick(tmp_path: Path, k_psi: float) -> tuple[np.ndarray, np.ndarray, list]:
    """(t since the kick, |yaw error| deg from the estimator) and the kicks sent."""
    with WireSim([f"controller.gains.k_psi={k_psi}"]) as wire:
        config = wire.config()
        mission = load_mission(config.mission_path())
        mission = replace(
            mission,
            duration=KICK + WINDOW[1] + 0.5,
            targets=mission.targets[:1],
            disturbances=(Disturbance(KICK, "uav1", (-1.0, 0.0, 0.0)),),
        )
        kicks = MissionKicks(mission, wire.inject)
        rows: list[tuple[float, float]] = []

        def watch(tick) -> None:
            if tick.state.valid and kicks.sent:
                n, s = tick.state.n, tick.setpoint.n
                err = math.atan2(s[0] * n[1] - s[1] * n[0], s[0] * n[0] + s[1] * n[1])
                rows.append((tick.t - kicks.sent[0][0], abs(math.degrees(err))))

        result = fly(config, mission, tmp_path / f"k{k_psi}.mcap", yes=True,
                     echo=lambda s: None, observers=(kicks, watch))  # fmt: skip
    assert result.exit_code == 0
    a = np.array(rows)
    return a[:, 0], a[:, 1], kicks.sent


def test_bar_yaw_rings_without_the_term_and_settles_with_it(tmp_path: Path) -> None:
    t0, paper, sent = _yaw_after_kick(tmp_path, 0.0)
    t1, damped, _ = _yaw_after_kick(tmp_path, 0.8)
    assert sent and sent[0][1] == "impulse uav1 -1 0 0"
    late0 = paper[(t0 >= WINDOW[0]) & (t0 <= WINDOW[1])]
    late1 = damped[(t1 >= WINDOW[0]) & (t1 <= WINDOW[1])]
    assert len(late0) > 200 and len(late1) > 200
    # both swung after the kick ...
    assert paper[t0 < 2.0].max() > 3.0 and damped[t1 < 2.0].max() > 3.0
    # ... the paper's law still rings 8-12 s later, the term has settled it
    assert late0.max() > 1.5
    assert late1.max() < 1.0
    assert late1.max() < 0.3 * late0.max()
