"""``python -m sitl`` as a child process on loopback, the one way the ground station starts the
wire-level simulator (`groundstation sim --wire`, `groundstation bench`, the wire tests).

The child simulates exactly the caller's config (written to a temporary file), its vehicles
and QTM emulator on free loopback ports, which it reports as the JSON line it prints first
(sitl/__main__.py); `inject` writes fault commands to its stdin (``sitl.__main__.FaultControl``).
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import yaml

from groundstation.config import Config, to_plain, with_overrides

__all__ = ["SitlPorts", "SitlProcess"]

LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class SitlPorts:
    """Where the child listens on loopback: each vehicle's UDP port by name, the QTM
    emulator's TCP port (None with ``--no-qtm``), and each vehicle's link when it is not
    ``udpout:`` to that port (the firmware's: ``udpin:``, it sends to the ground station)."""

    vehicles: Mapping[str, int]
    qtm: int | None
    links: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def from_json(cls, line: str) -> SitlPorts:
        """The ports of ``python -m sitl``'s first stdout line."""
        data = json.loads(line)
        qtm = data["qtm"]
        return cls(
            vehicles={name: int(v["port"]) for name, v in data["vehicles"].items()},
            qtm=None if qtm is None else int(qtm["port"]),
            links={name: v["link"] for name, v in data["vehicles"].items() if "link" in v},
        )


class SitlProcess:
    """``python -m sitl`` simulating `config` (``with SitlProcess(config) as sitl:``).

    sitl_args: more command-line options (``--no-qtm``, ``--signing-key-file F``,
    ``--udp-target H:P``, ...).  timeout: s to wait for the ports line.
    """

    def __init__(self, config: Config, sitl_args: Sequence[str] = (), timeout: float = 30.0):
        self.config = config
        self.sitl_args = list(sitl_args)
        self.timeout = timeout
        self.child: subprocess.Popen[str] | None = None
        self.ports = SitlPorts({}, None)
        self.final_output = ""

    def start(self) -> SitlProcess:
        """Start the child and read its ports (RuntimeError if it fails to start)."""
        loopback = [
            f"vehicles.{k}.link=udpout:{LOOPBACK}:0" for k in range(len(self.config.vehicles))
        ]
        folder = tempfile.mkdtemp(prefix="gs-sitl-")
        try:
            path = Path(folder) / "config.yaml"
            path.write_text(yaml.safe_dump(to_plain(with_overrides(self.config, loopback))))
            cmd = [sys.executable, "-m", "sitl", "--config", str(path), "--control-stdin"]
            cmd += ["--qtm-port", "0", *self.sitl_args]
            self.child = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
                env={**os.environ, "PYTHONPATH": _import_path()},
            )
            self.ports = SitlPorts.from_json(self._first_line())
        except BaseException:
            self.close()
            raise
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        return self

    def _first_line(self) -> str:
        assert self.child is not None and self.child.stdout is not None
        ready = _wait_readable(self.child.stdout, self.timeout)
        line = self.child.stdout.readline() if ready else ""
        if not line.startswith("{"):
            try:  # a child that exited closed its stdout: wait for its status
                code = self.child.wait(timeout=5.0) if not line else self.child.poll()
            except subprocess.TimeoutExpired:
                code = None
            why = f"exited with status {code}" if code is not None else "printed no ports"
            raise RuntimeError(f"python -m sitl {why} (within {self.timeout:g} s)")
        return line

    def flight_config(self, config: Config, extra: Sequence[str] = ()) -> Config:
        """`config` pointed at the child: Qualisys at its QTM emulator, the vehicles' links at
        its vehicles, then the `extra` overrides."""
        at = ["mocap.source=qualisys", f"mocap.qualisys.host={LOOPBACK}"]
        if self.ports.qtm is not None:
            at.append(f"mocap.qualisys.port={self.ports.qtm}")
        for k, v in enumerate(config.vehicles):
            link = f"udpout:{LOOPBACK}:{self.ports.vehicles[v.name]}"
            at.append(f"vehicles.{k}.link={self.ports.links.get(v.name, link)}")
        return with_overrides(config, [*at, *extra])

    def inject(self, line: str) -> None:
        """One fault-control command (``mocap stop``, ``link uav2 down``, ...)."""
        assert self.child is not None and self.child.stdin is not None
        self.child.stdin.write(line + "\n")
        self.child.stdin.flush()

    def close(self) -> None:
        """Stop the child (SIGTERM, then SIGKILL after 10 s); what it printed after its
        endpoints (e.g. the vehicles' counters at exit) stays in `final_output`."""
        child, self.child = self.child, None
        if child is None:
            return
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait(timeout=5)
        if child.stdout is not None:
            with contextlib.suppress(OSError, ValueError):  # what it printed as it stopped
                self.final_output = child.stdout.read()
        for stream in (child.stdin, child.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):  # a pipe to a killed child
                    stream.close()

    def __enter__(self) -> SitlProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _wait_readable(stream: IO[str], timeout: float) -> bool:
    ready, _, _ = select.select([stream], [], [], timeout)
    return bool(ready)


def _import_path() -> str:
    """PYTHONPATH for the child: where this package was imported from, then the caller's."""
    here = str(Path(__file__).resolve().parents[2])
    rest = os.environ.get("PYTHONPATH", "")
    return here + (os.pathsep + rest if rest else "")
