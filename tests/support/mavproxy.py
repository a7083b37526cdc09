"""MAVProxy (the `interop` extra) as a child process for tests, headless."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

__all__ = ["start_mavproxy"]


def start_mavproxy(master: str, source_system: int, modules: str, cmd: str, basedir: Path):
    """``mavproxy.py --master=MASTER`` without a terminal (``--non-interactive``), MAVLink 2,
    only `modules` loaded, `cmd` run once connected, its state and logs in `basedir`; stdout
    and stderr together, text (read them with ``communicate`` after ``terminate``)."""
    args = [sys.executable, "-m", "MAVProxy.mavproxy"]
    args += [f"--master={master}", f"--source-system={source_system}", "--mav20"]
    args += ["--non-interactive", f"--default-modules={modules}", f"--cmd={cmd}"]
    args += [f"--state-basedir={basedir}"]
    return subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=basedir,
    )
