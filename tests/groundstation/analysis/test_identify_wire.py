"""`groundstation identify` on a dry run over the wire: `python -m sitl` (the
elastic plant on the floor, MAVLink vehicles, the QTM emulator) flown by `fly` through
lift-off, a hover and a transition. The checks use only the log's data and the truth the
simulator was given (sim.bar_mass, MOT_THST_HOVER = vehicles[k].hover_throttle), no
timing assumptions."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.analysis.identify import identify
from groundstation.config import Mission, MissionTarget
from groundstation.flight.sequence import fly
from tests.support.wire import WireSim

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

MISSION = Mission(
    duration=34.0,
    targets=(
        MissionTarget(t=0.0, position=(0.0, 0.0, 0.4), direction=(0.0, 1.0, 0.0)),
        MissionTarget(t=12.0, position=(0.4, 0.0, 0.5)),
        MissionTarget(t=20.0, position=(0.0, 0.0, 0.4)),
    ),
)


def test_identify_a_wire_dry_run(tmp_path: Path) -> None:
    log = tmp_path / "wire.mcap"
    with WireSim(["sim.battery.thrust_loss_per_minute=0.0"]) as wire:
        config = wire.config()
        result = fly(config, MISSION, log, yes=True, echo=lambda s: None, max_duration=50.0)
    assert result.log_path == log
    ident = identify([log])
    bar = ident.get("bar mass (force balance)")
    assert bar.value is not None and bar.interval is not None, bar.note
    # the stated 95 % intervals cover the truth whatever the log's quality ...
    assert abs(bar.value - config.sim.bar_mass) <= max(bar.interval, 0.01)
    # ... and a clean log (judged by its own residual: a loaded machine makes the real-time
    # world's poses and clocks disagree) pins the bar to 0.05 kg and the hover to 2 %
    clean = bar.residual is not None and bar.residual < 0.1
    if clean:
        assert abs(bar.value - config.sim.bar_mass) < 0.05
    for k in (1, 2):
        h = ident.get(f"uav{k} hover throttle")
        truth = config.vehicles[k - 1].hover_throttle  # the simulated firmware's
        assert h.value is not None and h.interval is not None
        assert abs(h.value - truth) <= max(h.interval, 0.002)
        if clean:
            assert abs(h.value - truth) < 0.02 * truth
    t5 = ident.get("bar mass (Theorem 5)")
    if t5.value is None:  # the integral builds from 0 in fly: it may not settle in time
        assert "needs" in t5.note
    else:
        assert abs(t5.value - config.sim.bar_mass) <= max(t5.interval or 0.0, 0.03)
    lat = ident.get("mocap latency")
    assert lat.value is not None and 0.0 <= lat.value < 0.05  # loopback, real clocks
    assert ident.get("battery voltage slope").value is not None  # /link carries it
