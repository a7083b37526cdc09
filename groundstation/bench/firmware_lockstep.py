"""`groundstation bench --firmware PATH`: the firmware world's cost with two ArduPilot
processes (sitl/world/firmware_world.py): how long each world step takes, how long and how
often the lockstep makes a firmware wait for its reply, the real-time factor, and the
headroom left in each frame at SIM_RATE_HZ (`sim.firmware.rate_hz`). The firmwares sit
disarmed on the floor (their own loops at full rate: the cost of the flight's physics, without
the ground station's); docs/firmware-in-the-loop.md has the same with a flight."""

from __future__ import annotations

import threading
from pathlib import Path

from groundstation.bench.table import Row
from groundstation.config import Config
from sitl.config import WorldConfig

__all__ = ["firmware_rows"]


def firmware_rows(config: Config, binary: Path | None, seconds: float) -> list[Row]:
    """The rows (module docstring) of `seconds` of lockstep with the firmware at `binary`;
    one row saying how to get them without a binary."""
    if binary is None:
        return [("firmware lockstep", "-", "", "skipped: groundstation bench --firmware PATH")]
    from sitl.firmware.json_link import JsonPort
    from sitl.firmware.process import free_udp_port, vehicle_processes
    from sitl.world.firmware_world import FirmwareWorld

    cfg = WorldConfig(
        system=config.system, vehicles=config.vehicles, sim=config.sim, mocap=config.mocap
    )
    world = FirmwareWorld(cfg)
    ports = [JsonPort() for _ in cfg.vehicles]
    mavlink = [free_udp_port() for _ in cfg.vehicles]
    processes = vehicle_processes(cfg, binary, [p.port for p in ports], mavlink)
    try:
        for p in processes:
            p.start()
        stats = world.serve(ports, threading.Event(), duration=seconds)
    finally:
        for p in processes:
            p.close()
        for port in ports:
            port.close()
    frame_us = 1e6 / world.rate
    p50, p99, top = (x * 1e6 for x in stats.compute)
    rtf = stats.world / stats.wall if stats.wall > 0 else float("nan")
    rows: list[Row] = [
        (
            "firmware world step p50",
            f"{p50:.0f}",
            "us",
            f"p99 {p99:.0f} us, max {top / 1e3:.1f} ms; a frame is {frame_us:.0f} us at "
            f"SIM_RATE_HZ {world.rate} ({stats.steps} steps)",
        ),
        (
            "firmware headroom",
            f"{100 * (1 - p50 / frame_us):.0f}",
            "%",
            f"of each frame left after the world's step, p50 (p99: "
            f"{100 * (1 - p99 / frame_us):.0f} %)",
        ),
        ("firmware real-time factor", f"{rtf:.3f}", "", "world s per wall s, both firmwares"),
    ]
    for k, (w50, w99, wmax, share) in enumerate(stats.wait):
        rows.append(
            (
                f"firmware {k + 1} lockstep wait p50",
                f"{w50 * 1e6:.0f}",
                "us",
                f"its frame's arrival to our reply; p99 {w99 * 1e6:.0f} us, max "
                f"{wmax * 1e3:.1f} ms, {100 * share:.1f} % of steps over 1 ms; "
                f"{stats.resent[k]} frames sent again",
            )
        )
    return rows
