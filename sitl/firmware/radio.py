"""The firmware's radio: its MAVLink between the firmware process and the ground station
passes through the world, as a telemetry radio's does, so the world can cut it.

Each firmware's SERIAL0 is a UDP client of `Radio.port` (loopback); the radio passes every
datagram on, unchanged, to the ground station's ``udpin:`` port from a socket of its own,
and the ground station's answers back to the firmware. Its faults, as the simulated
vehicle's (sitl/wire/mavlink_vehicle.py): `link_up` False, the radio is dead both ways;
`uplink_up` False, the vehicle hears nothing from the ground station while its telemetry
still arrives. Nothing is made up or rewritten: the firmware meets a lost link by its own
timeouts (its RC overrides stop, ArduCopter/radio.cpp ``read_radio``).
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading

__all__ = ["Radio"]

_LOOPBACK = "127.0.0.1"


class Radio:
    """One vehicle's radio (`start`, then `close`): the firmware sends to `port`; the ground
    station listens on `gcs_port` (its ``udpin:`` link). `link_up` and `uplink_up` are read
    per datagram (set from another thread); `passed` and `dropped` count datagrams by
    direction ("up": to the vehicle, "down": to the ground station)."""

    def __init__(self, name: str, gcs_port: int) -> None:
        self.name = name
        self.link_up = True
        self.uplink_up = True
        self._vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_side.bind((_LOOPBACK, 0))
        self._gcs_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._gcs_side.bind((_LOOPBACK, 0))
        self.port = int(self._vehicle_side.getsockname()[1])
        self._gcs = (_LOOPBACK, int(gcs_port))
        self._vehicle: tuple[str, int] | None = None  # the firmware's address, once it spoke
        self.passed = {"up": 0, "down": 0}
        self.dropped = {"up": 0, "down": 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"radio-{name}", daemon=True)

    def start(self) -> Radio:
        self._thread.start()
        return self

    def _run(self) -> None:
        sockets = [self._vehicle_side, self._gcs_side]
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(sockets, [], [], 0.1)
            except (OSError, ValueError):  # closed under us
                return
            for sock in ready:
                with contextlib.suppress(OSError):
                    self._pass(sock)

    def _pass(self, sock: socket.socket) -> None:
        data, addr = sock.recvfrom(65535)
        if sock is self._vehicle_side:
            self._vehicle = addr
            if not self.link_up:
                self.dropped["down"] += 1
                return
            self.passed["down"] += 1
            self._gcs_side.sendto(data, self._gcs)
            return
        if addr != self._gcs or self._vehicle is None:
            return  # not the ground station, or the firmware has not spoken yet
        if not (self.link_up and self.uplink_up):
            self.dropped["up"] += 1
            return
        self.passed["up"] += 1
        self._vehicle_side.sendto(data, self._vehicle)

    def counts(self) -> str:
        """The datagrams passed and dropped, in words."""
        return (
            f"{self.name} radio: {self.passed['down']} datagrams down, {self.passed['up']} up; "
            f"dropped {self.dropped['down']} down, {self.dropped['up']} up"
        )

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for sock in (self._vehicle_side, self._gcs_side):
            sock.close()
