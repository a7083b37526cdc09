"""A program in a real pseudo-terminal, driven like an operator (for the console tests).

`PtySession(argv)` starts `argv` with a pty as its stdin, stdout and stderr, `send` types
keys, `wait_for` reads the screen output until a regular expression appears, `panel` is the
newest complete panel as plain text (ANSI escapes removed). Pointing it at another command
(e.g. ``groundstation sim --wire``) needs no change here.
"""

from __future__ import annotations

import os
import re
import select
import subprocess
import termios
import time
from collections.abc import Mapping, Sequence

from tests.support import REPO

__all__ = ["PtySession", "strip_ansi"]

_ANSI = re.compile(r"\x1b\[[0-9;?]*[ -/]*[@-~]|\x1b[()][0-9A-Za-z]|\x1b[=>78]")


def strip_ansi(text: str) -> str:
    """`text` without CSI / charset escapes and carriage returns."""
    return _ANSI.sub("", text).replace("\r", "")


class PtySession:
    """`argv` running on a fresh pty (the child's controlling tty is not needed for termios)."""

    def __init__(
        self, argv: Sequence[str], env: Mapping[str, str] | None = None, header: str = ""
    ) -> None:
        self.master, self.slave = os.openpty()
        self.tty_before = termios.tcgetattr(self.slave)
        full_env = {**os.environ, "PYTHONPATH": str(REPO), "TERM": "xterm", **(env or {})}
        self.proc = subprocess.Popen(
            list(argv),
            stdin=self.slave,
            stdout=self.slave,
            stderr=self.slave,
            cwd=REPO,
            env=full_env,
            start_new_session=True,
        )
        self.header = header
        self.raw = ""
        self.mark = 0

    def read(self, timeout: float = 0.05) -> str:
        """Read what is available within `timeout` s; return the new text."""
        new = []
        while True:
            ready, _, _ = select.select([self.master], [], [], timeout)
            if not ready:
                break
            try:
                data = os.read(self.master, 65536)
            except OSError:
                break
            if not data:
                break
            new.append(data.decode("utf-8", errors="replace"))
            timeout = 0.0
        text = "".join(new)
        self.raw += text
        return text

    def send(self, keys: str | bytes) -> None:
        """Type `keys`; later `wait_for` calls only look at output that came after this."""
        self.read(0.0)
        self.mark = len(self.raw)
        os.write(self.master, keys.encode() if isinstance(keys, str) else keys)

    def wait_for(self, pattern: str, timeout: float = 15.0) -> re.Match[str]:
        """Read until `pattern` matches the plain text written since the last `send`."""
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while True:
            m = rx.search(strip_ansi(self.raw[self.mark :]))
            if m is not None:
                return m
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.read(0.2)
                m = rx.search(strip_ansi(self.raw[self.mark :]))
                if m is not None:
                    return m
                shown = self.panel(0.0) or self.raw[-2000:]
                raise AssertionError(f"{pattern!r} not on screen; last output:\n{shown}")
            self.read(0.05)

    def panel(self, timeout: float = 15.0) -> str:
        """The newest complete panel (between the last two `header`s) as plain text, reading
        on until one is complete."""
        deadline = time.monotonic() + timeout
        while True:
            parts = strip_ansi(self.raw).split(self.header)
            if len(parts) >= 3:
                return self.header + parts[-2]
            if time.monotonic() > deadline or self.proc.poll() is not None:
                return ""
            self.read(0.05)

    def wait_exit(self, timeout: float = 15.0) -> int:
        """Wait for the child to end, reading its last output; its return code."""
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < deadline:
            self.read(0.05)
        rc = self.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        self.read(0.2)
        return rc

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)
        os.close(self.master)
        os.close(self.slave)
