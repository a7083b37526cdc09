"""A serial radio for tests: a pty pair whose far end is bridged to a simulated vehicle's UDP
port, at the byte rate of a serial line of the given baud (8N1: 10 bits per byte).

The ground station opens `device` as it would /dev/ttyUSB0 (pymavlink + pyserial at the
configured baud); the bridge thread carries the bytes to and from `python -m sitl`'s UDP
endpoint, as a SiK telemetry radio pair carries them to the vehicle's serial port.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty

__all__ = ["PtyUdpBridge"]


class PtyUdpBridge:
    def __init__(self, udp_port: int, baud: int = 57600, host: str = "127.0.0.1") -> None:
        self.peer = (host, udp_port)
        self.bytes_per_s = baud / 10.0
        self.to_vehicle = 0
        self.to_gcs = 0
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line editing before pyserial configures it
        self.device = os.ttyname(self._slave)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> PtyUdpBridge:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._sock.close()
        os.close(self._master)
        os.close(self._slave)

    def _run(self) -> None:
        up = bytearray()  # GCS -> vehicle, paced at the line rate
        down = bytearray()  # vehicle -> GCS
        budget_up = budget_down = 0.0
        last = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master, self._sock], [], [], 0.002)
            if self._master in ready:
                try:
                    up += os.read(self._master, 4096)
                except OSError:
                    return
            if self._sock in ready:
                data, _ = self._sock.recvfrom(65535)
                down += data
            now = time.monotonic()
            dt, last = now - last, now
            cap = self.bytes_per_s * 0.05  # a radio buffers about 50 ms of line time
            budget_up = min(budget_up + dt * self.bytes_per_s, cap)
            budget_down = min(budget_down + dt * self.bytes_per_s, cap)
            n = min(len(up), int(budget_up))
            if n:
                # one datagram per chunk: the vehicle's parser reassembles the byte stream
                self._sock.sendto(bytes(up[:n]), self.peer)
                del up[:n]
                budget_up -= n
                self.to_vehicle += n
            n = min(len(down), int(budget_down))
            if n:
                written = os.write(self._master, bytes(down[:n]))
                del down[:written]
                budget_down -= written
                self.to_gcs += written
