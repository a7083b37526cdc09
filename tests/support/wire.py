"""A dry run over the wire for tests: `python -m sitl` as a child on loopback ports.

`WireSim` starts the simulator (vehicles on the floor, QTM emulator) through
`groundstation.sim.sitl_process.SitlProcess`, gives the ground station's config pointed at it,
and `inject` writes fault commands to the child's stdin (sitl.__main__.FaultControl).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from groundstation.config import Config, load_config, load_mission
from groundstation.flight.sequence import fly
from groundstation.logs.read import read_messages
from groundstation.loop import Tick
from groundstation.sim.sitl_process import SitlProcess

__all__ = ["At", "ScriptedConsole", "WireSim"]


class WireSim:
    """`SitlProcess` for tests: the config at `path` (default: the default config) with
    `overrides`, and `endpoints` by name ("uav1", "uav2", "qtm")."""

    def __init__(
        self,
        overrides: Sequence[str] = (),
        sitl_args: Sequence[str] = (),
        path: str | Path | None = None,
    ) -> None:
        self.overrides = list(overrides)
        self.path = path
        self.sitl = SitlProcess(load_config(path, self.overrides), sitl_args)
        self.endpoints: dict[str, int] = {}

    def __enter__(self) -> WireSim:
        ports = self.sitl.start().ports
        self.endpoints = {**ports.vehicles, "qtm": ports.qtm or 0}
        return self

    def config(self, extra: Sequence[str] = ()) -> Config:
        return self.sitl.flight_config(load_config(self.path, self.overrides), extra)

    def inject(self, line: str) -> None:
        self.sitl.inject(line)

    def __exit__(self, *exc: object) -> None:
        self.sitl.close()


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


def log_events(log: Path) -> list[dict]:
    """The /events messages of a log."""
    return [m for topic, _, _, m in read_messages(log, ["/events"])]


def stamp_seconds(msg: dict) -> float:
    """A Foxglove message's timestamp in seconds."""
    ts = msg["timestamp"]
    return ts["sec"] + ts["nsec"] * 1e-9


def fly_wire(
    wire: WireSim,
    tmp_path: Path,
    observers=(),
    console=None,
    duration=45.0,
    extra=(),
    said: list[str] | None = None,
    mission=None,
    allow_unstable=False,
):
    """Fly `mission` (default: the config's) against `wire` (yes; what fly said, its
    console's lines, go to `said` and are shown if no flight happened); (config, result,
    log)."""
    config = wire.config(extra)
    mission = load_mission(config.mission_path()) if mission is None else mission
    log = tmp_path / "flight.mcap"
    said = [] if said is None else said
    result = fly(
        config,
        mission,
        log,
        yes=True,
        console=console,
        echo=said.append,
        max_duration=duration,
        observers=tuple(observers),
        allow_unstable=allow_unstable,
    )
    if result.ticks == 0:
        pytest.fail("no flight:\n" + "\n".join(said))
    # pytest shows these when a test fails: what fly said and the log's events
    print("\n".join(said))
    print("\n".join(f"{stamp_seconds(e):.2f} {e['name']}: {e['message']}" for e in log_events(log)))
    return config, result, log
