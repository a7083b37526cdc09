"""A flight the vehicles refused to arm: its log says why, in the vehicles' own words.

No loop ran, so the log holds what a replay needs to know the flight (the config and the
mission) and ``/events``: each vehicle's STATUSTEXT lines as they arrived (the firmware's
refusal, e.g. "Arm: ..." / "PreArm: ...", AP_Arming.cpp ``check_failed``), then the ground
station's own line ("arming failed: ..."). The vehicles' lines are echoed as the console's
events; the ground station's was echoed where it was found.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from groundstation.config import Config, Mission
from groundstation.console.panel import VehicleEvents, format_event
from groundstation.flight.failsafe import Event
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.pipeline import record_setup, recorder_for

__all__ = ["record_refusal"]


def record_refusal(
    config: Config,
    mission: Mission,
    log_path: Path,
    links: Sequence[MavlinkVehicleLink],
    t: float,
    reason: str,
    echo: Callable[[str], None],
) -> list[Event]:
    """Write the refused flight's log at `log_path` (time t s, the flight's clock): the
    config, the mission, each vehicle's STATUSTEXTs and mode, then `reason` (an error event
    "arm"); returns the events written. The vehicles' lines are echoed."""
    news = VehicleEvents()
    for link in links:
        link.poll()  # what arrived since the refusal was found
        news.update(t, link.name, link.health().mode, link.status_texts())
    said = list(news.events)
    for e in said:
        echo(format_event(e))
    events = [*said, Event(t, "error", "arm", reason)]
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with recorder_for(config, log_path) as recorder:
        record_setup(recorder, t, config, mission)
        for e in events:
            recorder.write_event(e.t, e.level, e.state, e.reason)
    return events
