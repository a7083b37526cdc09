"""A dry run over the wire for tests: `python -m sitl` as a child on loopback ports.

`WireSim` starts the simulator (vehicles on the floor, QTM emulator), gives the ground
station's config pointed at it, and `inject` writes fault commands to the child's stdin
(sitl.__main__.FaultControl).
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from groundstation.config import Config, load_config, with_overrides
from groundstation.flight.command import _read_endpoints
from groundstation.loop import Tick

__all__ = ["At", "ScriptedConsole", "WireSim"]


class WireSim:
    def __init__(self, overrides: Sequence[str] = (), sitl_args: Sequence[str] = ()) -> None:
        self.overrides = list(overrides)
        self.sitl_args = list(sitl_args)
        self.child: subprocess.Popen | None = None
        self.endpoints: dict[str, int] = {}

    def __enter__(self) -> WireSim:
        cmd = [sys.executable, "-m", "sitl", "--control-stdin", "--qtm-port", "0", *self.sitl_args]
        for o in [
            *self.overrides,
            "vehicles.0.link=udpout:127.0.0.1:0",
            "vehicles.1.link=udpout:127.0.0.1:0",
        ]:
            cmd += ["--set", o]
        self.child = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.endpoints = _read_endpoints(self.child)
        return self

    def config(self, extra: Sequence[str] = ()) -> Config:
        base = load_config(None, self.overrides)
        e = self.endpoints
        return with_overrides(
            base,
            [
                "mocap.source=qualisys",
                f"mocap.qualisys.port={e['qtm']}",
                f"vehicles.0.link=udpout:127.0.0.1:{e['uav1']}",
                f"vehicles.1.link=udpout:127.0.0.1:{e['uav2']}",
                *extra,
            ],
        )

    def inject(self, line: str) -> None:
        assert self.child is not None and self.child.stdin is not None
        self.child.stdin.write(line + "\n")
        self.child.stdin.flush()

    def __exit__(self, *exc: object) -> None:
        if self.child is not None:
            self.child.terminate()
            try:
                self.child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.child.kill()


@dataclass
class At:
    """Calls `action(tick)` once, at the first tick at or after `t` s of flight (from the
    first tick)."""

    t: float
    action: Callable[[Tick], None]
    fired_at: float | None = None
    _t0: float | None = field(default=None, repr=False)

    def __call__(self, tick: Tick) -> None:
        if self._t0 is None:
            self._t0 = tick.t
        if self.fired_at is None and tick.t - self._t0 >= self.t:
            self.fired_at = tick.t
            self.action(tick)


class ScriptedConsole:
    """Stands in for the operator's console: hands the loop `commands` at a flight time."""

    def __init__(self) -> None:
        self.pending: list = []
        self.statuses = 0

    def publish(self, status: object) -> None:
        self.statuses += 1

    def commands(self) -> list:
        out, self.pending = self.pending, []
        return out
