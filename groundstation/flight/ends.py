"""The flight's ends as the loop sees them: the mocap source on the wire and the link sink."""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.config import Config
from groundstation.control.actuation import release_channels
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.signals import RcCommand
from mocap.frames import BodyPose, PoseFrame

_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


class FlightSource:
    """The flight's mocap source as the loop sees it: the newest frame each tick; when none
    arrives within `timeout`, a frame with every body lost (stamped now), so the loop keeps
    ticking and the supervisor sees the mocap go stale."""

    def __init__(
        self,
        source: Any,
        clock: Callable[[], float],
        timeout: float,
        body_names: Sequence[str] = ("bar", "uav1", "uav2"),
    ) -> None:
        self.source = source
        self.clock = clock
        self.timeout = timeout
        self.body_names = tuple(body_names)
        self.stop = threading.Event()
        self.frames_received = 0
        self.empty_ticks = 0
        self._last: PoseFrame | None = None

    def frames(self) -> Iterator[PoseFrame]:
        while not self.stop.is_set():
            frame = self.source.poll(self.timeout)
            if frame is not None:
                self.frames_received += 1
                self._last = frame
                yield frame
                continue
            self.empty_ticks += 1
            last = self._last
            yield PoseFrame(
                frame_number=last.frame_number if last else -1,
                capture_time=last.capture_time if last else -math.inf,
                receive_time=self.clock(),
                bodies=tuple(BodyPose(n, _NAN3, _NAN4, False) for n in self.body_names),
            )

    def close(self) -> None:
        self.stop.set()
        self.source.close()


def open_source(config: Config, clock: Callable[[], float]) -> Any:
    """The configured mocap source (qualisys or udp), stamping frames with `clock`."""
    m = config.mocap
    names = dict(m.bodies)
    if m.source == "qualisys":
        from mocap.qualisys import QualisysSource

        return QualisysSource(m.qualisys.host, m.qualisys.port, body_names=names, clock=clock)
    if m.source == "udp":
        from mocap.udp import UdpPoseSource

        return UdpPoseSource(
            (m.udp.bind, m.udp.port),
            allowed_sources=m.udp.allowed_sources,
            body_names=names,
            clock=clock,
        )
    raise ValueError(f"mocap.source {m.source!r} cannot fly (use qualisys or udp)")


def open_links(config: Config, clock: Callable[[], float]) -> list[MavlinkVehicleLink]:
    """Both vehicles' links; when one cannot open, the ones already open are closed."""
    key = Path(config.gcs.signing_key_file) if config.gcs.signing_key_file else None
    links: list[MavlinkVehicleLink] = []
    try:
        for v in config.vehicles:
            links.append(
                MavlinkVehicleLink(
                    v.link,
                    v.sysid,
                    gcs_sysid=config.gcs.sysid,
                    baud=v.baud,
                    signing_key_file=key,
                    clock=clock,
                    name=v.name,
                )
            )
    except BaseException:
        for link in links:
            call_quietly(link.close)
        raise
    return links


class LinkSink:
    """Sends each tick's overrides on both links, drains their telemetry, keeps heartbeats."""

    def __init__(self, links: Sequence[MavlinkVehicleLink]) -> None:
        self.links = list(links)

    def send(self, commands: Sequence[RcCommand]) -> None:
        release = tuple(release_channels())
        for link, cmd in zip(self.links, commands, strict=True):
            if cmd.channels == release:
                link.release_rc()  # on purpose: the supervisor landed or killed
            else:
                link.send_rc(cmd.channels)
        self.service()

    def service(self) -> None:
        for link in self.links:
            link.poll()
            link.send_heartbeat_if_due()


def call_quietly(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
    try:
        fn(*args, **kwargs)
    except Exception as exc:
        print(f"warning: {getattr(fn, '__name__', fn)}: {exc}", file=sys.stderr)
