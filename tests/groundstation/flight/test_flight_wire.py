"""Flights over the wire against `python -m sitl` (issue: the flight): lift-off from the
floor, and the supervisor's failsafes, each checked in the log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from groundstation.console.keys import OperatorCommand
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.logs.read import read_messages
from groundstation.logs.replay import replay_log
from tests.support.serial_bridge import PtyUdpBridge
from tests.support.wire import At, ScriptedConsole, WireSim, fly_wire, log_events, stamp_seconds

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]


def _link_modes(log: Path, name: str) -> list[tuple[float, str, bool]]:
    return [
        (stamp_seconds(m), m["mode"], m["armed"])
        for _, _, _, m in read_messages(log, [f"/link/{name}"])
    ]


def assert_overridden_until_disarmed(log: Path) -> None:
    """No armed tick without an override: every tick while a vehicle's last reported state was
    armed sent it roll, pitch, throttle and yaw PWMs (no release, no "leave alone"), and the
    ticks went on until both vehicles reported disarmed."""
    for name in ("uav1", "uav2"):
        states = _link_modes(log, name)
        assert states and states[-1][2] is False, f"{name} did not end disarmed"
        rc = [
            (stamp_seconds(m), m["channels"]) for _, _, _, m in read_messages(log, [f"/rc/{name}"])
        ]
        assert rc
        i = 0
        armed = True  # the log starts after both acked the arm command
        for t, channels in rc:
            while i < len(states) and states[i][0] <= t:
                armed = states[i][2]
                i += 1
            if armed:
                assert all(800 <= c <= 2200 for c in channels[:4]), (name, t, channels)
        disarmed_at = min(
            t for t, _, a in states if not a and t >= max(u for u, _, b in states if b)
        )
        assert rc[-1][0] >= disarmed_at - 1e-6


def test_lift_off_hold_and_mocap_faults(tmp_path: Path) -> None:
    """Takes off from the floor and holds the bar; a 0.2 s body loss is ridden through; the
    mocap stream stopping gives hold, then both land within T2."""
    with WireSim() as wire:
        bar_z: list[tuple[float, float]] = []

        def watch(tick) -> None:
            if tick.state.valid:
                bar_z.append((tick.t, float(np.linalg.norm(tick.state.p - tick.setpoint.p))))

        lost = At(34.0, lambda tick: wire.inject("body uav1 lost 0.2"))
        stop = At(40.0, lambda tick: wire.inject("mocap stop"))
        config, result, log = fly_wire(wire, tmp_path, observers=(watch, lost, stop), duration=60.0)
    ev = log_events(log)
    t_lost, t_stop = lost.fired_at, stop.fired_at
    assert t_lost is not None and t_stop is not None
    # holding the first set-point before the faults (mission at +15.5 s after arming)
    errs = [e for t, e in bar_z if t_lost - 4.0 <= t <= t_lost]
    assert errs and max(errs) < 0.05
    # the 0.2 s loss: at most a hold, no landing before the mocap stops
    assert not [e for e in ev if e["name"] in ("land", "descend") and stamp_seconds(e) < t_stop]
    # the stream stops: hold first, then land within T2 (+ the pipe and one tick)
    holds = [e for e in ev if e["name"] == "hold" and stamp_seconds(e) > t_stop]
    lands = [e for e in ev if e["name"] == "land" and stamp_seconds(e) > t_stop]
    assert holds and lands
    assert stamp_seconds(holds[0]) - t_stop < config.supervisor.stale_land
    assert stamp_seconds(lands[0]) - t_stop <= config.supervisor.stale_land + 0.3
    assert "mocap lost" in lands[0]["message"]
    assert stamp_seconds(holds[0]) < stamp_seconds(lands[0])
    # both vehicles were switched to LAND, and ended disarmed
    for name in ("uav1", "uav2"):
        modes = _link_modes(log, name)
        assert any(mode == "LAND" for t, mode, _ in modes if t > stamp_seconds(lands[0]))
        assert modes[-1][2] is False
    assert result.exit_code == 0
    # the summary (FlightSummary) ends where the landing began
    landing = min(e.t for e in result.events if e.state in ("descend", "land", "killed"))
    assert abs(landing - stamp_seconds(lands[0])) < 1e-6
    assert result.phases and result.phases[-1].end == landing
    assert_overridden_until_disarmed(log)
    # the flight log replays exactly, holds and landing included (the supervisor's word and
    # the set-points are re-applied from /loop/tick); other gains change the commands
    same = replay_log(log, out=tmp_path / "same.mcap", progress=False, commands_only=True)
    assert same.identical and same.ticks > 3000
    other = replay_log(
        log,
        ["controller.gains.kd=[3.0,3.0,1.2]"],
        out=tmp_path / "o.mcap",
        progress=False,
        commands_only=True,
    )
    assert not other.identical


def test_one_link_dies_both_land(tmp_path: Path) -> None:
    """uav2's radio dies both ways: within `silence_timeout` of its last message (it sends
    about 12 a second) the pair follows it (asked to LAND, it cannot hear); its own radio
    failsafe lands it after RC_FS_TIMEOUT and the 4 s pause, and uav1 lands with it."""
    with WireSim() as wire:
        down = At(20.0, lambda tick: wire.inject("link uav2 down"))
        config, result, log = fly_wire(wire, tmp_path, observers=(down,))
    events = log_events(log)
    follow = next(e for e in events if e["name"] == "follow")
    assert follow["message"].startswith("uav2 silent (0.5 s without a message): uav1 follows")
    delay = stamp_seconds(follow) - down.fired_at
    # the last message came up to ~0.25 s (a HEARTBEAT period) before the link died
    silence = config.supervisor.silence_timeout
    assert silence - 0.3 < delay < silence + 0.3 and delay < 1.0
    lands = [e for e in events if e["name"] == "land"]
    assert lands and stamp_seconds(lands[0]) > stamp_seconds(follow)
    modes = _link_modes(log, "uav1")
    assert any(mode == "LAND" for t, mode, _ in modes if t > stamp_seconds(lands[0]))
    assert modes[-1][2] is False and result.exit_code == 0


def test_kill_key_disarms_both_within_one_tick(tmp_path: Path) -> None:
    """Hold, then a step typed in hold (refused: the set-point stays frozen), then the kill."""
    console = ScriptedConsole()
    ticks: list[float] = []
    held: list[np.ndarray] = []

    def press(at: float, name: str, *value: float) -> At:
        return At(at, lambda tick: console.pending.append(OperatorCommand(name, value)))

    hold, step, kill = press(16.0, "hold"), press(17.0, "step", 0.1, 0.0, 0.0), press(18.0, "kill")

    def watch(tick) -> None:
        ticks.append(tick.t)
        if hold.fired_at is not None and kill.fired_at is None:
            held.append(tick.setpoint.p)

    with WireSim() as wire:
        _, result, log = fly_wire(
            wire, tmp_path, observers=(hold, step, kill, watch), console=console
        )
        # the vehicles themselves: disarmed (ask them over a fresh link)
        for name, sysid in (("uav1", 1), ("uav2", 2)):
            link = MavlinkVehicleLink(f"udpout:127.0.0.1:{wire.endpoints[name]}", sysid, name=name)
            try:
                assert link.wait_heartbeat(timeout=5.0)
                link.wait_heartbeat(timeout=3.0)
                assert link.health().armed is False
            finally:
                link.close()
    events = log_events(log)
    refused = [e for e in events if e["message"] == "operator: x+0.10 refused (hold)"]
    assert len(refused) == 1 and refused[0]["name"] == "hold"
    assert stamp_seconds(refused[0]) == pytest.approx(step.fired_at, abs=0.05)
    assert np.ptp(np.array(held[5:]), axis=0) == pytest.approx(np.zeros(3), abs=1e-12)
    killed = [e for e in events if e["name"] == "killed"]
    assert len(killed) == 1
    # the kill is acted on in the tick after the key (the one that drains it) and the loop
    # stops there: the key's tick and the kill's tick are consecutive
    k = ticks.index(kill.fired_at)
    assert stamp_seconds(killed[0]) == pytest.approx(ticks[k + 1], abs=1e-6)
    assert ticks[-1] == pytest.approx(stamp_seconds(killed[0]), abs=1e-6)
    assert result.exit_code == 1


def test_flight_on_the_udp_pose_stream_and_serial_radios(tmp_path: Path) -> None:
    """The same flight fed by the documented UDP pose stream instead of Qualisys, with both
    vehicles on serial radios: the links open pty devices at the configured 57600 baud,
    bridged to the simulated vehicles' UDP ports at that line rate (a SiK radio pair)."""
    import socket

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    errors: list[tuple[float, float]] = []

    def watch(tick) -> None:
        if tick.state.valid:
            errors.append((tick.t, float(np.linalg.norm(tick.state.p - tick.setpoint.p))))

    with (
        WireSim(sitl_args=["--udp-target", f"127.0.0.1:{port}"]) as wire,
        PtyUdpBridge(wire.endpoints["uav1"], baud=57600) as radio1,
        PtyUdpBridge(wire.endpoints["uav2"], baud=57600) as radio2,
    ):
        extra = ["mocap.source=udp", "mocap.udp.bind=127.0.0.1", f"mocap.udp.port={port}"]
        extra += [f"vehicles.0.link={radio1.device}", f"vehicles.1.link={radio2.device}"]
        extra += ["vehicles.0.baud=57600", "vehicles.1.baud=57600"]
        _, result, log = fly_wire(wire, tmp_path, observers=(watch,), duration=32.0, extra=extra)
    # the flight ends at 32 s of the loop (its landing's set-point comes down from there);
    # the first valid tick may come a few frames after the loop's first
    t0 = errors[0][0]
    late = [e for t, e in errors if 27.0 <= t - t0 <= 31.0]
    assert late and max(late) < 0.05  # lifted and holding the first set-point
    assert result.exit_code == 0
    supervisor = [e["name"] for e in log_events(log) if e["name"] not in ("uav1", "uav2")]
    assert supervisor[-1] == "land"  # (the vehicles' own news follows: LAND, disarmed)
    assert_overridden_until_disarmed(log)
    # a flight's worth of overrides and telemetry went through each radio, within its line rate
    for radio in (radio1, radio2):
        assert radio.to_vehicle > 30 * 100 * 25  # >= 30 s of 100 Hz overrides (~30 B each)
        assert radio.to_gcs > 1000
