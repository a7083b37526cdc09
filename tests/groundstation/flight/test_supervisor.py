"""The supervisor's state machine and the flight's set-points, tick by tick (unit tests; the
same behaviour over the wire is in test_flight_wire.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation.config import load_config, load_mission
from groundstation.console.keys import OperatorCommand
from groundstation.flight.failsafe import FLYING, FailsafeMachine, LinkStatus, VehicleLimits
from groundstation.flight.links import LinkHealth
from groundstation.flight.setpoints import FlightSetpoints, liftoff_mission
from groundstation.flight.supervisor import FlightSupervisor
from groundstation.signals import Setpoint, SystemState
from mocap.frames import BodyPose, PoseFrame
from sitl.model.battery_monitor import BatteryLimits
from sitl.paths import configs_dir

LIMITS = load_config().supervisor
NAMES = ("bar", "uav1", "uav2")


def _frame(t: float, lost: tuple[str, ...] = ()) -> PoseFrame:
    bodies = tuple(
        BodyPose(
            n,
            np.full(3, np.nan) if n in lost else np.zeros(3),
            np.array([0, 0, 0, 1.0]),
            n not in lost,
        )
        for n in NAMES
    )
    return PoseFrame(int(t * 100), t, t, bodies)


def _state(t: float, p=(0.0, 0.0, 0.4), cable_z=1.0, n=(0.0, 1.0, 0.0)) -> SystemState:
    c = np.array([math.sqrt(max(0.0, 1 - cable_z**2)), 0.0, cable_z])
    return SystemState(
        t=t,
        capture_time=t,
        p=np.array(p, dtype=float),
        v=np.zeros(3),
        n=np.array(n, float),
        omega=np.zeros(3),
        p_uav=np.array([[0, 1, 1.8], [0, -1, 1.8]], float),
        v_uav=np.zeros((2, 3)),
        yaw_uav=np.zeros(2),
        cable_dirs=np.array([c, c]),
    )


SP = Setpoint(0.0, np.array([0.0, 0.0, 0.4]), np.array([0.0, 1.0, 0.0]))
UP = {"uav1": LinkStatus(0.2, 12.4), "uav2": LinkStatus(0.2, 12.4)}


def _run(sup: FailsafeMachine, t0: float, t1: float, lost=(), links=UP, **state):
    out = []
    for k in range(round((t1 - t0) * 100)):
        t = t0 + k / 100
        out.append((t, sup.step(t, _frame(t, lost), _state(t, **state), SP, links)))
    return out


def test_stale_body_holds_after_t1_and_lands_after_t2() -> None:
    sup = FailsafeMachine(LIMITS)
    _run(sup, 0.0, 1.0)
    assert sup.state == "fly"
    trace = _run(sup, 1.0, 3.0, lost=("uav1",))
    hold = next(t for t, v in trace if v.state == "hold")
    land = next(t for t, v in trace if v.state == "land")
    last_seen = 0.99
    assert hold - last_seen == pytest.approx(LIMITS.stale_hold, abs=0.011)
    assert land - last_seen == pytest.approx(LIMITS.stale_land, abs=0.011)
    v_hold = next(v for t, v in trace if v.state == "hold")
    assert v_hold.integrate is False and v_hold.setpoint is not None
    assert next(v for t, v in trace if v.state == "land").land is True


def test_the_stale_timers_run_from_the_flights_start() -> None:
    """A flight's first frames hold no body until the plausibility gate has confirmed them
    (`confirm_frames`, 20 ms at 100 Hz): no hold for that, since every body was seen at the
    start; a mocap that never shows a body holds at T1 and lands at T2 from the start."""
    gate_confirms = 0.02
    sup = FailsafeMachine(LIMITS, start=10.0)
    trace = _run(sup, 10.0, 10.0 + gate_confirms, lost=NAMES) + _run(sup, 10.02, 11.0)
    assert all(v is FLYING for _, v in trace) and sup.state == "fly"
    sup = FailsafeMachine(LIMITS, start=10.0)
    trace = _run(sup, 10.0, 12.0, lost=NAMES)
    hold = next(t for t, v in trace if v.state == "hold")
    land = next(t for t, v in trace if v.state == "land")
    assert hold - 10.0 == pytest.approx(LIMITS.stale_hold, abs=0.011)
    assert land - 10.0 == pytest.approx(LIMITS.stale_land, abs=0.011)
    assert (
        "mocap lost > 1 s: bar, uav1, uav2" in next(v for _, v in trace if v.land).events[0].reason
    )


def test_short_loss_holds_then_flies_on() -> None:
    sup = FailsafeMachine(LIMITS)
    _run(sup, 0.0, 1.0)
    trace = _run(sup, 1.0, 1.2, lost=("bar",)) + _run(sup, 1.2, 2.0)
    states = [v.state for _, v in trace]
    assert "hold" in states and "land" not in states
    assert states[-1] == "fly"


@pytest.mark.parametrize(
    ("links", "state", "reason"),
    [
        (UP, {"p": (0.0, 3.5, 0.4)}, "geofence: bar"),
        (UP, {"cable_z": math.cos(1.2)}, "cable 1 angle 69 deg"),
        (UP, {"n": (0.0, math.cos(0.7), math.sin(0.7))}, "bar pitch 40 deg"),
    ],
)
def test_limits_land_both(links, state, reason) -> None:
    sup = FailsafeMachine(LIMITS)
    trace = _run(sup, 0.0, 0.05, links=links, **state)
    assert trace[0][1].state == "land" and trace[0][1].land
    assert reason in trace[0][1].events[0].reason


def test_cable_and_pitch_limits_ignored_while_the_bar_rests_on_the_floor() -> None:
    sup = FailsafeMachine(LIMITS)
    _run(sup, 0.0, 0.5, p=(0.0, 0.0, 0.03), cable_z=math.cos(1.4))
    assert sup.state == "fly"


def test_kill_disarms_at_once_and_land_descends() -> None:
    sup = FailsafeMachine(LIMITS)
    _run(sup, 0.0, 0.1)
    sup.command(0.1, "kill", SP)
    v = sup.step(0.11, _frame(0.11), _state(0.11), SP, UP)
    assert v.disarm and v.state == "killed"
    sup = FailsafeMachine(LIMITS, descent_rate=0.2)
    _run(sup, 0.0, 0.1)
    sup.command(0.1, "land", SP)
    v = sup.step(1.1, _frame(1.1), _state(1.1), SP, UP)
    assert v.state == "descend" and v.setpoint.p[2] == pytest.approx(0.4 - 0.2 * 1.0)
    assert not sup.descent_done(1.1) and sup.descent_done(3.2)


def test_the_descent_levels_the_bar_first_with_level_time() -> None:
    """`level_time` (the admittance law's landing): the descent holds the position with the
    axis levelled (a held set-point, no rate) for level_time, then lowers it level."""
    tilted = Setpoint(0.0, np.array([0.0, 0.0, 0.4]), np.array([0.6, 0.0, -0.8]))
    sup = FailsafeMachine(LIMITS, descent_rate=0.2, level_time=5.0)
    _run(sup, 0.0, 0.1)
    sup.command(0.1, "land", tilted)
    v = sup.step(2.0, _frame(2.0), _state(2.0), tilted, UP)
    assert v.state == "descend" and v.setpoint.v is None
    np.testing.assert_allclose(v.setpoint.p, tilted.p)
    np.testing.assert_allclose(v.setpoint.n, [1.0, 0.0, 0.0], atol=1e-15)
    v = sup.step(6.1, _frame(6.1), _state(6.1), tilted, UP)
    assert v.setpoint.p[2] == pytest.approx(0.4 - 0.2 * 1.0)
    np.testing.assert_allclose(v.setpoint.n, [1.0, 0.0, 0.0], atol=1e-15)
    assert not sup.descent_done(6.1) and sup.descent_done(7.2)


def test_the_admittance_flight_holds_its_targets() -> None:
    """The admittance law's flight: the first target held from the start (the law's own
    (19) lifts off), the mission after transport_time + 10 s, the set-point jumping."""
    from groundstation.flight.setpoints import flight_mission

    config = load_config(configs_dir() / "tognon_table1.yaml")
    mission = load_mission(config.mission_path())
    flown, offset = flight_mission(config, mission, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert offset == pytest.approx(config.controller.admittance.transport_time + 10.0)
    assert flown.duration == pytest.approx(mission.duration + offset)
    sp = FlightSetpoints(flown, config)
    first = mission.targets[0]
    for t in (0.0, 3.0, offset + 1.0):
        np.testing.assert_allclose(sp(t).p, first.position)
        assert sp(t).v is None
    sp.step(offset + 2.0, (0.1, 0.0, 0.0))  # the operator's step: a jump, (19) blends it
    np.testing.assert_allclose(sp(offset + 2.0).p, np.add(first.position, (0.1, 0.0, 0.0)))


def test_flight_setpoints_step_and_resume_return_to_the_mission() -> None:
    config = load_config()
    mission, offset = liftoff_mission(
        load_mission(config.mission_path()), np.array([0.0, 0.0, 0.03]), np.array([0, 1.0, 0])
    )
    sp = FlightSetpoints(mission, config)
    t = offset + 5.0
    assert sp(t).p == pytest.approx([0.0, 0.0, 0.4])
    sp.step(t, (0.1, 0.0, 0.0))
    sp.step(t, (0.1, 0.0, 0.05))
    later = t + 20.0
    assert sp(later).p == pytest.approx([0.2, 0.0, 0.45])
    sp.resume(later)
    assert sp(later).p == pytest.approx([0.2, 0.0, 0.45])  # a blend, not a jump
    back = later + 20.0
    assert sp.manual is not None
    assert sp(back).p == pytest.approx([0.0, 0.0, 0.4])
    assert sp.manual is None  # following the mission again: its 60 s turn comes on time
    assert sp(offset + 75.0).n == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)


class _FakeLink:
    """A vehicle link that is up, armed and in STABILIZE (a unit test's double)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.modes: list[str] = []

    def poll(self) -> None:
        pass

    def health(self) -> LinkHealth:
        return LinkHealth(0.2, 0.01, 100, 0, 0.0, True, "STABILIZE", 12.4, (0.0, 0.0, 0.0))

    def request_mode(self, mode: str) -> None:
        self.modes.append(mode)

    def request_disarm(self, force: bool = False) -> None:
        pass

    def status_texts(self) -> tuple[int, tuple[str, ...]]:
        return 0, ()


def test_flight_supervisor_refuses_an_operator_step_in_hold() -> None:
    """The flight's operator path applies the console's rules: hold freezes the set-point,
    and a step typed in hold is refused (docs/operator.md), not queued for after resume."""
    config = load_config()
    mission, offset = liftoff_mission(
        load_mission(config.mission_path()), np.array([0.0, 0.0, 0.03]), np.array([0, 1.0, 0])
    )
    setpoints = FlightSetpoints(mission, config)
    pending: list[OperatorCommand] = []
    sup = FlightSupervisor(
        FailsafeMachine(config.supervisor),
        [_FakeLink("uav1"), _FakeLink("uav2")],  # type: ignore[list-item]
        setpoints,
        config,
        commands=lambda: [pending.pop(0)] if pending else [],
    )
    t = offset + 5.0

    def tick(t: float, command: OperatorCommand | None = None) -> None:
        if command is not None:
            pending.append(command)
        sup.decide(t, _frame(t), _state(t), setpoints(t))

    tick(t)
    tick(t + 0.01, OperatorCommand("hold"))
    tick(t + 0.02)
    assert sup.sup.state == "hold"
    tick(t + 0.03, OperatorCommand("step", (0.1, 0.0, 0.0)))
    assert sup.events[-1].reason == "operator: x+0.10 refused (hold)"
    assert setpoints.manual is None  # nothing moved
    tick(t + 0.04, OperatorCommand("resume"))
    tick(t + 0.05)
    assert sup.sup.state == "fly"
    assert setpoints(t + 20.0).p == pytest.approx([0.0, 0.0, 0.4])  # the mission's, not +x
    tick(t + 0.06, OperatorCommand("step", (0.1, 0.0, 0.0)))  # in fly it moves
    assert setpoints(t + 20.0).p == pytest.approx([0.1, 0.0, 0.4])


def test_the_descent_ends_through_the_failsafe_machines_touchdown() -> None:
    config = load_config()
    mission, offset = liftoff_mission(
        load_mission(config.mission_path()), np.array([0.0, 0.0, 0.03]), np.array([0, 1.0, 0])
    )
    setpoints = FlightSetpoints(mission, config)
    links = [_FakeLink("uav1"), _FakeLink("uav2")]
    pending = [OperatorCommand("land")]
    sup = FlightSupervisor(
        FailsafeMachine(config.supervisor, descent_rate=0.5),
        links,  # type: ignore[arg-type]
        setpoints,
        config,
        commands=lambda: [pending.pop(0)] if pending else [],
    )
    t = offset + 5.0
    sup.decide(t, _frame(t), _state(t), setpoints(t))
    assert sup.sup.state == "descend"
    d = sup.decide(t + 2.0, _frame(t + 2.0), _state(t + 2.0, p=(0.0, 0.0, 0.03)), setpoints(t))
    assert sup.sup.state == "land" and not d.integrate
    assert sup.events[-1].reason == "bar on the floor: vehicles land"
    assert [link.modes for link in links] == [["LAND"], ["LAND"]]


def test_operator_hold_and_resume_are_each_reported_once() -> None:
    """The operator's hold is one event (the key's), not a second one when the state machine
    makes the transition on its next step; likewise resume. (It showed twice in the panel
    and twice in the printed events.)"""
    sup = FailsafeMachine(LIMITS)
    _run(sup, 0.0, 0.2)
    held = sup.hold(0.2)
    assert held is not None and held.reason == "operator: hold"
    assert sup.hold(0.21) is None  # a second h: nothing new
    steps = _run(sup, 0.21, 0.5)
    assert sup.state == "hold"
    assert [e for _, v in steps for e in v.events] == []
    resumed = sup.resume(0.5)
    assert resumed is not None and resumed.state == "fly"
    steps = _run(sup, 0.51, 0.8)
    assert sup.state == "fly" and [e for _, v in steps for e in v.events] == []
    assert sup.resume(0.8) is None  # not held: nothing to resume
    # a hold the mocap causes is still reported by the step, with its reason
    steps = _run(sup, 0.8, 1.2, lost=("uav1",))
    events = [e for _, v in steps for e in v.events]
    assert [(e.state, e.reason) for e in events] == [("hold", "mocap stale: uav1")]


class _Link:
    """Stands in for a MavlinkVehicleLink in the FlightSupervisor unit test: records the
    commands, reports a settable armed flag and mode."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.armed, self.mode = True, "STABILIZE"
        self.sent: list[tuple] = []
        self.age = 0.1  # s since the last message read
        self.queued = False  # a message waits in the socket

    def poll(self) -> None:
        if self.queued:
            self.age, self.queued = 0.0, False

    def health(self):
        return LinkHealth(0.1, self.age, 10, 0, 0.0, self.armed, self.mode, 12.4, None)

    def request_mode(self, mode: str) -> None:
        self.sent.append(("mode", mode))

    def request_disarm(self, force: bool = False) -> None:
        self.sent.append(("disarm", force))

    def status_texts(self) -> tuple[int, tuple[str, ...]]:
        return 0, ()


def _flight_supervisor(spool_until: float = -math.inf, commands=None):
    config = load_config()
    links = [_Link("uav1"), _Link("uav2")]
    mission = load_mission(config.mission_path())
    sup = FlightSupervisor(
        FailsafeMachine(config.supervisor),
        links,
        FlightSetpoints(mission, config),
        config,
        commands=commands,
        spool_until=spool_until,
    )
    return sup, links


def test_the_supervisor_reads_what_is_queued_before_it_judges_a_silence() -> None:
    """A tick late by more than `silence_timeout` (a loaded machine) finds the vehicles'
    messages waiting in the socket: the supervisor drains the links first, so the vehicle
    is heard, not silent; a link with nothing queued is silent."""
    sup, links = _flight_supervisor()
    sup.decide(1.0, _frame(1.0), _state(1.0), SP)
    assert sup.sup.state == "fly"
    for link in links:
        link.age = 0.8  # nothing read for 0.8 s ...
    links[0].queued = True  # ... but uav1's messages are waiting
    sup.decide(1.8, _frame(1.8), _state(1.8), SP)
    assert sup.sup.state == "follow"
    assert [e.reason for e in sup.events][-1].startswith("uav2 silent (0.8 s without")


def test_integral_waits_for_the_spool_up_and_landing_streams_level_sticks() -> None:
    pending: list = []
    sup, links = _flight_supervisor(spool_until=1.0, commands=lambda: pending.copy() or [])
    assert sup.decide(0.5, _frame(0.5), _state(0.5), SP).integrate is False
    assert sup.decide(1.0, _frame(1.0), _state(1.0), SP).integrate is True
    pending.append(OperatorCommand("abort"))
    d = sup.decide(2.0, _frame(2.0), _state(2.0), SP)
    pending.clear()
    # LAND ordered; level sticks with the throttle at mid stick (hover 0.5), never a release
    assert d.commands is not None and not d.stop
    for cmd in d.commands:
        assert cmd.channels[:4] == (1500, 1500, 1500, 1500)
    assert all(k.sent == [("mode", "LAND")] for k in links)
    links[0].mode = "LAND"
    sup.decide(2.6, _frame(2.6), _state(2.6), SP)  # LAND again to the one not in LAND yet
    assert links[0].sent == [("mode", "LAND")] and links[1].sent[-1] == ("mode", "LAND")
    assert len(links[1].sent) == 2
    for k in links:
        k.armed = False
    d = sup.decide(3.1, _frame(3.1), _state(3.1), SP)
    assert d.stop and all(c.channels[:4] == (1500, 1500, 1500, 1500) for c in d.commands)


def test_the_vehicles_last_words_before_the_flight_ends_are_logged() -> None:
    """A STATUSTEXT that arrives just before both heartbeats say disarmed (the firmware's
    "Disarming motors") is an event of the flight, though the 10 Hz news had not polled."""
    sup, links = _flight_supervisor(commands=lambda: [OperatorCommand("abort")])
    sup.decide(2.0, _frame(2.0), _state(2.0), SP)  # LAND ordered
    sup.commands = lambda: []
    for k in links:
        k.mode, k.armed = "LAND", False
    sup.decide(3.05, _frame(3.05), _state(3.05), SP)
    links[1].status_texts = lambda: (1, ("Disarming motors",))  # type: ignore[method-assign]
    d = sup.decide(3.1, _frame(3.1), _state(3.1), SP)  # within 0.1 s of the last news
    assert d.stop
    assert ("uav2", "Disarming motors") in [(e.state, e.reason) for e in sup.events]


def test_kill_sends_the_throttle_low_with_the_forced_disarm() -> None:
    sup, links = _flight_supervisor(commands=lambda: [OperatorCommand("kill")])
    d = sup.decide(1.0, _frame(1.0), _state(1.0), SP)
    assert d.stop and all(c.channels[:4] == (1500, 1500, 1100, 1500) for c in d.commands)
    assert all(k.sent == [("disarm", True)] for k in links)


def test_a_vehicle_tilted_past_max_tilt_is_asked_to_land_and_the_pair_follows_it() -> None:
    """supervisor.max_tilt (0.7 rad) is enforced in flight from the ATTITUDE telemetry:
    uav2 rolled 0.5 rad and pitched 0.6 rad (tilt 0.76 rad) -> uav2 is asked to LAND, uav1
    holds the bar level at uav2's height (the follow), the integral frozen."""
    sup, links = _flight_supervisor()
    assert sup.decide(1.0, _frame(1.0), _state(1.0), SP).integrate
    assert sup.sup.state == "fly"

    def tilted() -> LinkHealth:
        return LinkHealth(0.1, 0.01, 10, 0, 0.0, True, "STABILIZE", 12.4, (0.5, 0.6, 0.0))

    links[1].health = tilted  # type: ignore[method-assign]
    d = sup.decide(1.1, _frame(1.1), _state(1.1), SP)
    assert sup.sup.state == "follow" and not d.integrate and d.setpoint is not None
    assert [e.reason for e in sup.events] == [
        "uav2 tilt 44 deg: uav1 follows uav2's height, the bar level"
    ]
    assert links[0].sent == [] and links[1].sent == [("mode", "LAND")]


def test_the_links_health_trips_as_their_status_and_the_usual_tick_is_flying() -> None:
    """`step` reads a link's LinkHealth as it reads its LinkStatus (the flight passes its
    links' LinkHealth as they are): a heartbeat just past the timeout is a departure in the
    same tick; a tick with nothing new returns the shared FLYING verdict."""

    def health(age: float, volts: float = 12.4) -> LinkHealth:
        return LinkHealth(age, 0.01, 10, 0, 0.0, True, "STABILIZE", volts, None)

    timeout = LIMITS.heartbeat_timeout
    for lost in (LinkStatus(timeout + 1e-9, 12.4), health(timeout + 1e-9)):
        sup = FailsafeMachine(LIMITS)
        assert sup.step(1.0, _frame(1.0), _state(1.0), SP, {"uav1": health(0.2)}) is FLYING
        v = sup.step(1.01, _frame(1.01), _state(1.01), SP, {"uav1": health(0.2), "uav2": lost})
        assert v.state == "follow" and [e.reason for e in v.events] == [
            f"uav2 link lost ({timeout + 1e-9:.1f} s without heartbeat): uav1 follows uav2's "
            "height, the bar level"
        ]


def test_the_tilt_is_checked_on_every_new_attitude() -> None:
    """The supervisor recomputes a vehicle's tilt only when its ATTITUDE changes: level,
    level again, then tilted past max_tilt lands both on that tick."""
    sup, links = _flight_supervisor()
    attitude: list = [(0.0, 0.0, 0.0)]

    def reported() -> LinkHealth:
        return LinkHealth(0.1, 0.01, 10, 0, 0.0, True, "STABILIZE", 12.4, attitude[0])

    links[0].health = reported  # type: ignore[method-assign]
    for t in (1.0, 1.01):
        assert sup.decide(t, _frame(t), _state(t), SP) is sup.decide(t, _frame(t), _state(t), SP)
        assert sup.sup.state == "fly"
    attitude[0] = (0.75, 0.0, 0.0)
    sup.decide(1.02, _frame(1.02), _state(1.02), SP)
    assert sup.sup.state == "follow"
    assert [e.reason for e in sup.events] == [
        "uav1 tilt 43 deg: uav2 follows uav1's height, the bar level"
    ]


# --- the pair: a vehicle that leaves the plan -------------------------------------------------


def _pair_state(t: float, z1: float = 1.8, vz1: float = 0.0, p=(0.0, 0.0, 0.4)) -> SystemState:
    """The bar hanging level at `p`, uav1 at height `z1` moving up at `vz1` m/s."""
    x = _state(t, p=p)
    p_uav = np.array([[0.0, 1.0, z1], [0.0, -1.0, 1.8]])
    v_uav = np.array([[0.0, 0.0, vz1], [0.0, 0.0, 0.0]])
    return replace(x, p_uav=p_uav, v_uav=v_uav)


def _links(uav1: LinkStatus | None = None, uav2: LinkStatus | None = None) -> dict:
    ok = LinkStatus(0.1, 12.4, 0.01, True, "STABILIZE")
    return {"uav1": uav1 or ok, "uav2": uav2 or ok}


def test_a_mode_the_ground_station_did_not_command_starts_the_follow() -> None:
    """uav1 reports LAND (its radio failsafe, or a safety pilot's switch): uav2 holds the
    set-point with the bar level, its height following uav1's measured height and vertical
    speed, the integral frozen; uav1 is not asked anything (its firmware has it); uav1
    descending faster than a quarter of its LAND_SPEED (0.5 m/s) ends the follow: uav2
    lands."""
    sup = FailsafeMachine(LIMITS)
    assert sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links()) is FLYING
    land1 = LinkStatus(0.1, 12.4, 0.01, True, "LAND")
    v = sup.step(1.01, _frame(1.01), _pair_state(1.01), SP, _links(land1))
    assert v.state == "follow" and not v.integrate and not v.land
    assert [(e.level, e.reason) for e in v.events] == [
        ("error", "uav1 mode LAND, not commanded: uav2 follows uav1's height, the bar level")
    ]
    assert v.setpoint.p == pytest.approx(SP.p) and v.setpoint.n == pytest.approx(SP.n)
    assert not sup.wants_land("uav1") and not sup.wants_land("uav2")
    # uav1 sinks 0.12 m at 0.1 m/s (its pause's altitude hold drifting): so does the set-point
    v = sup.step(1.02, _frame(1.02), _pair_state(1.02, z1=1.68, vz1=-0.1), SP, _links(land1))
    assert v.state == "follow" and v.events == ()
    assert v.setpoint.p == pytest.approx([0.0, 0.0, 0.4 - 0.12])
    assert v.setpoint.v == pytest.approx([0.0, 0.0, -0.1])
    # its LAND descent: faster than 0.125 m/s, uav2 lands with it
    v = sup.step(1.03, _frame(1.03), _pair_state(1.03, z1=1.6, vz1=-0.13), SP, _links(land1))
    assert v.state == "land" and v.land
    assert [e.reason for e in v.events] == ["uav1 descends at 0.13 m/s: uav2 lands with it"]
    assert sup.wants_land("uav2") and not sup.wants_land("uav1")


def test_the_follow_stops_at_the_floor_and_the_bar_on_the_floor_lands_the_other() -> None:
    sup = FailsafeMachine(LIMITS)
    land1 = LinkStatus(0.1, 12.4, 0.01, True, "LAND")
    sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links(land1))
    v = sup.step(1.1, _frame(1.1), _pair_state(1.1, z1=1.0, vz1=-0.1), SP, _links(land1))
    assert v.setpoint.p[2] == 0.0 and v.setpoint.v is None  # never below the floor
    x = _pair_state(1.2, z1=1.0, vz1=-0.1, p=(0.0, 0.0, 0.05))
    v = sup.step(1.2, _frame(1.2), x, SP, _links(land1))
    assert v.state == "land" and [e.reason for e in v.events] == ["bar on the floor: uav2 lands"]


def test_a_silent_vehicle_is_seen_within_silence_timeout_and_asked_to_land() -> None:
    """No message at all for `silence_timeout` (0.5 s; the vehicle sends about 12 a
    second): the pair follows it and it is asked to LAND (it may still hear us)."""
    assert LIMITS.silence_timeout == 0.5
    sup = FailsafeMachine(LIMITS)
    quiet = LinkStatus(0.45, 12.4, 0.49, True, "STABILIZE")
    assert sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links(uav2=quiet)) is FLYING
    quiet = LinkStatus(0.47, 12.4, 0.51, True, "STABILIZE")
    v = sup.step(1.02, _frame(1.02), _pair_state(1.02), SP, _links(uav2=quiet))
    assert v.state == "follow"
    assert v.events[0].reason.startswith("uav2 silent (0.5 s without a message): uav1 follows")
    assert sup.wants_land("uav2") and not sup.wants_land("uav1")
    assert sup.departures["uav2"].land_it


def test_the_silence_timers_run_from_the_loops_start() -> None:
    """Nothing reads the links between the arming (which heard both) and the first tick: a
    loaded machine may take longer than `silence_timeout` to assemble the flight. A link's
    ages count from `start` at most, and a link still quiet `silence_timeout` later is
    silent."""
    sup = FailsafeMachine(LIMITS, start=1.0)
    stale = LinkStatus(0.9, 12.4, 0.9, True, "STABILIZE")  # last read during the arming
    assert sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links(stale, stale)) is FLYING
    fresh = LinkStatus(0.1, 12.4, 0.01, True, "STABILIZE")
    quiet = LinkStatus(1.4, 12.4, 1.4, True, "STABILIZE")
    assert sup.step(1.49, _frame(1.49), _pair_state(1.49), SP, _links(fresh, quiet)) is FLYING
    v = sup.step(1.52, _frame(1.52), _pair_state(1.52), SP, _links(fresh, quiet))
    assert v.state == "follow"
    assert v.events[0].reason.startswith("uav2 silent (0.5 s without a message): uav1 follows")


def test_a_disarm_leaves_the_plan_only_after_the_vehicle_was_seen_armed() -> None:
    sup = FailsafeMachine(LIMITS)  # a vehicle never armed (a bench on the floor): nothing
    off = LinkStatus(0.1, 12.4, 0.01, False, "STABILIZE")
    assert sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links(off, off)) is FLYING
    sup = FailsafeMachine(LIMITS)
    sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links())
    v = sup.step(1.01, _frame(1.01), _pair_state(1.01), SP, _links(uav2=off))
    assert v.state == "follow" and v.events[0].reason.startswith("uav2 disarmed: uav1 follows")
    assert not sup.wants_land("uav2")


def test_a_second_vehicle_leaving_lands_both() -> None:
    sup = FailsafeMachine(LIMITS)
    land1 = LinkStatus(0.1, 12.4, 0.01, True, "LAND")
    sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links(land1))
    quiet = LinkStatus(0.6, 12.4, 0.6, True, "STABILIZE")
    v = sup.step(1.01, _frame(1.01), _pair_state(1.01), SP, _links(land1, quiet))
    assert v.state == "land"
    assert [e.reason for e in v.events] == ["uav2 silent (0.6 s without a message): both land"]
    assert sup.wants_land("uav2") and not sup.wants_land("uav1")


def test_while_landing_a_mode_not_commanded_is_reported_and_left_alone() -> None:
    """Landing, STABILIZE is tolerated until the LAND order arrives; another mode (a pilot's
    switch) is said once and that vehicle is no longer asked to LAND; a disarm is the
    landing's end, not news."""
    sup = FailsafeMachine(LIMITS)
    sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links())
    sup.command(1.0, "abort", SP)
    v = sup.step(1.01, _frame(1.01), _pair_state(1.01), SP, _links())
    assert v.state == "land" and sup.wants_land("uav1")
    pilot = LinkStatus(0.1, 12.4, 0.01, True, "ALT_HOLD")
    v = sup.step(1.02, _frame(1.02), _pair_state(1.02), SP, _links(pilot))
    assert [(e.state, e.level, e.reason) for e in v.events] == [
        ("land", "warning", "uav1 mode ALT_HOLD, not commanded")
    ]
    assert not sup.wants_land("uav1") and sup.wants_land("uav2")
    off = LinkStatus(0.1, 12.4, 0.01, False, "LAND")
    v = sup.step(1.03, _frame(1.03), _pair_state(1.03), SP, _links(pilot, off))
    assert v.events == ()


def test_the_operator_land_while_following_lands_both_now() -> None:
    sup = FailsafeMachine(LIMITS)
    land1 = LinkStatus(0.1, 12.4, 0.01, True, "LAND")
    sup.step(1.0, _frame(1.0), _pair_state(1.0), SP, _links(land1))
    assert [e.reason for e in sup.command(1.1, "land", SP)] == ["operator: land (both land now)"]
    assert sup.state == "land"


def _battery_machine(action: int) -> FailsafeMachine:
    limits = VehicleLimits(BatteryLimits(low_voltage=10.5, timer=2.0, low_action=action))
    return FailsafeMachine(LIMITS, vehicles={"uav1": limits, "uav2": limits})


@pytest.mark.parametrize(("action", "land_it"), [(0, True), (1, False)])
def test_battery_dips_fly_on_and_a_sustained_low_leaves_after_batt_low_timer(
    action: int, land_it: bool
) -> None:
    """SYS_STATUS at 1 Hz (each value held until the next): one low sample at a time (a sag
    under load) never fires; readings below BATT_LOW_VOLT without a break for more than
    BATT_LOW_TIMER (2 s here) are uav1's battery failsafe, as its firmware judges it
    (AP_BattMonitor_Backend::update_failsafes): the pair follows it. With BATT_FS_LOW_ACT 0
    its firmware does nothing, so it is asked to LAND; with 1 it lands itself."""
    sup = _battery_machine(action)
    t, dt = 0.0, 0.01
    sample = 12.4
    for k in range(2000):  # 20 s: a 9.5 V sample every 3 s
        t = k * dt
        if k % 100 == 0:
            sample = 9.5 if k % 300 == 0 else 12.3
        v = sup.step(t, _frame(t), _pair_state(t), SP, _links(LinkStatus(0.1, sample, 0.01)))
        assert v is FLYING, t
    start = t + dt
    fired = None
    for k in range(1, 400):
        t = start + (k - 1) * dt
        v = sup.step(t, _frame(t), _pair_state(t), SP, _links(LinkStatus(0.1, 10.3, 0.01)))
        if v.state != "fly":
            fired = t
            break
    assert fired is not None and 2.0 < fired - start <= 2.0 + dt + 1e-9
    assert v.events[0].reason.startswith(
        "uav1 battery low: 10.30 V below BATT_LOW_VOLT 10.5 V for more than 2 s: uav2 follows"
    )
    assert sup.departures["uav1"].land_it is land_it and sup.wants_land("uav1") is land_it


def test_vehicle_limits_come_from_the_vehicles_parameters() -> None:
    params = {"BATT_LOW_VOLT": 14.2, "BATT_LOW_TIMER": 5, "BATT_FS_LOW_ACT": 1, "LAND_SPEED": 30}
    lim = VehicleLimits.from_params(params, LIMITS)
    assert lim.battery == BatteryLimits(14.2, 0.0, 5.0, 1, 0)
    assert lim.land_speed == pytest.approx(0.3)
    fallback = VehicleLimits.from_params({}, replace(LIMITS, min_battery_voltage=13.0))
    assert fallback.battery.low_voltage == 13.0 and fallback.battery.timer == 10.0


def test_the_vehicles_news_goes_to_the_events_once() -> None:
    """Each mode change and each STATUSTEXT of a vehicle is an event of the supervisor's
    (the log's /events and the console), named by the vehicle, once."""
    sup, links = _flight_supervisor()
    texts: list[str] = []
    links[0].status_texts = lambda: (len(texts), tuple(texts))  # type: ignore[method-assign]
    sup.decide(1.0, _frame(1.0), _state(1.0), SP)
    texts.append("Radio Failsafe")
    links[0].mode = "LAND"
    sup.decide(1.2, _frame(1.2), _state(1.2), SP)
    sup.decide(1.4, _frame(1.4), _state(1.4), SP)
    news = [(e.state, e.reason) for e in sup.events if e.state == "uav1"]
    assert news == [("uav1", "mode STABILIZE -> LAND"), ("uav1", "Radio Failsafe")]
    assert sup.sup.state == "follow"


def _bar_at(sup: FailsafeMachine, t0: float, t1: float, z: float, sp_z: float) -> list:
    sp = Setpoint(0.0, np.array([0.0, 0.0, sp_z]), np.array([0.0, 1.0, 0.0]))
    return [
        sup.step(t, _frame(t), _state(t, p=(0.0, 0.0, z)), sp, UP)
        for t in np.arange(round((t1 - t0) * 100)) / 100 + t0
    ]


def test_a_bar_that_comes_down_unplanned_lands_both_after_bar_down_time() -> None:
    """Lift-off (the bar on the floor, the plan rising) and a planned landing (the plan
    lowered with the bar) are no failure; the bar resting on the floor after it has flown,
    while the plan holds it 0.4 m up, lands both after BAR_DOWN_TIME, a brief touch does not."""
    from groundstation.flight.failsafe import BAR_DOWN_TIME

    sup = FailsafeMachine(LIMITS)
    assert all(v is FLYING for v in _bar_at(sup, 0.0, 5.0, 0.02, 0.4))  # lift-off: not flown
    assert all(v is FLYING for v in _bar_at(sup, 5.0, 6.0, 0.4, 0.4))  # flying
    assert all(v is FLYING for v in _bar_at(sup, 6.0, 7.5, 0.02, 0.4))  # a touch, < 2 s
    assert all(v is FLYING for v in _bar_at(sup, 7.5, 8.0, 0.4, 0.4))
    assert all(v is FLYING for v in _bar_at(sup, 8.0, 20.0, 0.02, 0.1))  # planned landing
    assert all(v is FLYING for v in _bar_at(sup, 20.0, 21.0, 0.4, 0.4))
    verdicts = _bar_at(sup, 21.0, 21.0 + BAR_DOWN_TIME + 0.05, 0.02, 0.4)
    assert all(v is FLYING for v in verdicts[:-5]) and verdicts[-1].land
    (event,) = next(v.events for v in verdicts if v is not FLYING)
    assert event.reason == (
        f"bar down: on the floor (z 0.02 m) for {BAR_DOWN_TIME + 0.01:.1f} s where the plan "
        "holds it at 0.40 m"
    )
    liftoff = FailsafeMachine(LIMITS, bar_down_from=10.0)  # fly: the mission from 10 s
    _bar_at(liftoff, 0.0, 1.5, 0.2, 0.4)  # the lift-off's first tug bounces the bar up
    assert all(v is FLYING for v in _bar_at(liftoff, 1.5, 12.0, 0.02, 0.4))  # and down
    _bar_at(liftoff, 12.0, 13.0, 0.4, 0.4)  # lifted, in the mission
    assert _bar_at(liftoff, 13.0, 13.0 + BAR_DOWN_TIME + 0.05, 0.02, 0.4)[-1].land
    off = FailsafeMachine(LIMITS, bar_down=False)  # a simulation without a floor
    _bar_at(off, 0.0, 1.0, 0.4, 0.4)
    assert all(v is FLYING for v in _bar_at(off, 1.0, 5.0, 0.02, 0.4))
