"""The pair's reaction over the wire (`python -m sitl`, the real fly path): one vehicle leaves
the plan on its own (its uplink cut while its telemetry still arrives, a safety pilot's mode
switch, its battery sagging) and both end landed, the bar's tilt within the bound
docs/operator.md states; every number is read back from the flight's log."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from groundstation.logs.read import read_messages
from tests.support.wire import At, WireSim, fly_wire, log_events, stamp_seconds

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

REACTION = 0.25 + 0.3  # s: a 4 Hz HEARTBEAT's period, and the tick and the load's slack
TILT_BOUND = 6.0  # deg: docs/operator.md, "The pair reaction"


def _bar_pitch(log: Path, since: float) -> list[tuple[float, float, float]]:
    """(t, |bar pitch| deg, bar height m) of every valid estimate in /control/state from
    `since` (the bar's axis n against the horizontal)."""
    out = []
    for _, _, _, m in read_messages(log, ["/control/state"]):
        t, bar = m["t"], m["bar"]
        nz, z = bar["n"]["z"], bar["position"]["z"]
        if t >= since and m["valid"] and nz is not None and z is not None:
            out.append((t, abs(math.degrees(math.asin(max(-1.0, min(1.0, nz))))), z))
    return out


def _last_link(log: Path, name: str) -> dict:
    return [m for _, _, _, m in read_messages(log, [f"/link/{name}"])][-1]


def _modes(log: Path, name: str, since: float) -> set[str]:
    return {
        m["mode"]
        for _, _, _, m in read_messages(log, [f"/link/{name}"])
        if stamp_seconds(m) >= since
    }


def _assert_both_landed(log: Path, result, since: float) -> None:
    for name in ("uav1", "uav2"):
        assert _last_link(log, name)["armed"] is False, f"{name} did not end disarmed"
        assert "LAND" in _modes(log, name, since)
    assert result.exit_code == 0


def test_an_uplink_cut_lands_both_with_the_bar_level(tmp_path: Path) -> None:
    """uav1 hears nothing from 18 s on, its telemetry still arrives: it holds its last
    sticks RC_FS_TIMEOUT (1 s), then its radio failsafe lands it after a 4 s pause. The
    ground station sees LAND in its next HEARTBEAT, holds the bar level at uav1's height
    through the pause and lands uav2 with it: both disarmed, the bar's pitch within the
    documented bound from the cut to the end."""
    with WireSim() as wire:
        cut = At(18.0, lambda tick: wire.inject("link uav1 uplink down"))
        _, result, log = fly_wire(wire, tmp_path, observers=(cut,), duration=60.0)
    assert cut.fired_at is not None
    events = log_events(log)
    follows = [e for e in events if e["name"] == "follow"]
    assert len(follows) == 1
    follow = follows[0]
    assert follow["message"] == (
        "uav1 mode LAND, not commanded: uav2 follows uav1's height, the bar level"
    )
    delay = stamp_seconds(follow) - cut.fired_at
    assert 1.0 - 0.05 < delay < 1.0 + REACTION  # RC_FS_TIMEOUT, then its next HEARTBEAT
    # the log says which vehicle did what: uav1's own failsafe reason, in /events
    news = [e["message"] for e in events if e["name"] == "uav1"]
    assert "Radio Failsafe" in news and "mode STABILIZE -> LAND" in news
    lands = [e for e in events if e["name"] == "land" and stamp_seconds(e) > stamp_seconds(follow)]
    assert lands
    descent = re.fullmatch(
        r"uav1 descends at (\d\.\d\d) m/s: uav2 lands with it", lands[0]["message"]
    )
    assert lands[0]["message"] == "bar on the floor: uav2 lands" or (
        descent and float(descent.group(1)) >= 0.125 - 0.005  # LAND_SPEED / 4, rounded
    ), lands[0]["message"]
    # uav1's pause: 4 s of held altitude after its failsafe, uav2 waits with it
    assert stamp_seconds(lands[0]) - cut.fired_at > 1.0 + 4.0 - 0.1
    _assert_both_landed(log, result, cut.fired_at)
    tilt = _bar_pitch(log, cut.fired_at)
    assert tilt and max(p for _, p, _ in tilt) < TILT_BOUND, max(tilt, key=lambda r: r[1])


def test_a_safety_pilots_mode_switch_lands_both_with_the_bar_level(tmp_path: Path) -> None:
    """A safety pilot flips uav1 to LAND (no pause: it descends at once): the ground station
    sees it in the next HEARTBEAT (4 Hz) and uav2 lands with it."""
    with WireSim() as wire:
        switch = At(18.0, lambda tick: wire.inject("mode uav1 LAND"))
        _, result, log = fly_wire(wire, tmp_path, observers=(switch,), duration=60.0)
    assert switch.fired_at is not None
    events = log_events(log)
    follow = next(e for e in events if e["name"] == "follow")
    assert follow["message"].startswith("uav1 mode LAND, not commanded: uav2 follows")
    assert 0.0 < stamp_seconds(follow) - switch.fired_at < REACTION
    land = next(e for e in events if e["name"] == "land")
    assert stamp_seconds(land) - stamp_seconds(follow) < 0.6  # uav1 descends at once
    _assert_both_landed(log, result, switch.fired_at)
    tilt = _bar_pitch(log, switch.fired_at)
    assert tilt and max(p for _, p, _ in tilt) < TILT_BOUND, max(tilt, key=lambda r: r[1])


def test_battery_dips_fly_on_and_a_sustained_low_lands_both_within_batt_low_timer(
    tmp_path: Path,
) -> None:
    """uav1's pack (BATT_LOW_VOLT 10.5 V, BATT_LOW_TIMER 2 s, BATT_FS_LOW_ACT 1: it lands
    itself) sags to 9.6 V for 0.9 s four times, 2 s apart: the flight goes on (the old
    supervisor landed on one reading below 10.5 V). Then 10.2 V to the end: within
    BATT_LOW_TIMER plus one SYS_STATUS period the pair reacts (uav1's firmware lands it
    after its pause, the ground station follows), and both land."""
    sets = [
        "sim.vehicles.0.params.BATT_LOW_TIMER=2",
        "sim.vehicles.0.params.BATT_FS_LOW_ACT=1",
    ]
    with WireSim(sets) as wire:
        dips = [
            At(16.0 + 2.0 * k, lambda tick: wire.inject("battery uav1 9.6 0.9")) for k in range(4)
        ]
        sag = At(26.0, lambda tick: wire.inject("battery uav1 10.2 60"))
        _, result, log = fly_wire(wire, tmp_path, observers=(*dips, sag), duration=60.0)
    assert sag.fired_at is not None and all(d.fired_at is not None for d in dips)
    events = log_events(log)
    reaction = next(e for e in events if e["name"] in ("follow", "land"))
    assert stamp_seconds(reaction) > sag.fired_at, "a dip ended the flight"
    assert reaction["name"] == "follow" and reaction["message"].startswith("uav1 ")
    delay = stamp_seconds(reaction) - sag.fired_at
    assert 2.0 < delay < 2.0 + 1.0 + 0.3  # BATT_LOW_TIMER, a 1 Hz SYS_STATUS, the load
    news = [e["message"] for e in events if e["name"] == "uav1"]
    assert "Battery 1 is low 10.20V used 0 mAh" in news and "Battery Failsafe" in news
    volts = [m["battery_voltage"] for _, _, _, m in read_messages(log, ["/link/uav1"])]
    assert min(v for v in volts if v is not None) < 10.0  # the dips reached SYS_STATUS
    _assert_both_landed(log, result, sag.fired_at)
    tilt = _bar_pitch(log, sag.fired_at)
    assert tilt and max(p for _, p, _ in tilt) < TILT_BOUND, max(tilt, key=lambda r: r[1])
