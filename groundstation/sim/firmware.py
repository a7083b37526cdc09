"""`groundstation sim --wire --firmware PATH`: ArduPilot's own ArduCopter, one process per
vehicle, on the firmware world of ``python -m sitl --firmware`` (sitl/world/firmware_world.py),
made ready for the unchanged `fly` path.

A fresh firmware has ArduPilot's SITL defaults (copter.parm). Before the flight the ground
station's own ``params --apply`` path (`groundstation.flight.params.apply_config`) sets what
the config describes (`vehicles[k]`, `gcs.sysid`, `preflight.params`), and `set_params` the
parameters of the simulated body in `sim.firmware.params` (frame, no RC receiver, motor PWM
range, no voltage compensation); then level sticks with the throttle low are streamed until
both vehicles' own pre-arm checks pass (their EKF has aligned: a few seconds after boot), so
`fly`'s pre-flight parameter check and arming find the vehicles as a set-up real one.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from groundstation.config import Config
from groundstation.control.actuation import level_channels
from groundstation.flight.arming import RcStreamer
from groundstation.flight.ends import call_quietly, open_links
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.flight.params import apply_config, checked_names, read_params, set_params
from groundstation.pipeline import arducopter_params

__all__ = ["prepare_firmware", "prepare_links"]


def prepare_firmware(
    config: Config, echo: Callable[[str], None] = print, timeout: float = 60.0
) -> bool:
    """`prepare_links` on links opened from `config` (pointed at the firmware), closed after."""
    links = open_links(config, time.monotonic)
    try:
        return prepare_links(config, links, echo, timeout)
    finally:
        for link in links:
            call_quietly(link.release_rc)
            call_quietly(link.close)


def prepare_links(
    config: Config,
    links: Sequence[MavlinkVehicleLink],
    echo: Callable[[str], None] = print,
    timeout: float = 60.0,
    wait_prearm: bool = True,
) -> bool:
    """Set both firmware vehicles' parameters as `config` says and (with `wait_prearm`) wait
    up to `timeout` s, level sticks with the throttle low streaming, until their pre-arm
    checks pass. False (with the reason echoed) when a vehicle does not answer, a parameter
    is not taken or the checks do not pass. Without `wait_prearm` no RC override is sent
    (the vehicles have never seen RC)."""
    for link in links:
        if not link.wait_heartbeat(timeout=20.0):
            echo(f"firmware {link.name}: no heartbeat in 20 s")
            return False
        link.request_streams()
    ks = list(range(len(links)))
    names = [checked_names(v) for v in config.vehicles]
    values = read_params(links, names, timeout=config.preflight.param_timeout)
    said: list[str] = []
    code = apply_config(config, ks, links, values, yes=True, echo=said.append)
    body = [dict(config.sim.firmware.params) for _ in links]
    stored = set_params(links, body, timeout=config.preflight.param_timeout)
    for link, want, got in zip(links, body, stored, strict=True):
        missing = sorted(set(want) - set(got))
        if missing:
            echo(f"firmware {link.name}: no answer to PARAM_SET of {', '.join(missing)}")
            return False
    if code != 0:
        echo("firmware: the config's parameters did not take: " + "; ".join(said[-3:]))
        return False
    for link in links:
        set_lines = [s for s in said if s.startswith(f"{link.name}: set ")]
        echo(
            f"firmware {link.name}: {len(set_lines)} parameters set as the config says, "
            f"{len(config.sim.firmware.params)} for the simulated body"
        )
    if not wait_prearm:
        return True
    low = [level_channels(arducopter_params(v)) for v in config.vehicles]
    streamer = RcStreamer(links, low, time.monotonic)
    start = time.monotonic()
    ready = streamer.run_until(lambda: all(link.prearm_checks_passed() for link in links), timeout)
    if not ready:
        texts = {link.name: link.status_texts()[1][-2:] for link in links}
        echo(f"firmware: pre-arm checks did not pass in {timeout:g} s: {texts}")
        return False
    echo(f"firmware: both vehicles' pre-arm checks pass ({time.monotonic() - start:.1f} s)")
    return True
