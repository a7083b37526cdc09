"""`groundstation bench`: the links to ``python -m sitl``'s simulated ArduCopters, and the
link work per tick for both vehicles (2 x send_rc + 2 x poll), plain, signed and forwarding
each vehicle's telemetry to a second station (`groundstation.flight.forward`), and the
forward's relay per message."""

from __future__ import annotations

import socket
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.bench.table import Aim, Row
from groundstation.config import Config
from groundstation.flight.forward import Forwarder, ForwardSpec
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.sim.sitl_process import LOOPBACK, SitlPorts, SitlProcess

__all__ = [
    "attach_stations",
    "link_rows",
    "link_tick_cost",
    "relay_cost",
    "sitl_links",
    "station_port",
]

_SIGNING_KEY = bytes(range(7, 39))


def sitl_links(config: Config, ports: SitlPorts, key_file: Path | None = None) -> list[Any]:
    """Both vehicles' links to the child's ArduCopters (monotonic clock; MAVLink 2 signing
    with `key_file`), each heard and asked for its telemetry streams."""
    links = [
        MavlinkVehicleLink(
            f"udpout:{LOOPBACK}:{ports.vehicles[v.name]}",
            v.sysid,
            gcs_sysid=config.gcs.sysid,
            signing_key_file=key_file,
            clock=time.monotonic,
            name=v.name,
        )
        for v in config.vehicles
    ]
    for link in links:
        if not link.wait_heartbeat(10.0):
            raise RuntimeError(f"{link.name}: no heartbeat from the simulated vehicle in 10 s")
        link.request_streams()
    return links


def station_port(stack: ExitStack) -> int:
    """A second station's UDP port on loopback (it receives, never reads: the forwards' cost
    is the ground station's alone); closed with `stack`."""
    sock = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
    sock.bind(("127.0.0.1", 0))
    return int(sock.getsockname()[1])


def attach_stations(links: list[Any], stack: ExitStack) -> None:
    """Each link forwarded (`Forwarder`, ``udpout:``) to its own `station_port`."""
    for link in links:
        spec = ForwardSpec(link.name, "udpout", LOOPBACK, station_port(stack))
        link.attach_forwarder(Forwarder([spec], link.pass_on))


def link_tick_cost(
    config: Config,
    ticks: int = 1000,
    rate_hz: float | None = 100.0,
    signed: bool = False,
    forward: bool = False,
) -> dict[str, float]:
    """us per tick of the link work for both vehicles (`LinkSink.send`: 2 x send_rc of the
    flight's 18 channels + 2 x poll, heartbeats when due) against two simulated ArduCopters in
    a child process streaming what the links request, over `ticks` ticks at `rate_hz` (None:
    back to back); `forward`: each link also relays to a second station on loopback (its port
    polled too). Returns p50_us, p90_us, p99_us, max_us, mean_us, messages_received."""
    with tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp, ExitStack() as stations:
        key_file = None
        if signed:
            key_file = Path(tmp) / "signing.key"
            key_file.write_bytes(_SIGNING_KEY)
        args = ["--no-qtm", "--freeze"] + (
            ["--signing-key-file", str(key_file)] if key_file else []
        )
        with SitlProcess(config, args) as sitl:
            links = sitl_links(config, sitl.ports, key_file)
            if forward:
                attach_stations(links, stations)
            try:
                costs = _send_ticks(links, ticks, rate_hz)
                received = sum(link.health().packets_received for link in links)
            finally:
                for link in links:
                    link.release_rc()
                    link.close()
    us = costs * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "mean_us": float(us.mean()),
        "messages_received": float(received),
    }


def relay_cost(messages: int = 20000) -> float:
    """us per message of `Forwarder.relay` (one ATTITUDE, as received, to one station on
    loopback): what forwarding adds for each message a vehicle sends."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = bytearray(vehicle.attitude_encode(0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(vehicle))
    with ExitStack() as stack:
        fwd = Forwarder([ForwardSpec("uav1", "udpout", LOOPBACK, station_port(stack))], print)
        try:
            relay = fwd.relay
            t0 = time.perf_counter()
            for _ in range(messages):
                relay(buf)
            dt = time.perf_counter() - t0
        finally:
            fwd.close()
    return dt / messages * 1e6


def _send_ticks(links: list[Any], ticks: int, rate_hz: float | None) -> np.ndarray:
    """s of each of `ticks` `LinkSink.send`s of a hover override, paced at `rate_hz`."""
    from groundstation.flight.ends import LinkSink
    from groundstation.signals import RcCommand

    channels = (1500, 1500, 1400, 1500) + (65535,) * 4 + (0,) * 10
    commands = [RcCommand(0.0, link.name, channels) for link in links]
    sink = LinkSink(links)
    costs = np.empty(ticks)
    clock = time.perf_counter
    next_t = clock()
    for k in range(ticks):
        t0 = clock()
        sink.send(commands)
        costs[k] = clock() - t0
        if rate_hz is not None:
            next_t += 1.0 / rate_hz
            time.sleep(max(next_t - clock(), 0.0))
    return costs


def link_rows(config: Config, ticks: int, aims: list[Aim]) -> list[Row]:
    """The link work per tick at 100 Hz, plain, signed and forwarding (its aim appended to
    `aims`), and the forward's relay per message."""
    rows = []
    plain: dict[str, float] = {}
    for signed in (False, True):
        c = link_tick_cost(config, ticks=ticks, rate_hz=100.0, signed=signed)
        plain = plain or c
        if not signed:
            aims.append(Aim("link work per tick p50, both vehicles", c["p50_us"], "us", "<", 60))
        rows.append(
            (
                f"link work per tick{', signed' if signed else ''}: p50 / p99",
                f"{c['p50_us']:.0f} / {c['p99_us']:.0f}",
                "us",
                "both vehicles: 2 x send_rc + 2 x poll at 100 Hz"
                + (" with MAVLink 2 signing" if signed else "")
                + " (aim: < 60 us)",
            )
        )
    c = link_tick_cost(config, ticks=ticks, rate_hz=100.0, forward=True)
    rows.append(
        (
            "link work per tick, forwarding: p50 / p99 / mean",
            f"{c['p50_us']:.0f} / {c['p99_us']:.0f} / {c['mean_us']:.1f}",
            "us",
            "as the plain row, each vehicle also relayed to a second station on loopback "
            f"(plain mean {plain['mean_us']:.1f} us)",
        )
    )
    rows.append(
        (
            "forward relay per message",
            f"{relay_cost():.2f}",
            "us",
            "Forwarder.relay: one message as received to one station (loopback sendto)",
        )
    )
    return rows
