"""`python -m sitl` never outlives the program that started it: when that program dies (a
killed ground station, a test killed at its timeout) the simulator stops within a second,
whether its fault control reads stdin or not; and the test session itself fails on any
process a test leaves behind (tests/conftest.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support import REPO

pytestmark = pytest.mark.xdist_group("wire")

_PARENT = """
import subprocess, sys
args = [sys.executable, "-m", "sitl", "--qtm-port", "0"] + sys.argv[2:]
for k in (0, 1):
    args += ["--set", f"vehicles.{k}.link=udpout:127.0.0.1:0"]
stdin = subprocess.PIPE if sys.argv[1] == "pipe" else subprocess.DEVNULL
child = subprocess.Popen(args, stdin=stdin, stdout=subprocess.PIPE, text=True)
print(child.pid, child.stdout.readline().startswith("{"), flush=True)
if sys.argv[1] == "close":
    child.stdin.close()
sys.stdin.read()  # until killed
"""


def _parent(stdin: str, extra: list[str]) -> tuple[subprocess.Popen[str], int, str]:
    """A parent process that started `python -m sitl` (`_PARENT`): it, the simulator's pid
    and whether the simulator printed its endpoints ("True")."""
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT, stdin, *extra],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        cwd=REPO,
    )
    assert parent.stdout is not None
    pid, started = parent.stdout.readline().split()
    return parent, int(pid), started


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


@pytest.mark.parametrize(
    "stdin, extra",
    [("pipe", ["--control-stdin"]), ("devnull", []), ("pipe", [])],
    ids=["control-stdin", "no-stdin", "stdin-unread"],
)
def test_the_simulator_stops_when_its_parent_is_killed(stdin: str, extra: list[str]) -> None:
    parent, pid, started = _parent(stdin, extra)
    try:
        assert started == "True" and _running(pid)
        parent.kill()  # SIGKILL: no cleanup of its own
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while _running(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(pid), "python -m sitl outlived its parent"
    finally:
        if _running(pid):
            os.kill(pid, signal.SIGKILL)
        for stream in (parent.stdin, parent.stdout):
            if stream is not None:
                stream.close()


def test_the_simulator_stops_when_its_control_stdin_closes() -> None:
    """With --control-stdin, the end of stdin is the end of the run (its controller left)."""
    parent, pid, _ = _parent("close", ["--control-stdin"])
    try:
        deadline = time.monotonic() + 5.0
        while _running(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(pid)
    finally:
        if _running(pid):
            os.kill(pid, signal.SIGKILL)
        parent.kill()
        parent.wait(timeout=10)
        for stream in (parent.stdin, parent.stdout):
            if stream is not None:
                stream.close()


_LEAKS = """
import subprocess

def test_leaves_a_process_behind():
    subprocess.Popen(["sleep", "120"])
"""


@pytest.mark.parametrize("workers", [[], ["-n", "2"]], ids=["serial", "xdist"])
def test_a_session_fails_on_a_process_a_test_left_behind(
    tmp_path: Path, workers: list[str]
) -> None:
    """The session-end check (tests/conftest.py) in a pytest run of its own, with and
    without xdist workers: a test that leaves `sleep 120` running passes, the session fails
    naming the process, and the process is gone."""
    (tmp_path / "test_leaks.py").write_text(_LEAKS)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("GS_TEST_", "PYTEST_"))}
    argv = ["-q", "-p", "no:cacheprovider", "-p", "tests.conftest", *workers]
    r = subprocess.run(
        [sys.executable, "-m", "pytest", *argv, "--rootdir", str(tmp_path), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        env={**env, "PYTHONPATH": str(REPO)},
    )
    assert r.returncode == 1 and "1 passed" in r.stdout, (r.stdout, r.stderr)
    assert "processes left behind by the tests (killed now):" in r.stdout
    line = next(ln for ln in r.stdout.splitlines() if ln.endswith("sleep 120"))
    assert not _running(int(line.split()[0]))
