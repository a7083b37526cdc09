"""The fast simulation flies the flight's supervisor (groundstation/sim/supervisor.py) on a
world with a floor: a limit or a low battery ends the run where `fly` would land, and the
summary says so; the paper's experiment meets none of them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.config import with_overrides
from groundstation.flight.failsafe import BAR_DOWN_TIME
from groundstation.logs.replay import replay_log
from groundstation.signals import Setpoint, SystemState
from groundstation.sim.rigid import format_summary, run_simulation
from groundstation.sim.supervisor import FLY_WOULD_FOLLOW, TELEMETRY_HZ, SimSupervisor
from mocap.frames import BodyPose, PoseFrame
from sitl.model.arducopter import battery_voltage
from sitl.model.params import battery_params

COLD_HEAVY = ["sim.bar_mass=0.6", "controller.integral_init_bar_mass=null"]


def _arena_diagonal(config) -> float:
    lo, hi = config.supervisor.geofence_min, config.supervisor.geofence_max
    return math.dist(lo, hi)


def test_the_paper_experiment_meets_no_limit_and_no_floor(paper: tuple) -> None:
    config, mission = paper
    result = run_simulation(config, mission, duration=30.0)
    assert result.failsafe is None and result.floor is None
    assert result.duration == 30.0 and result.ticks == 3001
    text = format_summary(result)
    assert "failsafe" not in text and "floor" not in text


def test_a_heavy_bar_with_a_cold_integral_comes_down_and_lands_both(paper: tuple) -> None:
    """0.6 kg, the integral from 0: the bar sinks to the floor (no longer through it: the
    1,183 m of the plant without a floor) and rests there while the plan holds it 0.4 m up:
    after BAR_DOWN_TIME the supervisor's "bar down" lands both, the run ends there and says
    what `fly` would have done; no phase reports a distance outside the arena."""
    config, mission = paper
    result = run_simulation(with_overrides(config, COLD_HEAVY), mission)
    fs = result.failsafe
    assert fs is not None and fs.event.state == "land"
    assert fs.reason.startswith("bar down: on the floor (z ")
    assert fs.reason.endswith(f"for {BAR_DOWN_TIME:.1f} s where the plan holds it at 0.40 m")
    # from 0.4 m, the law's thrust short of the bar's weight: down within the first second
    floor = result.floor
    assert floor is not None and 0.5 < floor.first < 1.0 and floor.resting
    # resting (its centre below BAR_RESTING) within 0.1 s of the touchdown, then BAR_DOWN_TIME
    assert abs(fs.event.t - (floor.first + BAR_DOWN_TIME)) < 0.1
    assert result.duration == fs.event.t
    assert max(ph.position_error for ph in result.phases) < 0.5
    text = format_summary(result)
    assert "failsafe at" in text and "fly would switch both vehicles to LAND" in text


def test_without_a_floor_the_heavy_cold_bar_falls_through_as_in_p_and_d(paper: tuple) -> None:
    """`sim.floor: null` is P&D's airborne plant alone (identify's diverging truths use it):
    nothing to come down on, so no "bar down"; the geofence lands the falling bar."""
    config, mission = paper
    result = run_simulation(with_overrides(config, [*COLD_HEAVY, "sim.floor=null"]), mission)
    assert result.floor is None and result.failsafe is not None
    assert result.failsafe.reason.startswith("geofence: bar at (")


def test_a_geofence_breach_ends_the_run_where_fly_would_land(paper: tuple, tmp_path) -> None:
    """The same cold heavy bar under a geofence floor of 0.3 m: the supervisor lands as the
    falling bar's estimate leaves it (a frame or two after the truth: noise, the estimator's
    filter), the run ends at that tick, the summary's last phase ends there, it says what
    `fly` would have done, and the log, which ends with that event, replays identically."""
    config, mission = paper
    config = with_overrides(config, [*COLD_HEAVY, "supervisor.geofence_min=[-3.0, -3.0, 0.3]"])
    log = tmp_path / "fence.mcap"
    result = run_simulation(config, mission, log_path=log)
    fs = result.failsafe
    assert fs is not None and fs.event.state == "land" and fs.event.level == "error"
    assert fs.event.reason.startswith("geofence: bar at (")
    z = float(fs.event.reason.split(", ")[2].rstrip(")"))
    assert 0.27 < z <= 0.3, fs.event.reason  # just past the fence (2 decimals), estimated
    # 0.1 m of fall from rest under the law's shortfall: about 0.45 s
    assert 0.3 < fs.event.t < 0.6 and result.duration == fs.event.t
    frames = round((fs.event.t - config.sim.mocap.latency) * config.mocap.rate) + 1
    assert result.ticks == frames and result.floor is None  # it ends at that tick
    (phase,) = result.phases
    assert phase.end == fs.event.t and phase.sampled_at == pytest.approx(fs.event.t, abs=0.011)
    assert phase.position_error < _arena_diagonal(config)
    text = format_summary(result)
    assert f"failsafe at {fs.event.t:.2f} s: geofence: bar at" in text
    assert "fly would switch both vehicles to LAND here" in text
    replayed = replay_log(log, out=tmp_path / "fence.replay.mcap", progress=False)
    assert replayed.identical and replayed.ticks == result.ticks


@pytest.mark.slow
def test_thirty_minutes_end_in_the_battery_failsafe(paper: tuple) -> None:
    """`sim --duration 1800`: the pack reaches the supervisor's 10.5 V when its 12 minutes
    are up (linear from 12.6 V), and sags on below: after BATT_LOW_TIMER (10 s) of readings
    below it (SYS_STATUS at 1 Hz, as `fly` reads it) both vehicles' battery failsafes land
    the pair in the same tick; no phase reports a distance beyond the arena (the plant
    without a floor and a supervisor said 557 km)."""
    config, mission = paper
    result = run_simulation(config, mission, duration=1800.0)
    fs = result.failsafe
    assert fs is not None and "uav1 battery low" in fs.reason
    assert "uav2 battery low" in fs.reason and fs.events[-1].state == "land"
    battery = battery_params(config.sim)
    below = fs.event.t - 10.0  # BATT_LOW_TIMER: low for more than 10 s
    assert battery_voltage(below, battery) < config.supervisor.min_battery_voltage
    assert battery_voltage(below - 1.0, battery) >= config.supervisor.min_battery_voltage
    assert 730.0 < fs.event.t < 732.0 and result.duration == fs.event.t
    assert max(ph.position_error for ph in result.phases) < _arena_diagonal(config)
    assert result.phases[-1].end == fs.event.t


class _TiltedWorld:
    """A world double: vehicle 1 tilted 45 deg, full battery."""

    t, t0 = 1.0, 0.0
    thrust_dirs = np.array([[math.sin(0.785), 0.0, math.cos(0.785)], [0.0, 0.0, 1.0]])


def test_a_vehicle_tilted_past_the_limit_lands_both(paper: tuple) -> None:
    """The flight's tilt limit on the world's thrust direction (what ATTITUDE reports): uav1
    leaves the plan, where `fly` would have uav2 follow it down; the run ends there."""
    config, _ = paper
    sup = SimSupervisor(config, _TiltedWorld())
    bodies = tuple(
        BodyPose(n, np.zeros(3), np.array([0, 0, 0, 1.0]), True) for n in ("bar", "uav1", "uav2")
    )
    frame = PoseFrame(100, 1.0, 1.0, bodies)
    z, e3 = np.zeros(3), np.array([0.0, 0.0, 1.0])
    x = SystemState(
        t=1.0, capture_time=1.0, p=np.array([0.0, 0.0, 0.4]), v=z, n=np.array([0.0, 1.0, 0.0]),
        omega=z, p_uav=np.array([[0, 1, 1.8], [0, -1, 1.8]], float), v_uav=np.zeros((2, 3)),
        yaw_uav=np.zeros(2), cable_dirs=np.array([e3, e3]),
    )  # fmt: skip
    decision = sup.decide(1.0, frame, x, Setpoint(1.0, x.p, x.n))
    assert decision.stop and sup.failsafe is not None
    assert sup.failsafe.event.reason.startswith("uav1 tilt 45 deg: uav2 follows")
    assert sup.failsafe.action == FLY_WOULD_FOLLOW
    volts = battery_voltage(1.0, battery_params(config.sim))
    assert [r.battery_voltage for r in sup.readings.values()] == [volts, volts]


def test_the_telemetry_comes_at_the_rates_fly_requests() -> None:
    from groundstation.flight.links import STREAM_RATES_HZ

    assert {k: STREAM_RATES_HZ[k] for k in TELEMETRY_HZ} == TELEMETRY_HZ
