"""Sends the simulated truth as the project's UDP pose stream (format: mocap/udp.py,
docs/mocap.md), with the same injectable faults as the emulated QTM."""

from __future__ import annotations

import heapq
import logging
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from mocap.frames import BodyPose
from mocap.udp import encode_frame
from sitl.wire.qtm_server import NO_FAULTS, MocapFaults, MocapSampler, SampledServer, Truth

__all__ = ["UdpPoseServer"]

LOG = logging.getLogger(__name__)


class UdpPoseServer(SampledServer):
    """A thread sending one pose datagram per frame to `target`.

    Parameters
    ----------
    target: (address, port) of the receiver.
    bodies: body names sent (the receiver's `body_names` values), in order.
    truth: t -> poses (see `sitl.wire.qtm_server.Truth`), called in the sending thread at each
        frame's capture time on `clock`.
    rate_hz: frames per second (numbered from 1; a dropped frame skips its number).
    faults: see `MocapFaults`; replaceable while running via `faults`.
    rng: random generator of the faults (default seeded 0).
    clock: s, paces and stamps the frames (capture_time = clock time of the capture).
    bind: local (address, port) of the sending socket.
    """

    def __init__(
        self,
        target: tuple[str, int],
        bodies: Sequence[str],
        truth: Truth,
        rate_hz: float = 100.0,
        faults: MocapFaults = NO_FAULTS,
        rng: np.random.Generator | None = None,
        clock: Callable[[], float] = time.monotonic,
        bind: tuple[str, int] = ("127.0.0.1", 0),
    ) -> None:
        self.target = target
        self.rate_hz = rate_hz
        self._sampler = MocapSampler(
            bodies, truth, faults, rng if rng is not None else np.random.default_rng(0)
        )
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(bind)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frame_number = 0
        self.frames_sent = 0

    @property
    def address(self) -> tuple[str, int]:
        """The sending socket's (address, port)."""
        return self._sock.getsockname()

    def start(self) -> UdpPoseServer:
        """Start sending in a background thread."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="udp-pose-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._sock.close()

    def __enter__(self) -> UdpPoseServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _encode(self, ts: float, poses: tuple) -> bytes:
        bodies = []
        for name, pose in zip(self._sampler.bodies, poses, strict=True):
            if pose is None:
                bodies.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), False))
            else:
                bodies.append(BodyPose(name, pose[0], pose[1], True))
        return encode_frame(self.frame_number, ts, bodies)

    def _run(self) -> None:
        dt = 1.0 / self.rate_hz
        t0 = self._clock()
        k = 0
        pending: list[tuple[float, int, bytes]] = []  # (send time, frame number, datagram)
        last_send = -math.inf
        while not self._stop.is_set():
            t_next = t0 + (k + 1) * dt
            t_due = min(t_next, pending[0][0]) if pending else t_next
            wait = t_due - self._clock()
            if wait > 0 and self._stop.wait(wait):
                break
            now = self._clock()
            while pending and pending[0][0] <= now:
                _, _, data = heapq.heappop(pending)
                try:
                    self._sock.sendto(data, self.target)
                    self.frames_sent += 1
                except OSError as e:  # receiver not there yet: keep streaming
                    LOG.debug("udp send: %s", e)
            if now < t_next:
                continue
            k += 1
            if now - t_next > 0.5:  # stalled: restart the schedule
                t0, k = now, 0
                continue
            self.frame_number += 1
            ts = t_next
            try:
                poses = self._sampler.sample(ts)
            except Exception:  # a broken truth provider must not kill the server
                LOG.exception("truth provider failed")
                continue
            if poses is None:
                continue
            send_at = max(ts + self._sampler.latency(), last_send)
            last_send = send_at
            heapq.heappush(pending, (send_at, self.frame_number, self._encode(ts, poses)))
