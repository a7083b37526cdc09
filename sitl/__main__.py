"""``python -m sitl [--config F] [--set k=v ...]``: the wire-level simulator in real time.

Starts the elastic-cable world on the floor (disarmed, cables slack), one simulated
ArduCopter per configured vehicle on UDP (vehicle k at the host:port of its ``udpout:``
link, by default 127.0.0.1:14560+k) and the emulated QTM server, prints the endpoints and
runs until interrupted (or for --duration seconds).

The first line on stdout is the endpoints as one JSON object, for programs that start the
simulator (port 0 asks for a free port, so they must read it)::

    {"vehicles": {"uav1": {"sysid": 1, "host": "127.0.0.1", "port": 14561}, "uav2": {...}},
     "qtm": {"host": "127.0.0.1", "port": 22223, "rate_hz": 100.0} | null,
     "udp": {"target": "HOST:PORT", "rate_hz": 100.0} | null,
     "gcs_sysid": 255, "signing": false, "step": 0.002}

The same endpoints follow in words, one per line, then the fault-control replies and, at the
end, the pacing statistics.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from sitl.config import ConfigError, WorldConfig, apply_overrides, load_world_config, load_yaml
from sitl.model.arducopter_vehicle import simulated_vehicle
from sitl.paths import default_config_path, resolve_config_path
from sitl.protocol.signing import read_signing_key
from sitl.wire.mavlink_vehicle import SimArduCopter
from sitl.world.realtime import RealtimeWorld, vehicle_bind

__all__ = ["PILOT_MODES", "main", "watch_parent"]

PILOT_MODES = ("STABILIZE", "LAND")
"""The modes a ``mode NAME MODE`` switch may select (the ones the simulated firmware flies)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sitl", description=__doc__.splitlines()[0])
    p.add_argument("--config", type=str, default=None, help="setup YAML (default: paper)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V")
    p.add_argument(
        "--rc-override-time",
        type=float,
        default=None,
        help="RC_OVERRIDE_TIME, s (default: the vehicle parameter, 3 s)",
    )
    p.add_argument("--signing-key-file", type=Path, default=None, help="require signing")
    p.add_argument("--qtm-port", type=int, default=None, help="default: mocap.qualisys.port")
    p.add_argument("--no-qtm", action="store_true", help="do not serve the emulated QTM")
    p.add_argument(
        "--udp-target",
        default=None,
        metavar="HOST:PORT",
        help="also send the UDP pose stream (docs/mocap.md) to this address",
    )
    p.add_argument("--duration", type=float, default=None, help="stop after this many s")
    p.add_argument(
        "--freeze",
        action="store_true",
        help="do not step the world (it stays at rest on the floor): serve the vehicles and "
        "the mocap only, to measure a ground station's own cost (groundstation bench)",
    )
    p.add_argument(
        "--control-stdin",
        action="store_true",
        help="read fault-injection commands from stdin (see `FaultControl`)",
    )
    p.add_argument(
        "--firmware",
        type=Path,
        default=None,
        metavar="PATH",
        help="fly ArduPilot's own arducopter SITL binary at PATH (one process per vehicle) on "
        "the world's 6-DoF bodies instead of the simulated vehicles (sitl/firmware/)",
    )
    p.add_argument(
        "--firmware-defaults",
        type=Path,
        default=None,
        metavar="F",
        help="with --firmware: its default parameter file (default: ArduPilot's copter.parm "
        "beside the binary)",
    )
    return p


class Kickable(Protocol):
    """A world that takes impulse disturbances (`RealtimeWorld`, `FirmwareWorld`)."""

    def kick(self, body: str, impulse: Sequence[float]) -> None: ...


class RadioSwitch(Protocol):
    """A vehicle's radio the fault controls cut (`SimArduCopter`; the firmware's
    `sitl.firmware.radio.Radio`)."""

    name: str
    link_up: bool
    uplink_up: bool


class FaultControl:
    """Fault injection for dry runs and tests, one command per line on stdin:

    ``mocap stop`` / ``mocap start`` (the QTM stream stops sending frames / resumes);
    ``body NAME lost SECONDS`` (the mocap loses one body for a while);
    ``link NAME down`` / ``link NAME up`` (a vehicle's radio dies: it hears and sends
    nothing, and flies on its own failsafes);
    ``link NAME uplink down`` / ``link NAME uplink up`` (only the ground station's side dies:
    the vehicle hears nothing, its telemetry still arrives);
    ``mode NAME MODE`` (a safety pilot flips the vehicle's mode switch: STABILIZE or LAND);
    ``battery NAME VOLTS SECONDS`` (the vehicle's pack reads VOLTS for SECONDS, a sag);
    ``impulse BODY JX JY JZ`` (an impulse in N s, world frame, on bar, uav1 or uav2: a
    mission's disturbance, `RealtimeWorld.kick`).

    radios: the radios the ``link`` commands cut (default: the simulated vehicles'; the
    firmware's vehicles have only their radio, `sitl.firmware.radio.Radio`).
    """

    def __init__(
        self,
        vehicles: Sequence[SimArduCopter],
        clock=None,
        world: Kickable | None = None,
        radios: Sequence[RadioSwitch] | None = None,
    ) -> None:
        import time

        self.world = world
        self.vehicles = {v.name: v for v in vehicles}
        self.radios: dict[str, RadioSwitch] = {
            r.name: r for r in (vehicles if radios is None else radios)
        }
        self.clock = clock or time.monotonic
        self.lost_until: dict[str, float] = {}
        self.servers: list = []  # the mocap servers (QTM, UDP) whose faults we switch
        self._saved_faults: list = []

    def body_lost(self, name: str) -> bool:
        return self.clock() < self.lost_until.get(name, -1.0)

    def handle(self, line: str) -> str:
        words = line.split()
        if words[:2] == ["mocap", "stop"] and self.servers:
            from sitl.wire.qtm_server import MocapFaults

            self._saved_faults = [s.faults for s in self.servers]
            for s in self.servers:
                s.faults = MocapFaults(frame_drop=1.0)
            return "mocap stopped"
        if words[:2] == ["mocap", "start"] and self.servers:
            for s, f in zip(self.servers, self._saved_faults, strict=False):
                s.faults = f
            return "mocap started"
        if len(words) == 4 and words[0] == "body" and words[2] == "lost":
            self.lost_until[words[1]] = self.clock() + float(words[3])
            return f"body {words[1]} lost for {float(words[3]):g} s"
        if len(words) == 3 and words[0] == "link" and words[1] in self.radios:
            self.radios[words[1]].link_up = words[2] != "down"
            return f"link {words[1]} {'up' if self.radios[words[1]].link_up else 'down'}"
        if words[:1] == ["link"] and words[2:3] == ["uplink"] and len(words) == 4:
            radio = self.radios.get(words[1])
            if radio is not None and words[3] in ("up", "down"):
                radio.uplink_up = words[3] == "up"
                return f"link {words[1]} uplink {words[3]}"
        if len(words) == 3 and words[0] == "mode" and words[1] in self.vehicles:
            if words[2] not in PILOT_MODES:
                return f"mode {words[2]!r}: the simulated vehicle flies {', '.join(PILOT_MODES)}"
            self.vehicles[words[1]].pilot_mode(words[2])
            return f"{words[1]} mode switch to {words[2]}"
        if len(words) == 4 and words[0] == "battery" and words[1] in self.vehicles:
            try:
                volts, seconds = float(words[2]), float(words[3])
            except ValueError:
                volts = seconds = math.nan
            if not (math.isfinite(volts) and volts >= 0 and math.isfinite(seconds)):
                return "battery NAME VOLTS SECONDS: VOLTS >= 0 and SECONDS finite"
            self.vehicles[words[1]].battery_sag(volts, seconds)
            return f"battery {words[1]} reads {volts:g} V for {seconds:g} s"
        if len(words) == 5 and words[0] == "impulse" and self.world is not None:
            try:
                self.world.kick(words[1], [float(w) for w in words[2:]])
            except ValueError as exc:
                return str(exc)
            return f"impulse on {words[1]}: ({', '.join(words[2:])}) N s"
        return f"unknown command: {line.strip()!r}"

    def serve(self, stream, stop: threading.Event) -> None:
        """Handle each line of `stream` until it ends; its end stops the simulator (the
        program that controls it has closed its end, or is gone)."""
        for line in stream:
            if stop.is_set():
                return
            if line.strip():
                print(f"control: {self.handle(line)}", flush=True)
        stop.set()
        _say("control: stdin closed: stopping")


def watch_parent(parent: int, stop: threading.Event, period: float = 0.25) -> None:
    """Stop the simulator once the process that started it (pid `parent`) is gone, so a
    simulator never outlives the ground station or test that started it: its parent pid
    then changes (to init's or a subreaper's). (Polled: Linux's PR_SET_PDEATHSIG would fire
    when the parent's starting thread ends, even while the parent still runs.)"""
    while not stop.wait(period):
        if os.getppid() != parent:
            stop.set()
            _say(f"parent {parent} gone: stopping")
            return


def _say(line: str) -> None:
    """Print a line if anyone still reads stdout (a gone parent took its pipe along)."""
    try:
        print(line, flush=True)
    except (BrokenPipeError, ValueError):  # ValueError: stdout already closed
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _gcs_section(path: Path, overrides: Sequence[str]) -> str | None:
    """gcs.signing_key_file of the setup file (outside the world sections). The vehicles'
    SYSID_MYGCS is their own parameter (sim.vehicles[k].params, firmware default 255)."""
    gcs = apply_overrides(load_yaml(path), overrides).get("gcs") or {}
    return gcs.get("signing_key_file")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the simulator; returns the exit status."""
    parent = os.getppid()
    args = _parser().parse_args(argv)
    path = resolve_config_path(args.config) if args.config else default_config_path()
    try:
        cfg = load_world_config(path, args.overrides)
        key_name = _gcs_section(path, args.overrides)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    if args.firmware is not None:
        return _run_firmware(args, cfg)
    key_file = args.signing_key_file or (Path(key_name) if key_name else None)
    key = None
    vehicles: list[SimArduCopter] = []
    try:
        if key_file is not None:
            key = read_signing_key(key_file)
        for k, vc in enumerate(cfg.vehicles, start=1):
            true_vehicle = simulated_vehicle(cfg, k - 1)
            vehicles.append(
                SimArduCopter(
                    vc.sysid,
                    vehicle_bind(vc, k),
                    params=true_vehicle.params,
                    rc_override_time=args.rc_override_time,
                    receiver=true_vehicle.receiver,
                    thrust_max=true_vehicle.thrust_max,
                    field_elevation=cfg.sim.field_elevation,
                    signing_key=key,
                    name=vc.name,
                )
            )
    except (OSError, ValueError) as exc:
        print(f"cannot start the vehicles: {exc}", file=sys.stderr)
        for v in vehicles:
            v.close()
        return 1
    world = RealtimeWorld(cfg, vehicles)
    control = FaultControl(vehicles, world=world)
    try:
        qtm, udp = _mocap_servers(args, cfg, world.truth, control)
    except OSError as exc:
        print(f"cannot serve QTM: {exc}", file=sys.stderr)
        for v in vehicles:
            v.close()
        return 1
    print(
        json.dumps(
            _endpoints(vehicles, qtm, args.udp_target, cfg, vehicles[0].gcs_sysid, key, world)
        )
    )
    signing = " (signing required)" if key is not None else ""
    for v in vehicles:
        host, port = v.address
        rc = "receiver" if v.firmware.receiver is not None else "no receiver"
        print(
            f"{v.name}: sysid {v.sysid} MAVLink2 udp {host}:{port}"
            f" (GCS: udpout:{host}:{port}, sysid {v.gcs_sysid}), {rc}{signing}"
        )
    if qtm is not None:
        print(f"qtm: tcp {qtm.host}:{qtm.port} at {qtm.rate_hz:g} Hz")
    if udp is not None:
        print(f"udp pose stream: to {args.udp_target} at {cfg.mocap.rate:g} Hz")
    frozen = ", frozen" if args.freeze else ""
    print(
        f"world: elastic cables, on the floor{frozen}, step {world.step_size * 1e3:g} ms",
        flush=True,
    )
    stop = threading.Event()
    threading.Thread(target=watch_parent, args=(parent, stop), daemon=True).start()
    if qtm is not None:
        control.servers.append(qtm)
    if args.control_stdin:
        threading.Thread(target=control.serve, args=(sys.stdin, stop), daemon=True).start()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        stats = world.run(stop, args.duration, frozen=args.freeze)
    finally:
        _stop(qtm, udp, *vehicles)
    lag_ms = stats.worst_lag * 1e3
    _say(f"stopped: {stats.steps} steps, {stats.skipped} skipped, worst lag {lag_ms:.1f} ms")
    for vehicle in vehicles:  # what each vehicle received and rejected (tests read this)
        counts = vars(vehicle.counters()).items()
        _say(f"{vehicle.name}: {', '.join(f'{k} {n}' for k, n in counts)}")
    return 0


def _mocap_servers(
    args: argparse.Namespace,
    cfg: WorldConfig,
    world_truth: Callable[[float], Mapping[str, Any]],
    control: FaultControl,
) -> tuple[Any, Any]:
    """The emulated QTM server (unless --no-qtm) and the UDP pose sender (with --udp-target)
    of the world's truth, the bodies `control` says are lost left out; started. OSError when
    the QTM port cannot be served."""
    names = dict(cfg.mocap.bodies)

    def truth(t: float) -> dict:
        return {
            names[k]: pose
            for k, pose in world_truth(t).items()
            if k in names and not control.body_lost(k)
        }

    bodies = [names[k] for k in ("bar", "uav1", "uav2")]
    udp = None
    if args.udp_target:
        from sitl.wire.udp_server import UdpPoseServer

        host, _, port_text = args.udp_target.rpartition(":")
        udp = UdpPoseServer((host, int(port_text)), bodies, truth, rate_hz=cfg.mocap.rate)
        udp.start()
        control.servers.append(udp)
    qtm = None
    if not args.no_qtm:
        from sitl.wire.qtm_server import QtmServer

        port = cfg.mocap.qualisys.port if args.qtm_port is None else args.qtm_port
        qtm = QtmServer(
            bodies, truth, host=cfg.mocap.qualisys.host, port=port, rate_hz=cfg.mocap.rate
        )
        try:
            qtm.start()
        except OSError:
            if udp is not None:
                udp.stop()
            raise
    return qtm, udp


def _stop(*parts: Any) -> None:
    """Stop the servers (`stop`) and close the rest (`close`), skipping the Nones."""
    for part in parts:
        if part is not None:
            (part.stop if hasattr(part, "stop") else part.close)()


def _run_firmware(args: argparse.Namespace, cfg: WorldConfig) -> int:
    """``--firmware PATH``: one ArduPilot arducopter process per vehicle (sysid from the
    config, its MAVLink through the world's radio, `sitl.firmware.radio.Radio`, to a free
    loopback port the ground station listens on with ``udpin:``), the firmware world
    (sitl/world/firmware_world.py) serving both JSON interfaces in lockstep, the QTM emulator
    (and UDP pose stream) of the same world; the ``link`` fault controls cut the radios."""
    from sitl.firmware.json_link import JsonPort
    from sitl.firmware.process import FirmwareError, free_udp_port, vehicle_processes
    from sitl.firmware.radio import Radio
    from sitl.world.firmware_world import FirmwareWorld

    world = FirmwareWorld(cfg)
    ports = [JsonPort() for _ in cfg.vehicles]
    links = [free_udp_port() for _ in cfg.vehicles]
    radios = [Radio(v.name, links[k]) for k, v in enumerate(cfg.vehicles)]
    processes = vehicle_processes(
        cfg,
        args.firmware,
        [p.port for p in ports],
        [r.port for r in radios],
        defaults=args.firmware_defaults,
    )
    control = FaultControl([], world=world, radios=radios)
    qtm = udp = None
    stop = threading.Event()
    try:
        for r in radios:
            r.start()
        for p in processes:
            p.start()
        qtm, udp = _mocap_servers(args, cfg, world.truth, control)
        endpoints = {
            "vehicles": {
                v.name: {
                    "sysid": v.sysid,
                    "host": "127.0.0.1",
                    "port": links[k],
                    "link": f"udpin:127.0.0.1:{links[k]}",
                }
                for k, v in enumerate(cfg.vehicles)
            },
            "qtm": None
            if qtm is None
            else {"host": qtm.host, "port": qtm.port, "rate_hz": qtm.rate_hz},
            "udp": None
            if args.udp_target is None
            else {"target": args.udp_target, "rate_hz": cfg.mocap.rate},
            "gcs_sysid": 255,
            "signing": False,
            "step": world.frame,
            "firmware": str(args.firmware),
        }
        print(json.dumps(endpoints))
        for k, v in enumerate(cfg.vehicles):
            print(
                f"{v.name}: ArduCopter firmware {args.firmware}, sysid {v.sysid}, MAVLink through "
                f"the world's radio to udp 127.0.0.1:{links[k]} (GCS: udpin:127.0.0.1:{links[k]})"
            )
        if qtm is not None:
            print(f"qtm: tcp {qtm.host}:{qtm.port} at {qtm.rate_hz:g} Hz")
        print(
            f"world: elastic cables, 6-DoF vehicles, on the floor, {world.rate} Hz lockstep "
            f"({world.substeps} steps of {world.frame / world.substeps * 1e3:g} ms)",
            flush=True,
        )
        if args.control_stdin:
            threading.Thread(target=control.serve, args=(sys.stdin, stop), daemon=True).start()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())

        def alive() -> bool:
            return all(p.exit_status() is None for p in processes)

        stats = world.serve(ports, stop, args.duration, alive=alive)
        exited = [(v.name, p.exit_status()) for v, p in zip(cfg.vehicles, processes, strict=True)]
    except (FirmwareError, OSError) as exc:
        print(f"cannot start the firmware world: {exc}", file=sys.stderr)
        return 1
    finally:
        _stop(qtm, udp, *processes, *ports, *radios)
    for line in stats.lines():
        print(line)
    for r in radios:
        print(r.counts())
    for (name, status), p in zip(exited, processes, strict=True):
        if status is not None:
            tail = " | ".join(p.output.strip().splitlines()[-3:])
            print(f"{name}: the firmware exited with status {status}: {tail}", flush=True)
    return 0 if all(status is None for _, status in exited) else 1


def _endpoints(
    vehicles: Sequence[SimArduCopter],
    qtm: Any,
    udp_target: str | None,
    cfg: WorldConfig,
    gcs_sysid: int,
    key: bytes | None,
    world: RealtimeWorld,
) -> dict[str, Any]:
    """The JSON endpoints line (see the module docstring)."""
    return {
        "vehicles": {
            v.name: {"sysid": v.sysid, "host": v.address[0], "port": v.address[1]} for v in vehicles
        },
        "qtm": None
        if qtm is None
        else {"host": qtm.host, "port": qtm.port, "rate_hz": qtm.rate_hz},
        "udp": None if udp_target is None else {"target": udp_target, "rate_hz": cfg.mocap.rate},
        "gcs_sysid": gcs_sysid,
        "signing": key is not None,
        "step": world.step_size,
    }


if __name__ == "__main__":
    sys.exit(main())
