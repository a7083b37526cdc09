"""The flight's ends as the loop sees them: the mocap source on the wire and the link sink."""

from __future__ import annotations

import math
import select
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.config import Config
from groundstation.control.actuation import release_channels
from groundstation.flight.forward import Forwarder, ForwardSpec
from groundstation.flight.links import MavlinkVehicleLink
from groundstation.signals import RcCommand
from mocap.frames import BodyPose, PoseFrame
from mocap.plausibility import PlausibilityGate, PlausibilityLimits

_NAN3 = np.full(3, np.nan)
_NAN4 = np.full(4, np.nan)


class FlightSource:
    """The flight's mocap source as the loop sees it.

    A tick is driven only by a frame that passes the plausibility gate (`gate`, see
    mocap/plausibility.py) or by the timer: when no such frame arrives within `timeout` s of
    the last tick, a frame with every body lost (stamped now), so the loop keeps ticking and
    the supervisor sees the mocap go stale. Datagrams that are dropped drive nothing. Ticks
    are also capped by a token bucket at `max_rate` Hz (burst `burst`): a sender faster than
    the configured rate (or a flood of plausible forgeries) cannot multiply the RC overrides;
    a frame over the cap is counted (`rate_limited`) and skipped. Every counter is in
    `health()` (the log's ``/mocap/health``).
    """

    def __init__(
        self,
        source: Any,
        clock: Callable[[], float],
        timeout: float,
        body_names: Sequence[str] = ("bar", "uav1", "uav2"),
        gate: PlausibilityGate | None = None,
        max_rate: float = math.inf,
        burst: float = 3.0,
    ) -> None:
        self.source = source
        self.clock = clock
        self.timeout = timeout
        self.body_names = tuple(body_names)
        self.gate = gate
        self.max_rate = max_rate
        self.burst = burst
        self.stop = threading.Event()
        self.frames_received = 0
        self.empty_ticks = 0
        self.bad_frames = 0
        self.rate_limited = 0
        self.source_gate: PlausibilityGate | None = None  # the source's own, if it gates
        self._last: PoseFrame | None = None
        self._tokens = burst
        self._token_time = -math.inf

    def _token(self, now: float) -> bool:
        self._tokens = min(self.burst, self._tokens + (now - self._token_time) * self.max_rate)
        self._token_time = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def frames(self) -> Iterator[PoseFrame]:
        clock, gate = self.clock, self.gate
        deadline = clock() + self.timeout
        while not self.stop.is_set():
            wait = deadline - clock()
            frame = self.source.poll(wait) if wait > 0.0 else None
            if frame is not None:
                if gate is not None:
                    frame = gate.check(frame)
                    if frame is None:
                        self.bad_frames += 1
                        continue
                if not self._token(clock()):
                    self.rate_limited += 1
                    continue
                self.frames_received += 1
                self._last = frame
                yield frame
                deadline = clock() + self.timeout
                continue
            now = clock()
            if now < deadline:
                continue  # only dropped datagrams arrived: no tick
            deadline = now + self.timeout
            if not self._token(now):
                continue
            self.empty_ticks += 1
            last = self._last
            yield PoseFrame(
                frame_number=last.frame_number if last else -1,
                capture_time=last.capture_time if last else -math.inf,
                receive_time=now,
                bodies=tuple(BodyPose(n, _NAN3, _NAN4, False) for n in self.body_names),
            )

    def health(self) -> dict[str, Any]:
        """Every counter of the mocap path: the source's, the gate's and the ticks'."""
        stats = getattr(self.source, "stats", None)
        gate = self.gate if self.gate is not None else self.source_gate
        out: dict[str, Any] = {
            "frames": self.frames_received,
            "timer_ticks": self.empty_ticks,
            "bad_frames": self.bad_frames,
            "rate_limited": self.rate_limited,
            "gate": dict(gate.counts) if gate is not None else {},
        }
        if stats is not None:
            out["source"] = {
                k: (dict(v) if isinstance(v, dict) else v)
                for k, v in vars(stats).items()
                if isinstance(v, int | float | dict)
            }
        return out

    def close(self) -> None:
        self.stop.set()
        self.source.close()


class MocapHealthRecorder:
    """A tick observer writing `FlightSource.health()` to ``/mocap/health`` every `period` s."""

    def __init__(self, source: FlightSource, recorder: Any, period: float = 0.5) -> None:
        self.source = source
        self.recorder = recorder
        self.period = period
        self._next = -math.inf

    def __call__(self, tick: Any) -> None:
        if tick.t >= self._next:
            self._next = tick.t + self.period
            self.write(tick.t)

    def write(self, t: float) -> None:
        self.recorder.write_json(
            "/mocap/health", t, self.source.health(), "groundstation.MocapHealth"
        )


def flight_source(config: Config, raw_source: Any, clock: Callable[[], float]) -> FlightSource:
    """The flight's `FlightSource`: ticks capped at `mocap.rate`; frames through the
    plausibility gate (the source's own when it has one, else `plausibility_gate`)."""
    m = config.mocap
    own = getattr(raw_source, "gate", None)
    gate = plausibility_gate(config) if own is None else None
    source = FlightSource(raw_source, clock, 2.5 / m.rate, gate=gate, max_rate=m.rate)
    source.source_gate = own
    return source


def plausibility_gate(config: Config) -> PlausibilityGate:
    """The flight's gate: the arena is the geofence grown by `mocap.plausibility.arena_margin`,
    the motion bounds are `mocap.plausibility`'s."""
    fence, pl = config.supervisor, config.mocap.plausibility
    return PlausibilityGate(
        PlausibilityLimits(
            arena_min=tuple(v - pl.arena_margin for v in fence.geofence_min),  # type: ignore[arg-type]
            arena_max=tuple(v + pl.arena_margin for v in fence.geofence_max),  # type: ignore[arg-type]
            max_speed=pl.max_speed,
            max_acceleration=pl.max_acceleration,
            slack=pl.slack,
            max_capture_lead=pl.max_capture_lead,
            max_capture_jump=pl.max_capture_jump,
            reacquire_after=pl.reacquire_after,
            confirm_frames=pl.confirm_frames,
        ),
        ("bar", "uav1", "uav2"),
    )


def open_source(config: Config, clock: Callable[[], float]) -> Any:
    """The configured mocap source (qualisys or udp), stamping frames with `clock`. The UDP
    source checks plausibility itself, before a frame counts as the stream's (its `gate`)."""
    m = config.mocap
    names = dict(m.bodies)
    if m.source == "qualisys":
        from mocap.qualisys import QualisysSource

        return QualisysSource(m.qualisys.host, m.qualisys.port, body_names=names, clock=clock)
    if m.source == "udp":
        from mocap.udp import UdpPoseSource

        gate = plausibility_gate(config)
        source = UdpPoseSource(
            (m.udp.bind, m.udp.port),
            allowed_sources=m.udp.allowed_sources,
            body_names=names,
            clock=clock,
            max_frame_rate=2.0 * m.rate,
            max_time_jump=m.plausibility.max_capture_jump,
            gate=gate.check,
        )
        source.gate = gate  # type: ignore[attr-defined]
        return source
    raise ValueError(f"mocap.source {m.source!r} cannot fly (use qualisys or udp)")


def open_links(
    config: Config,
    clock: Callable[[], float],
    forwards: Sequence[ForwardSpec] = (),
    forward_allow: Sequence[str] = (),
) -> list[MavlinkVehicleLink]:
    """Both vehicles' links, each with its `forwards` to second stations (what they send
    filtered, `forward_allow` let through: groundstation/flight/forward.py); when one cannot
    open, the ones already open are closed."""
    key = Path(config.gcs.signing_key_file) if config.gcs.signing_key_file else None
    links: list[MavlinkVehicleLink] = []
    try:
        for v in config.vehicles:
            link = MavlinkVehicleLink(
                v.link,
                v.sysid,
                gcs_sysid=config.gcs.sysid,
                baud=v.baud,
                signing_key_file=key,
                clock=clock,
                name=v.name,
            )
            links.append(link)
            mine = [f for f in forwards if f.vehicle == v.name]
            if mine:
                link.attach_forwarder(Forwarder(mine, link.pass_on, forward_allow))
    except BaseException:
        for link in links:
            call_quietly(link.close)
        raise
    return links


class LinkSink:
    """Sends each tick's overrides on both links, drains their telemetry, keeps heartbeats.

    One poll(2) over every link's transport and every forward's port tells which have
    something queued; only those are drained (a link without a file descriptor is always
    polled, its forwards with it).
    """

    def __init__(self, links: Sequence[MavlinkVehicleLink]) -> None:
        self.links = list(links)
        self._release = release_channels()
        self._poller = select.poll()
        self._by_fd: dict[int, Callable[[int], None]] = {}
        self._no_fd: list[MavlinkVehicleLink] = []
        for link in self.links:
            fd = link.fileno()
            if fd is None:
                self._no_fd.append(link)
                continue
            self._by_fd[fd] = _drain_link(link)
            forwarder = link.forwarder()
            if forwarder is not None:
                self._by_fd.update(dict.fromkeys(forwarder.fds(), forwarder.drain))
        for fd in self._by_fd:
            self._poller.register(fd, select.POLLIN)

    def send(self, commands: Sequence[RcCommand]) -> None:
        release = self._release
        for link, cmd in zip(self.links, commands, strict=True):
            if cmd.channels == release:
                link.release_rc()  # on purpose: the supervisor landed or killed
            else:
                link.send_rc(cmd.channels)
        self.service()

    def service(self) -> None:
        for fd, _ in self._poller.poll(0):
            self._by_fd[fd](fd)
        for link in self._no_fd:
            link.poll()
        for link in self.links:
            link.send_heartbeat_if_due()


def _drain_link(link: MavlinkVehicleLink) -> Callable[[int], None]:
    """`link.drain` as the sink calls a readable descriptor's reader (with the descriptor)."""
    return lambda _fd: link.drain()


def call_quietly(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
    try:
        fn(*args, **kwargs)
    except Exception as exc:
        print(f"warning: {getattr(fn, '__name__', fn)}: {exc}", file=sys.stderr)
