"""`FlightSummary` (the fly summary, running statistics in constant memory) against the
summary of every tick at once: every valid tick kept in lists, cut at the first landing event
(or the last tick), `summarise` over them. Real ticks of a short fast simulation, with
landing events, lost-mocap gaps and ends placed where the bookkeeping could go wrong."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from groundstation.config import Disturbance, Mission, MissionTarget, load_config
from groundstation.flight.assemble import FlightSummary
from groundstation.flight.failsafe import Event
from groundstation.sim.rigid import assemble_simulation
from groundstation.summary import format_phases
from mocap.geometry import cable_angle
from tests.support.summary import summarise

# phases cut at 0, 3, 5 (targets), 6 (a disturbance) and 7.5 (a target) s
MISSION = Mission(
    duration=9.0,
    targets=(
        MissionTarget(0.0, (0.0, 0.0, 0.4), (0.0, 1.0, 0.0)),
        MissionTarget(3.0, None, (1.0, 0.0, 0.0)),
        MissionTarget(5.0, (0.0, 0.3, 0.5), None),
        MissionTarget(7.5, (0.0, 0.0, 0.45), None),
    ),
    disturbances=(Disturbance(6.0, "bar", (0.0, 0.1, 0.0)),),
)


@pytest.fixture(scope="module")
def ticks():
    """The ticks of a 9 s fast simulation of MISSION (the loop's own Tick objects)."""
    config = load_config(None, [])
    a = assemble_simulation(config, MISSION, None, None, None, False)
    out = []
    loop = dataclasses.replace(a.loop, observers=(*a.loop.observers, out.append))
    try:
        loop.run()
    finally:
        a.source.close()
    assert len(out) > 800 and out[0].state.valid
    return out


def reference_summary(ticks, events, mission):
    """The summary of every valid tick's row up to the flight's end (None: not printed)."""
    rows = {k: [] for k in ("t", "p", "n", "sp_p", "sp_n", "cable_angle", "pwm_min", "pwm_max")}
    rows["xi"] = []
    for tick in ticks:
        x = tick.state
        if not x.valid:
            continue
        rows["t"].append(tick.t)
        rows["p"].append(x.p)
        rows["n"].append(x.n)
        rows["sp_p"].append(tick.setpoint.p)
        rows["sp_n"].append(tick.setpoint.n)
        rows["cable_angle"].append(max(cable_angle(c[2]) for c in x.cable_dirs.tolist()))
        vals = [c for cmd in tick.commands for c in cmd.channels[:4] if 800 <= c <= 2200]
        rows["pwm_min"].append(min(vals) if vals else 0)
        rows["pwm_max"].append(max(vals) if vals else 0)
        rows["xi"].append(tick.output.integral)
    h = {k: np.array(v) for k, v in rows.items()}
    landing = [e.t for e in events if e.state in ("descend", "land", "killed")]
    end = min(landing) if landing else float(h["t"][-1]) if len(h["t"]) else 0.0
    keep = h["t"] <= end if len(h["t"]) else []
    h = {k: v[keep] for k, v in h.items()}
    return summarise(h, mission, end) if len(h["t"]) else None


def _lost(tick):
    return dataclasses.replace(tick, state=dataclasses.replace(tick.state, valid=False))


def _fly(ticks, timeline):
    """Feed `ticks` to a FlightSummary while the supervisor's events appear at their times
    (each before the first tick at or after it, as the loop's supervisor decides first)."""
    events: list[Event] = []
    history = FlightSummary(MISSION, events)
    pending = sorted(timeline, key=lambda e: e.t)
    for tick in ticks:
        while pending and pending[0].t <= tick.t:
            events.append(pending.pop(0))
        history(tick)
    events.extend(pending)  # events after the last tick (the landing's end)
    return history, events


def _tick_time(ticks, t):
    return min((k.t for k in ticks), key=lambda s: abs(s - t))


def _scenarios(ticks):
    land = lambda t, state="land": Event(t, "error", state, "test")  # noqa: E731
    info = Event(0.5, "info", "fly", "armed")
    at = lambda t: _tick_time(ticks, t)  # noqa: E731

    def gap(a, b):
        return [_lost(k) if a <= k.t <= b else k for k in ticks]

    def extreme(**pwm_at):  # the tick at each time commands that PWM on every stick
        pwm = {at(float(t[1:].replace("_", "."))): v for t, v in pwm_at.items()}

        def cmd(c, v):
            return dataclasses.replace(c, channels=(v,) * 4 + c.channels[4:])

        return [
            dataclasses.replace(k, commands=tuple(cmd(c, pwm[k.t]) for c in k.commands))
            if k.t in pwm
            else k
            for k in ticks
        ]

    return {
        "no landing": (ticks, [info]),
        "landing mid-phase at a tick": (ticks, [info, land(at(4.2), "descend"), land(at(4.9))]),
        "landing at a phase cut": (ticks, [land(5.0)]),
        "landing between ticks": (ticks, [land(at(6.3) + 0.004)]),
        "landing 0.3 s into a phase": (ticks, [land(at(5.3))]),
        "killed late, earlier descend wins": (
            ticks,
            [land(at(7.0), "descend"), land(8.5, "killed")],
        ),
        "mocap lost 1.5 s, then land": (gap(5.2, 6.7), [land(at(6.9))]),
        "mocap lost before the last tick": (gap(7.6, ticks[-2].t), [info]),
        "mocap lost, landing while lost": (gap(6.1, 9.5), [land(at(6.8))]),
        # the newest tick is a peak: the end's phase peaks at the one before it (> 1 s earlier)
        "the last tick has the highest PWM": (extreme(t7_6=2100, t9_5=2150), [info]),
        "the landing tick has the lowest PWM": (extreme(t3_2=900, t4_4=850), [land(at(4.4))]),
        "landing before any valid tick": (gap(0.0, 1.0), [land(0.5)]),
        "every tick lost": (gap(-1.0, 99.0), []),
    }


def test_flight_summary_prints_the_summary_of_every_tick(ticks) -> None:
    printed = 0
    for name, (feed, timeline) in _scenarios(ticks).items():
        history, events = _fly(feed, timeline)
        got, want = history.phases(), reference_summary(feed, events, MISSION)
        assert got == want, name
        if want is not None:
            assert format_phases(got) == format_phases(want), name
            printed += 1
    assert printed == 11


def test_flight_summary_keeps_a_bounded_number_of_rows(ticks) -> None:
    """Rows kept: one sample per phase and the last second's, however long the flight."""
    history, _ = _fly(ticks, [])
    long = FlightSummary(MISSION, [])
    for _ in range(5):  # five times the ticks, later and later (a five times longer flight)
        for k in ticks:
            long(k)
        ticks = [dataclasses.replace(k, t=k.t + 9.0) for k in ticks]
    assert long.stats.rows_kept <= 102 + 5  # 100 Hz for 1 s (and its ends), 5 phases
    assert math.isfinite(long.phases()[0].position_error)
    assert history.phases()[0] == long.phases()[0]
