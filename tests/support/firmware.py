"""ArduPilot's own ArduCopter SITL for tests: the binary comes from the environment variable
ARDUPILOT_ARDUCOPTER (`.ci/run` sets it where the binary exists); without it the tests
skip saying why. Every process started here is killed (its whole process group) when its
context ends, whatever the test did."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from sitl.firmware.json_link import JsonPort, sensor_json
from sitl.firmware.process import FirmwareProcess, free_udp_port

__all__ = ["RestingPeer", "arducopter_binary", "firmware_processes", "resting_firmware"]

ENV = "ARDUPILOT_ARDUCOPTER"


def arducopter_binary() -> Path:
    """The firmware binary named by ARDUPILOT_ARDUCOPTER, or skip the test saying why."""
    text = os.environ.get(ENV, "")
    if not text:
        pytest.skip(
            f"{ENV} is not set: it names ArduPilot's arducopter SITL binary "
            "(./waf configure --board sitl && ./waf copter)"
        )
    path = Path(text)
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.skip(f"{ENV}={text}: not an executable file")
    return path


class RestingPeer:
    """A JSON physics peer for tests that only need the firmware's parameters: a vehicle at
    rest, level, facing north, 0.1 m above home (specific force -g along body z), stepped at
    the firmware's rate. Runs in a thread until `stop`."""

    def __init__(self) -> None:
        self.port = JsonPort()
        self.steps = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        import select

        t = 0.0
        while not self._stop.is_set():
            ready, _, _ = select.select([self.port], [], [], 0.1)
            frame = self.port.receive() if ready else None
            if frame is None:
                continue
            t += 1.0 / frame.rate
            self.steps += 1
            self.port.reply(
                sensor_json(t, (0, 0, 0), (0, 0, -9.80665), (0, 0, -0.1), (0, 0, 0), (1, 0, 0, 0))
            )

    def start(self) -> RestingPeer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.port.close()


@contextmanager
def resting_firmware(sysid: int = 1) -> Iterator[tuple[FirmwareProcess, str]]:
    """One firmware with ArduPilot's SITL defaults on a `RestingPeer`; yields the process and
    the ground station's link to it (``udpin:127.0.0.1:PORT``)."""
    binary = arducopter_binary()
    peer = RestingPeer().start()
    port = free_udp_port()
    fw = FirmwareProcess(binary, sysid, port, peer.port.port)
    try:
        fw.start()
        yield fw, f"udpin:127.0.0.1:{port}"
    finally:
        fw.close()
        peer.stop()


def firmware_processes() -> list[int]:
    """The pids of firmware processes started here that are still alive (their working
    directory is one of `FirmwareProcess`'s, ``gs-arducopter-*``)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cwd = os.readlink(entry / "cwd")
        except OSError:
            continue
        if Path(cwd).name.startswith("gs-arducopter-"):
            out.append(int(entry.name))
    return out
