"""Fixtures shared by several test modules (helpers that are not fixtures: tests/support/),
and the session's check that no test leaves a process behind."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import time
from pathlib import Path

import pytest

from groundstation.config import Config, Mission, load_config, load_mission

#: Every process a test starts carries this in its environment (subprocess and
#: multiprocessing children inherit it): the pid of the pytest process that owns it.
SESSION_MARK = "GS_TEST_SESSION"
#: Where xdist workers leave their reports of leftover processes for the controller.
LEFTOVERS_DIR = "GS_TEST_LEFTOVERS"


@pytest.fixture(scope="session")
def paper() -> tuple[Config, Mission]:
    """The shipped paper experiment: its config (configs/paper_experiment.yaml) and mission."""
    config = load_config(None, [])
    return config, load_mission(config.mission_path())


def _distributes(config: pytest.Config) -> bool:
    """Whether this is an xdist controller (it runs no test; its workers do)."""
    return not hasattr(config, "workerinput") and bool(config.getoption("numprocesses", None))


def pytest_configure(config: pytest.Config) -> None:
    if not _distributes(config):  # a controller's mark would be its workers'
        os.environ[SESSION_MARK] = str(os.getpid())
    if not hasattr(config, "workerinput"):
        os.environ[LEFTOVERS_DIR] = tempfile.mkdtemp(prefix="gs-leftovers-")


_ENDS_WITH_PARENT = "multiprocessing.resource_tracker"


def _marked_processes(mark: str) -> list[tuple[int, str]]:
    """(pid, command line) of every live process but this one whose environment carries
    `SESSION_MARK` = `mark` (Linux /proc; elsewhere none are found)."""
    needle = f"{SESSION_MARK}={mark}".encode()
    found = []
    for entry in Path("/proc").glob("[0-9]*"):
        pid = int(entry.name)
        if pid == os.getpid():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError):  # gone meanwhile, or not ours to read
            continue
        if state in ("Z", "X"):  # an exited child not yet reaped runs no more
            continue
        if _ENDS_WITH_PARENT in cmdline:  # multiprocessing's: it reads a pipe from its
            continue  # parent (this worker) and ends when the worker does
        found.append((pid, cmdline.strip()))
    return found


def _leftovers(wait: float = 10.0) -> list[tuple[int, str]]:
    """This session's processes still running `wait` s after its end (those that are
    stopping get that long); each is then killed, so none outlives the report."""
    mark = str(os.getpid())
    deadline = time.monotonic() + wait
    while (left := _marked_processes(mark)) and time.monotonic() < deadline:
        time.sleep(0.2)
    for pid, _ in left:
        with contextlib.suppress(OSError):  # it ended meanwhile
            os.kill(pid, signal.SIGKILL)
    return left


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the run when a test left a process behind (each worker checks its own; the
    controller reports theirs and its own)."""
    config = session.config
    folder = Path(os.environ.get(LEFTOVERS_DIR, ""))
    left = [f"{pid} {cmd}" for pid, cmd in _leftovers()]
    if hasattr(config, "workerinput"):  # an xdist worker: the controller reports
        if left and folder.is_dir():
            (folder / f"{os.getpid()}.txt").write_text("\n".join(left) + "\n")
        return
    if folder.is_dir():
        for report in sorted(folder.glob("*.txt")):
            left += report.read_text().splitlines()
        shutil.rmtree(folder, ignore_errors=True)
    if not left:
        return
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    text = "processes left behind by the tests (killed now):\n" + "\n".join(left)
    if reporter is not None:
        reporter.write_line(text, red=True)
    else:
        print(text)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
