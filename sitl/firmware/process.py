"""One ArduCopter SITL process (ArduPilot's own firmware, built with ``./waf configure --board
sitl && ./waf copter``): its command line, its working directory, its end.

Each process runs in a fresh temporary directory (it writes its parameters to
``eeprom.bin`` and its DataFlash logs to ``logs/`` there), in its own process group, with
``--speedup 1`` (wall-clock time), its MAVLink on SERIAL0 as a UDP client of the ground
station's ``udpin:`` port, its other serial ports off, and its JSON physics interface
(``--model JSON``) sent to the world's port. ArduPilot's SITL default parameters
(``Tools/autotest/default_params/copter.parm``) are loaded with ``--defaults``. The firmware
does not always exit on SIGTERM (seen here), so `close` kills the whole group with SIGKILL.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from sitl.config import WorldConfig

__all__ = [
    "FirmwareError",
    "FirmwareProcess",
    "free_udp_port",
    "sitl_defaults",
    "vehicle_processes",
]

HOME = (59.35, 18.07)
"""lat, lon (deg) of the simulated arena's origin (the firmware's home; any place will do)."""


class FirmwareError(RuntimeError):
    """The firmware cannot be started: the message says why (path, defaults, exit status)."""


def sitl_defaults(binary: Path) -> Path | None:
    """ArduPilot's SITL copter defaults beside `binary`: ``params/copter.parm`` one level up
    (a packaged build), or ``Tools/autotest/default_params/copter.parm`` of the ArduPilot
    checkout a ``build/sitl/bin/arducopter`` was built in; None if neither exists."""
    here = Path(binary).resolve().parent
    for candidate in (
        here.parent / "params" / "copter.parm",
        here.parents[2] / "Tools" / "autotest" / "default_params" / "copter.parm"
        if len(here.parents) > 2
        else None,
    ):
        if candidate is not None and candidate.is_file():
            return candidate
    return None


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on `host` free at the time of asking."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class FirmwareProcess:
    """``arducopter`` as a child process (``with FirmwareProcess(...) as fw:``).

    binary: the firmware's path.  sysid: its MAV_SYSID (``--sysid``).  mavlink_port: the UDP
    port on 127.0.0.1 the ground station listens on (its link ``udpin:127.0.0.1:PORT``).
    json_port: the world's UDP port for the JSON physics interface.  defaults: a parameter
    file (default: `sitl_defaults` of the binary; FirmwareError when there is none).
    rate_hz: SIM_RATE_HZ (``--rate``; None: the firmware's 1200 Hz).  home: lat, lon (deg),
    altitude AMSL (m), heading (deg).  params: parameters the firmware boots with on top of
    the defaults (written as ``boot.parm`` in its working directory, the last of
    ``--defaults``' comma-separated files), e.g. SIM_RC_FAIL 1 so that it never sees the
    simulator's own RC receiver.  extra_args: more of the firmware's options.
    """

    def __init__(
        self,
        binary: Path,
        sysid: int,
        mavlink_port: int,
        json_port: int,
        defaults: Path | None = None,
        rate_hz: int | None = None,
        home: tuple[float, float, float, float] = (*HOME, 0.0, 0.0),
        extra_args: Sequence[str] = (),
        params: Mapping[str, float] | None = None,
    ) -> None:
        self.binary = Path(binary)
        self.sysid = sysid
        self.mavlink_port = mavlink_port
        self.json_port = json_port
        self.defaults = defaults
        self.rate_hz = rate_hz
        self.home = home
        self.extra_args = list(extra_args)
        self.params = dict(params or {})
        self.workdir: Path | None = None
        self.child: subprocess.Popen[bytes] | None = None
        self.output = ""  # what the firmware printed, read at `close`

    def command(self) -> list[str]:
        """The firmware's command line."""
        defaults = self.defaults or sitl_defaults(self.binary)
        if defaults is None:
            raise FirmwareError(
                f"{self.binary}: no copter.parm beside it (ArduPilot's "
                "Tools/autotest/default_params/copter.parm): name one"
            )
        cmd = [str(self.binary), "--model", "JSON:127.0.0.1", "--speedup", "1"]
        files = [str(defaults)]
        if self.params and self.workdir is not None:
            files.append(str(self.workdir / "boot.parm"))
        cmd += ["--sysid", str(self.sysid), "--defaults", ",".join(files)]
        cmd += ["--home", ",".join(f"{x:g}" for x in self.home)]
        cmd += ["--serial0", f"udpclient:127.0.0.1:{self.mavlink_port}"]
        cmd += ["--serial1", "none", "--serial2", "none"]
        cmd += ["--sim-port-out", str(self.json_port), "--rc-in-port", str(free_udp_port())]
        if self.rate_hz is not None:
            cmd += ["--rate", str(int(self.rate_hz))]
        return cmd + self.extra_args

    def start(self) -> FirmwareProcess:
        """Start the firmware in a fresh working directory (FirmwareError if it cannot)."""
        if not os.access(self.binary, os.X_OK) or not self.binary.is_file():
            raise FirmwareError(f"{self.binary}: not an executable file")
        self.workdir = Path(tempfile.mkdtemp(prefix=f"gs-arducopter-{self.sysid}-"))
        if self.params:
            lines = [f"{name} {value:.9g}\n" for name, value in self.params.items()]
            (self.workdir / "boot.parm").write_text("".join(lines))
        try:
            cmd = self.command()
        except FirmwareError:
            self.close()
            raise
        log = open(self.workdir / "firmware.out", "wb")  # noqa: SIM115 - the child writes it
        try:
            self.child = subprocess.Popen(
                cmd,
                cwd=self.workdir,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group: `close` kills all of it
            )
        except OSError as exc:
            self.close()
            raise FirmwareError(f"{self.binary}: cannot start ({exc.strerror})") from None
        finally:
            log.close()
        return self

    def exit_status(self) -> int | None:
        """The exit status, None while it runs."""
        return None if self.child is None else self.child.poll()

    def close(self) -> None:
        """Kill the firmware's process group (SIGKILL: it may ignore SIGTERM), keep what it
        printed in `output`, remove its working directory."""
        child, self.child = self.child, None
        if child is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(child.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.wait(timeout=10)
        if self.workdir is not None:
            with contextlib.suppress(OSError):
                self.output = (self.workdir / "firmware.out").read_text(errors="replace")
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None

    def __enter__(self) -> FirmwareProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def vehicle_processes(
    cfg: WorldConfig,
    binary: Path,
    json_ports: Sequence[int],
    mavlink_ports: Sequence[int],
    defaults: Path | None = None,
) -> list[FirmwareProcess]:
    """One firmware per configured vehicle (not started): `vehicles[k].sysid`, its JSON
    physics on json_ports[k], its MAVLink to the ground station's mavlink_ports[k], the
    physics rate `sim.firmware.rate_hz`, home at `sim.firmware.home` and the field's
    elevation, booted with `sim.firmware.params` on top of `defaults`."""
    fw = cfg.sim.firmware
    home = (fw.home[0], fw.home[1], cfg.sim.field_elevation, 0.0)
    return [
        FirmwareProcess(
            binary,
            v.sysid,
            mavlink_ports[k],
            json_ports[k],
            defaults=defaults,
            rate_hz=fw.rate_hz,
            home=home,
            params=fw.params,  # from boot: no RC receiver ever seen, the body's frame
        )
        for k, v in enumerate(cfg.vehicles)
    ]
