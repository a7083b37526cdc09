"""`impulse BODY JX JY JZ` on `python -m sitl`'s control stdin: a mission's disturbance in the
real-time world (`RealtimeWorld.kick`), as `groundstation sim --wire` sends it."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.__main__ import FaultControl
from sitl.config import load_world_config
from sitl.wire.mavlink_vehicle import SimArduCopter
from sitl.world.realtime import RealtimeWorld


def test_impulse_changes_the_body_momentum_at_the_next_step() -> None:
    sims = [SimArduCopter(k, ("127.0.0.1", 0), clock=lambda: 0.0) for k in (1, 2)]
    try:
        world = RealtimeWorld(load_world_config(None), sims)
        control = FaultControl(sims, world=world)
        m_bar, m_uav = world.params.load_mass, world.params.robot_masses[0]
        v_uav = world.state.v_robots[0].copy()
        assert control.handle("impulse uav1 0 1 0") == "impulse on uav1: (0, 1, 0) N s"
        assert control.handle("impulse bar 0.4 0 0") == "impulse on bar: (0.4, 0, 0) N s"
        assert world.state.v_robots[0] == pytest.approx(v_uav)  # queued until the next step
        world.kick("uav2", (0.0, 0.0, 0.0))
        s0 = world.state
        world.advance()
        # one 2 ms step: the kick's velocity change dominates what the step itself adds
        dv_uav = world.state.v_robots[0] - s0.v_robots[0]
        dv_bar = world.state.v_load - s0.v_load
        assert dv_uav[1] == pytest.approx(1.0 / m_uav, rel=0.05)
        assert dv_bar[0] == pytest.approx(0.4 / m_bar, rel=0.05)
        # bad commands: one line back, nothing applied, nothing raised
        for line in ("impulse wing 0 1 0", "impulse uav1 0 nan 0", "impulse uav1 a b c"):
            assert not control.handle(line).startswith("impulse on")
        s1 = world.state
        world.advance()
        assert world.state.v_robots[0] - s1.v_robots[0] == pytest.approx(np.zeros(3), abs=0.05)
        assert np.all(np.isfinite(world.state.v_robots))
    finally:
        for s in sims:
            s.close()
