"""Cross-validation: the same scenarios flown by the simulated ArduCopter (sitl/model/, on the
world of ``python -m sitl``) and by ArduPilot's own firmware (on sitl/world/firmware_world.py),
over MAVLink on loopback in real time, and what each did (docs/firmware-in-the-loop.md).

`fly_scenarios` is a scripted pilot for uav1 (uav2 stays disarmed on the floor, the bar's
cable to uav1 slack below 1.3 m): an arming attempt with no RC ever seen, arming on level
sticks with the throttle low, a throttle step to the pilot throttle 1.2 MOT_THST_HOVER
(arming to lift-off), an altitude hold on the world's truth (the pilot's eyes), the throttle
held at MOT_THST_HOVER and 1.2 MOT_THST_HOVER (the thrust from the climb's acceleration), a
pitch-stick step at altitude (the steady lean and the step response's time constant, whose
inverse is the effective k_theta of P&D (36)), then the overrides stop: the radio failsafe,
LAND, the descent and the disarm, each as the vehicle's own STATUSTEXT and mode say.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.config import Config
from groundstation.control.actuation import level_channels, stick_to_pwm
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.pipeline import arducopter_params
from sitl.config import WorldConfig

__all__ = [
    "TOLERANCES",
    "Bench",
    "CrossValidation",
    "FirmwareBench",
    "PythonBench",
    "crossval_config",
    "differences",
    "fly_scenarios",
    "format_table",
]

Truth = Mapping[str, tuple[tuple[float, ...], tuple[float, ...]]]


def _world_config(config: Config) -> WorldConfig:
    return WorldConfig(
        system=config.system, vehicles=config.vehicles, sim=config.sim, mocap=config.mocap
    )


class Bench:
    """A world with two vehicles, served in a thread, and the ground station's links to
    them: `truth` the world's poses, `links` uav1's and uav2's."""

    links: list[MavlinkVehicleLink]
    truth: Callable[[], Truth]
    name: str

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Bench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PythonBench(Bench):
    """The simulated vehicles (`SimArduCopter`) on the real-time world of ``python -m sitl``
    (sitl/world/realtime.py), in this process."""

    name = "simulated"

    def __init__(self, config: Config) -> None:
        from sitl.model.arducopter_vehicle import simulated_vehicle
        from sitl.wire.mavlink_vehicle import SimArduCopter
        from sitl.world.realtime import RealtimeWorld

        cfg = _world_config(config)
        self.vehicles = []
        for k, v in enumerate(cfg.vehicles):
            truth = simulated_vehicle(cfg, k)
            self.vehicles.append(
                SimArduCopter(
                    v.sysid,
                    ("127.0.0.1", 0),
                    params=truth.params,
                    receiver=truth.receiver,
                    thrust_max=truth.thrust_max,
                    field_elevation=cfg.sim.field_elevation,
                    name=v.name,
                )
            )
        self.world = RealtimeWorld(cfg, self.vehicles)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.world.run, args=(self._stop,), daemon=True)
        self._thread.start()
        self.links = [
            MavlinkVehicleLink(f"udpout:127.0.0.1:{v.address[1]}", v.sysid, name=v.name)
            for v in self.vehicles
        ]
        self.truth = self.world.truth

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        for link in self.links:
            link.close()
        for v in self.vehicles:
            v.close()


class FirmwareBench(Bench):
    """ArduPilot's own firmware, one process per vehicle, on the firmware world
    (sitl/world/firmware_world.py) served in lockstep in this process; its parameters set as
    `sim --wire --firmware` sets them (`groundstation.sim.firmware.prepare_links`)."""

    name = "firmware"

    def __init__(self, config: Config, binary: Path, echo: Callable[[str], None] = print):
        from groundstation.sim.firmware import prepare_links
        from sitl.firmware.json_link import JsonPort
        from sitl.firmware.process import free_udp_port, vehicle_processes
        from sitl.world.firmware_world import FirmwareWorld

        cfg = _world_config(config)
        self.world = FirmwareWorld(cfg)
        self.ports = [JsonPort() for _ in cfg.vehicles]
        udp = [free_udp_port() for _ in cfg.vehicles]
        self.processes = vehicle_processes(cfg, binary, [p.port for p in self.ports], udp)
        self.links = []
        self._stop = threading.Event()
        self.stats: Any = None  # the lockstep's statistics, once it ends
        self._thread = threading.Thread(target=self._serve, daemon=True)
        try:
            for p in self.processes:
                p.start()
            self._thread.start()
            self.links = [
                MavlinkVehicleLink(f"udpin:127.0.0.1:{port}", v.sysid, name=v.name)
                for port, v in zip(udp, cfg.vehicles, strict=True)
            ]
            if not prepare_links(config, self.links, echo, wait_prearm=False):
                raise RuntimeError("the firmware did not get ready (see above)")
        except BaseException:
            self.close()
            raise
        self.truth = self.world.truth

    def _serve(self) -> None:
        self.stats = self.world.serve(self.ports, self._stop)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)
        for link in self.links:
            link.close()
        for p in self.processes:
            p.close()
        for port in self.ports:
            port.close()


@dataclass
class CrossValidation:
    """What one vehicle model did in `fly_scenarios` (SI units; NaN: not reached).

    refused: the arming refusal's STATUSTEXT with no RC ever seen.  armed: arming accepted
    on level sticks, throttle low.  liftoff: s from the arm's acceptance to 2 cm off the
    floor (throttle stick at 1.2 MOT_THST_HOVER from the acceptance on).  thrust_hover,
    thrust_above: thrust / thrust_max at the pilot throttle MOT_THST_HOVER and 1.2 times it
    (from the climb's acceleration).  lean: deg, the steady tilt for the pitch stick at a
    third of its travel (`lean_command`: the tilt STABILIZE targets for it).  rise_63: s to
    63 % of that tilt after the step (1 / rise_63: the effective k_theta).  failsafe: s from
    the last override to LAND.  texts: the vehicle's STATUSTEXT from then on.  descent: m/s,
    LAND's steady descent speed.  pause: s in LAND before the descent starts.  disarm: s
    from touchdown to disarmed.
    """

    name: str
    refused: str = ""
    armed: bool = False
    liftoff: float = math.nan
    thrust_hover: float = math.nan
    thrust_above: float = math.nan
    lean: float = math.nan
    lean_command: float = math.nan
    rise_63: float = math.nan
    failsafe: float = math.nan
    texts: list[str] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    descent: float = math.nan
    pause: float = math.nan
    disarm: float = math.nan

    @property
    def k_theta(self) -> float:
        """The effective attitude gain of (36), 1/s: 1 / (time to 63 % of a lean step)."""
        return 1.0 / self.rise_63 if self.rise_63 > 0 else math.nan


class _Pilot:
    """Streams uav1's overrides at 50 Hz and samples the world's truth, on the wall clock."""

    def __init__(self, bench: Bench, config: Config) -> None:
        self.bench = bench
        self.link = bench.links[0]
        self.params = arducopter_params(config.vehicles[0])
        self.mass = (config.sim.vehicle_masses or config.system.vehicle_masses)[0]
        self.g = config.system.gravity
        self.thrust_max = config.vehicles[0].thrust_max
        self.streaming = True
        self.samples: list[tuple[float, float, float, float]] = []  # t, z, tilt (rad), vz
        self._last: tuple[float, float] | None = None

    def tick(self, channels: Sequence[int] | None) -> None:
        if channels is not None:
            self.link.send_rc(channels)
        for link in self.bench.links:
            link.poll()
            link.send_heartbeat_if_due()
        now = time.monotonic()
        pose = self.bench.truth()["uav1"]
        z = float(pose[0][2])
        x, y, _, _ = pose[1]
        up_z = 1.0 - 2.0 * (x * x + y * y)  # the body z axis's world z (quaternion x, y, z, w)
        vz = 0.0 if self._last is None else (z - self._last[1]) / max(now - self._last[0], 1e-3)
        self._last = (now, z)
        self.samples.append((now, z, math.acos(max(-1.0, min(1.0, up_z))), vz))

    def fly(
        self,
        seconds: float,
        channels: Callable[[float], Sequence[int] | None],
        until: Callable[[], bool] | None = None,
    ) -> float:
        """Stream `channels(t)` (t s from now; None: send nothing) for `seconds` or until
        `until()`; returns when it ended (monotonic)."""
        start = time.monotonic()
        while True:
            now = time.monotonic()
            if now - start >= seconds or (until is not None and until()):
                return now
            self.tick(channels(now - start))
            time.sleep(max(0.0, 0.02 - (time.monotonic() - now)))

    def z(self) -> float:
        return self.samples[-1][1] if self.samples else math.nan

    def hold(self, z_ref: float, pitch: float = 0.0) -> Callable[[float], Sequence[int]]:
        """Channels holding `z_ref` m (a PD on the truth, about the vehicle's own hover
        throttle m g / thrust_max) with the pitch stick at `pitch` (normalised)."""

        def channels(_: float) -> Sequence[int]:
            _, z, _, vz = self.samples[-1] if self.samples else (0, 0, 0, 0)
            h = self.mass * self.g / self.thrust_max
            throttle = h + 0.15 * (z_ref - z) - 0.12 * vz
            return self.sticks(min(max(throttle, 0.05), 0.9), pitch)

        return channels

    def sticks(self, throttle: float, pitch: float = 0.0) -> tuple[int, ...]:
        ch = list(level_channels(self.params, throttle))
        ch[self.params.pitch.channel - 1] = stick_to_pwm(pitch, self.params.pitch)
        return tuple(ch)


def _acceleration(samples: Sequence[tuple[float, float, float, float]], t0: float, t1: float):
    """The vertical acceleration (m/s^2) of the truth between t0 and t1: a parabola's."""
    sel = [(t, z) for t, z, _, _ in samples if t0 <= t <= t1]
    if len(sel) < 8:
        return math.nan
    t, z = np.array(sel).T
    return float(2.0 * np.polyfit(t - t0, z, 2)[0])


def fly_scenarios(
    bench: Bench, config: Config, echo: Callable[[str], None] = print
) -> CrossValidation:
    """Fly the scenarios of the module docstring with `bench`'s uav1; what it did."""
    out = CrossValidation(bench.name)
    pilot = _Pilot(bench, config)
    link = pilot.link
    hover = pilot.params.hover_throttle
    for lk in bench.links:
        if not lk.wait_heartbeat(20.0):
            raise RuntimeError(f"{lk.name}: no heartbeat")
        lk.request_streams()
    # 1. arming with no RC ever seen (a fresh vehicle: the firmware's own refusal), asked
    # again until it refuses the same way twice with its sensors ready (the firmware's EKF
    # aligns first: 10-20 s)
    texts: list[str] = []
    for _ in range(30):
        before = texts
        link.request_arm()
        pilot.fly(3.0, lambda t: None, until=lambda: link.ack(_ARM) is not None)
        pilot.fly(0.3, lambda t: None)
        texts = link.recent_texts()
        settling = any(word in s for s in texts for word in _SENSORS_SETTLING)
        if link.ack(_ARM) == _ACCEPTED or (texts and texts == before and not settling):
            break
        pilot.fly(1.0, lambda t: None)
    out.refused = "; ".join(texts)
    # 2. level sticks, throttle low, then arm
    low = pilot.sticks(0.0)
    pilot.fly(1.0, lambda t: low)
    link.request_arm()
    pilot.fly(3.0, lambda t: low, until=lambda: link.ack(_ARM) is not None)
    out.armed = link.ack(_ARM) == _ACCEPTED
    if not out.armed:
        out.refused += " | then: " + "; ".join(link.recent_texts())
        return out
    armed_at = time.monotonic()
    z0 = pilot.z()
    # 3. throttle step to 1.2 MOT_THST_HOVER: arming to lift-off
    lifted = pilot.fly(
        8.0, _constant(pilot.sticks(1.2 * hover)), until=lambda: pilot.z() > z0 + 0.02
    )
    out.liftoff = lifted - armed_at if pilot.z() > z0 + 0.02 else math.nan
    pilot.fly(3.0, pilot.hold(0.6))
    # 4. the throttle held at MOT_THST_HOVER, then 1.2 times: the thrust from the climb
    for attr, throttle in (("thrust_hover", hover), ("thrust_above", 1.2 * hover)):
        pilot.fly(3.0, pilot.hold(0.5))
        start = time.monotonic()
        sticks = pilot.sticks(throttle)
        pilot.fly(0.5, _constant(sticks), until=lambda: pilot.z() > 1.1)
        a = _acceleration(pilot.samples, start + 0.15, time.monotonic())
        setattr(out, attr, pilot.mass * (a + pilot.g) / pilot.thrust_max)
    # 5. a pitch-stick step at altitude: the steady lean and its rise time
    pilot.fly(4.0, pilot.hold(0.8))
    stick = 1.0 / 3.0
    from sitl.model.arducopter import lean_angles

    out.lean_command = math.degrees(abs(lean_angles(0.0, stick, pilot.params.angle_max)[1]))
    step = time.monotonic()
    pilot.fly(1.2, pilot.hold(0.8, pitch=stick))
    trace = [(t - step, tilt) for t, _, tilt, _ in pilot.samples if t >= step]
    steady = float(np.mean([a for t, a in trace if t >= 0.8]))
    out.lean = math.degrees(steady)
    out.rise_63 = next((t for t, a in trace if a >= 0.632 * steady), math.nan)
    pilot.fly(2.0, pilot.hold(0.8))
    # 6. the overrides stop: radio failsafe, LAND, descent, disarm
    texts_before = link.status_texts()[0]
    last = time.monotonic()
    modes: list[tuple[float, str]] = []

    def watch() -> bool:
        mode = link.health().mode
        if not modes or modes[-1][1] != mode:
            modes.append((time.monotonic(), mode))
        return not link.health().armed

    disarmed = pilot.fly(30.0, lambda t: None, until=watch)
    n, recent = link.status_texts()
    out.texts = list(recent[-(n - texts_before) :]) if n > texts_before else []
    out.modes = [m for _, m in modes]
    land = next((t for t, m in modes if m == "LAND"), math.nan)
    out.failsafe = land - last
    after = [(t, z, vz) for t, z, _, vz in pilot.samples if t >= land]
    moving = [t for t, z, vz in after if vz < -0.2]
    if moving:
        out.pause = moving[0] - land
        # the steady descent: past the position controller's ramp from rest, above the
        # floor; the median of the true vertical speed (a step the real-time world skipped
        # under load moves a fit of the heights, not the median)
        down = [-vz for t, z, vz in after if moving[0] + 0.5 <= t and z > z0 + 0.1]
        if len(down) > 5:
            out.descent = float(np.median(down))
    touchdown = next((t for t, z, _ in after if z < z0 + 0.01), math.nan)
    out.disarm = disarmed - touchdown if not link.health().armed else math.nan
    echo(f"{bench.name}: {out}")
    return out


def _constant(channels: Sequence[int]) -> Callable[[float], Sequence[int]]:
    return lambda _: channels


_SENSORS_SETTLING = ("EKF", "AHRS", "Gyro", "Accel", "Baro", "gyro", "accel", "Compass")
"""Words of the firmware's refusals while its estimator and sensors settle after boot."""
_ARM = 400  # MAV_CMD_COMPONENT_ARM_DISARM
_ACCEPTED = 0  # MAV_RESULT_ACCEPTED


TOLERANCES = {
    "liftoff": 0.3,  # s
    "thrust_hover": 0.02,  # of thrust_max
    "thrust_above": 0.04,  # of thrust_max: a climb's acceleration read off 0.35 s of poses
    "lean": 0.5,  # deg
    "k_theta": 1.0,  # 1/s
    "failsafe": 0.3,  # s
    "pause": 0.6,  # s
    "descent": 0.08,  # m/s: the firmware's own runs, 0.53-0.57 (docs/firmware-in-the-loop.md)
    "disarm": 1.0,  # s
}
"""How far the simulated vehicle may be from the firmware in each numeric scenario
(docs/firmware-in-the-loop.md); the refusal, the modes and the STATUSTEXT must be equal."""


def differences(model: CrossValidation, firmware: CrossValidation) -> list[str]:
    """Where `model` is further from `firmware` than `TOLERANCES` allow, in words (empty:
    within every tolerance, the words equal)."""
    out = []
    for name, tol in TOLERANCES.items():
        a, b = getattr(model, name), getattr(firmware, name)
        if not abs(a - b) <= tol:  # NaN fails too
            out.append(f"{name}: {a:.3f} vs the firmware's {b:.3f} (tolerance {tol:g})")
    for name in ("refused", "armed", "modes", "texts"):
        if getattr(model, name) != getattr(firmware, name):
            out.append(f"{name}: {getattr(model, name)!r} vs {getattr(firmware, name)!r}")
    return out


def format_table(results: Sequence[CrossValidation]) -> str:
    """The scenarios' numbers side by side (docs/firmware-in-the-loop.md)."""
    rows = [
        ("arming, no RC ever seen", lambda r: r.refused or "-"),
        ("arming, level sticks low", lambda r: "armed" if r.armed else "refused"),
        ("arming to lift-off, s", lambda r: f"{r.liftoff:.2f}"),
        ("thrust / thrust_max at MOT_THST_HOVER", lambda r: f"{r.thrust_hover:.3f}"),
        ("... at 1.2 MOT_THST_HOVER", lambda r: f"{r.thrust_above:.3f}"),
        ("lean for 1/3 pitch stick, deg", lambda r: f"{r.lean:.2f} (target {r.lean_command:.2f})"),
        ("lean step: 63 % after, s", lambda r: f"{r.rise_63:.3f}"),
        ("effective k_theta, 1/s", lambda r: f"{r.k_theta:.1f}"),
        ("overrides stop -> LAND, s", lambda r: f"{r.failsafe:.2f}"),
        ("modes", lambda r: " > ".join(r.modes)),
        ("STATUSTEXT", lambda r: "; ".join(r.texts)),
        ("LAND: pause before descending, s", lambda r: f"{r.pause:.2f}"),
        ("LAND: descent speed, m/s", lambda r: f"{r.descent:.3f}"),
        ("touchdown to disarmed, s", lambda r: f"{r.disarm:.2f}"),
    ]
    lines = ["| scenario | " + " | ".join(r.name for r in results) + " |"]
    lines.append("| --- |" + " --- |" * len(results))
    for label, cell in rows:
        lines.append(f"| {label} | " + " | ".join(cell(r) for r in results) + " |")
    return "\n".join(lines)


def crossval_config(overrides: Sequence[str] = ()) -> Config:
    """The packaged config with the battery's thrust loss off (`sim.battery`): the firmware
    reads SITL's constant battery voltage, so it cannot compensate a drain the world applies
    (the simulated vehicle's MOT_BAT_VOLT scaling does); the scenarios compare the flight
    code, not the battery."""
    from groundstation.config import load_config

    return load_config(None, ["sim.battery.thrust_loss_per_minute=0", *overrides])


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m groundstation.sim.crossval [--firmware PATH]``: the scenarios on the
    simulated vehicle (and on the firmware), the table."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m groundstation.sim.crossval")
    p.add_argument("--firmware", type=Path, default=None, metavar="PATH")
    p.add_argument("--only-firmware", action="store_true")
    args = p.parse_args(argv)
    config = crossval_config()
    results = []
    if not args.only_firmware:
        with PythonBench(config) as bench:
            results.append(fly_scenarios(bench, config))
    if args.firmware is not None:
        firmware = FirmwareBench(config, args.firmware)
        with firmware:
            results.append(fly_scenarios(firmware, config))
        for line in firmware.stats.lines() if firmware.stats is not None else []:
            print(line)
    print(format_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
