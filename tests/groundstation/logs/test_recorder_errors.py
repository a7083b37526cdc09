"""A write error cannot end the run that records: the recorder stops recording, keeps what is
on disk readable (a clean prefix of the log it would have written) and says when and why.

The errors are real ones where the system gives them (/dev/full's ENOSPC, a file-size limit's
EFBIG in a child process, a removed folder) and a file object that fails like a dying disk
(ENOSPC, EIO) where it does not; in every writer mode.
"""

from __future__ import annotations

import errno
import io
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from groundstation.logs.info import log_info
from groundstation.logs.read import is_complete, read_config
from groundstation.logs.recorder import Recorder
from mocap.mcap_source import iter_raw
from tests.support import REPO
from tests.support import recorder_synth as syn

TICKS = 1000  # 10 s of the synthetic flight, about 0.8 MB
WRITERS = [
    {"writer": "inline"},
    {"writer": "thread"},
    {"writer": "process"},
    {"writer": "process", "threaded": True},
]


class _FailingFile(io.BufferedWriter):
    """A log file whose disk fails (`error`, an errno) once `limit` bytes were written."""

    def __init__(self, path: Path, limit: int, error: int) -> None:
        super().__init__(io.FileIO(path, "wb"))
        self.limit, self.error, self.written = limit, error, 0

    def write(self, data: Any) -> int:
        if self.written + len(data) > self.limit:
            raise OSError(self.error, os.strerror(self.error))
        self.written += len(data)
        return super().write(data)


def _messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    return [(m.topic, m.log_time, m.publish_time, m.data) for m in iter_raw(path)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[str, int, int, bytes]]:
    """What an unfailing recorder writes of the synthetic flight (every writer: the same)."""
    return _messages(syn.write_log(tmp_path_factory.mktemp("ref") / "ref.mcap", TICKS))


@pytest.mark.parametrize("error", [errno.ENOSPC, errno.EIO])
@pytest.mark.parametrize("kwargs", WRITERS, ids=lambda k: "-".join(map(str, k.values())))
def test_a_failing_disk_stops_the_recording_not_the_run(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    reference: list,
    error: int,
    kwargs: dict,
) -> None:
    """The disk fails 300 kB into the log (about 3.8 s): every later call returns as usual,
    `stopped` says when and why, and the file holds a clean prefix of the full log that
    `info` reads (what was flushed before the error: at most `flush_period` is lost)."""
    path = tmp_path / "failing.mcap"
    real_open = Path.open

    def open_failing(self: Path, mode: str = "r", *args: Any, **kw: Any) -> Any:
        if self == path and mode == "wb":
            return _FailingFile(self, 300_000, error)
        return real_open(self, mode, *args, **kw)

    monkeypatch.setattr(Path, "open", open_failing)
    rec = Recorder(path, **kwargs)
    for k in range(TICKS):
        syn.write_tick(rec, k)
    rec.close()
    stopped = rec.stopped
    assert stopped is not None
    assert stopped.reason == f"{errno.errorcode[error]}: {os.strerror(error)}"
    got = _messages(path)
    assert got == reference[: len(got)]  # in order, nothing altered
    last = max(m[1] for m in got) * 1e-9
    # the failing write is the flush after the last one on disk: a flush period later
    assert 2.0 < stopped.t < 6.0 and stopped.t - 1.3 <= last <= stopped.t, (stopped, last)
    assert not is_complete(path) and read_config(path) == syn.CONFIG
    text = log_info(path)
    assert "recovered: writer did not finish" in text
    assert stopped.describe().startswith(f"recording stopped at {stopped.t:.2f} s (")


@pytest.mark.parametrize("kwargs", WRITERS, ids=lambda k: "-".join(map(str, k.values())))
def test_a_full_device_from_the_first_byte(kwargs: dict) -> None:
    """/dev/full: ENOSPC at the first flush (the first tick's); nothing raises."""
    rec = Recorder("/dev/full", **kwargs)
    for k in range(50):
        syn.write_tick(rec, k)
    rec.close()
    assert rec.stopped is not None and rec.stopped.t < 0.05
    assert rec.stopped.reason == "ENOSPC: No space left on device"


@pytest.mark.parametrize("kwargs", WRITERS, ids=lambda k: "-".join(map(str, k.values())))
def test_a_log_that_cannot_be_created(tmp_path: Path, kwargs: dict) -> None:
    """A folder that is a file: the recorder records nothing and says why; nothing raises."""
    (tmp_path / "file").write_text("")
    rec = Recorder(tmp_path / "file" / "log.mcap", **kwargs)
    syn.write_tick(rec, 0)
    rec.close()
    assert rec.stopped is not None and rec.stopped.reason.startswith(("ENOTDIR", "EEXIST"))


@pytest.mark.parametrize("kwargs", WRITERS[::2], ids=lambda k: "-".join(map(str, k.values())))
def test_a_removed_folder_stops_the_recording(tmp_path: Path, kwargs: dict) -> None:
    """The log's folder removed while it is written (an unmounted stick, a cleaner): the
    writes themselves still succeed on Linux, into a file nobody can read; the recorder
    notices at its next flush and stops."""
    folder = tmp_path / "logs"
    rec = Recorder(folder / "log.mcap", **kwargs)
    for k in range(200):
        syn.write_tick(rec, k)
    shutil.rmtree(folder)
    for k in range(200, 600):
        syn.write_tick(rec, k)
    rec.close()
    assert rec.stopped is not None
    assert rec.stopped.reason == "ENOENT: the log file was removed from disk"
    assert 2.0 <= rec.stopped.t <= 3.5, rec.stopped


def _limited(limit: int) -> Any:
    def setup() -> None:  # in the child, before exec: as a full disk or a stick's limit would
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return setup


_CHILD = """
import sys
from pathlib import Path
from tests.support import recorder_synth as syn
from groundstation.logs.recorder import Recorder
rec = Recorder(Path(sys.argv[1]), writer=sys.argv[2])
for k in range(1000):
    syn.write_tick(rec, k)
rec.close()
print(rec.stopped.t, rec.stopped.reason)
"""


@pytest.mark.parametrize("writer", ["inline", "process"])
def test_a_file_size_limit_stops_the_recording_in_a_child(
    tmp_path: Path, reference: list, writer: str
) -> None:
    """RLIMIT_FSIZE of 300 kB in a child process (SIGXFSZ ignored: the write fails with
    EFBIG): the child writes on to its end and exits 0; its log reads as a clean prefix."""
    path = tmp_path / "limited.mcap"
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path), writer],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        preexec_fn=_limited(300_000),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    t, reason = r.stdout.split(" ", 1)
    assert reason.strip() == "EFBIG: File too large" and 2.0 < float(t) < 6.0
    assert path.stat().st_size <= 300_000
    got = _messages(path)
    assert got == reference[: len(got)] and max(m[1] for m in got) * 1e-9 > float(t) - 1.3


_SIM_CHILD = """
import resource, sys
from groundstation.cli import main
from groundstation.config import load_config, load_mission
from groundstation.sim.rigid import run_simulation
config = load_config()
run_simulation(config, load_mission(config.mission_path()), duration=0.05)  # kernels cached
limit = int(sys.argv[2])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))  # SIGXFSZ as it is: main's to handle
sys.exit(main(["sim", "--duration", "30", "--log", sys.argv[1]]))
"""


def test_sim_whose_log_hits_a_file_size_limit_ends_normally(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`groundstation sim` with a 1.5 MB file-size limit (the log reaches it about 13 s in):
    the simulation runs its 30 s, prints its summary, says when and why the recording
    stopped, and the `log:` line; exit 0. `info` and `replay` read that log."""
    from groundstation.cli import main

    log = tmp_path / "limited.mcap"
    r = subprocess.run(
        [sys.executable, "-c", _SIM_CHILD, str(log), "1500000"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:])
    lines = r.stdout.splitlines()
    assert lines[1].startswith("phase") and "simulated 30.0 s" in r.stdout
    stopped = [ln for ln in lines if ln.startswith("recording stopped at ")]
    assert len(stopped) == 1 and "(EFBIG: File too large): the log ends there" in stopped[0]
    assert 8.0 < float(stopped[0].split()[3]) < 20.0, stopped
    assert lines[-1] == f"log: {log}" and "Traceback" not in r.stderr
    assert log.stat().st_size <= 1_500_000
    capsys.readouterr()
    assert main(["info", str(log)]) == 0
    info = capsys.readouterr().out
    assert "recovered: writer did not finish" in info and "/control/state" in info
    assert main(["replay", str(log), "--out", str(tmp_path / "replayed.mcap")]) == 0
    replay = capsys.readouterr().out
    assert "commands identical to the recording" in replay, replay


@pytest.mark.slow
@pytest.mark.xdist_group("wire")
def test_a_dry_run_whose_log_hits_a_file_size_limit_reaches_its_planned_end(
    tmp_path: Path, paper: tuple
) -> None:
    """`sim --wire` (the real `fly` path against `python -m sitl`) under a 1 MB file-size
    limit: the recording stops about 7 s in and the console says so at once; the flight
    goes on to its planned end (the descent at --duration, the landing), prints its summary,
    when and why the recording stopped, the `log:` line, and exits 0. `info` reads the log
    (a Qualisys source's counters). No hold at the start: the flight's first frames, before
    the plausibility gate confirms the bodies, are no stale mocap."""
    from groundstation.sim.rigid import run_simulation
    from groundstation.sim.sitl_process import SitlProcess

    config, mission = paper
    run_simulation(config, mission, duration=0.05)  # every kernel compiled and cached before
    with SitlProcess(config):  # the limit applies (numba's cache files are large)
        pass
    log = tmp_path / "wire.mcap"
    argv = ["sim", "--wire", "--yes", "--duration", "12", "--log", str(log)]
    r = subprocess.run(
        [sys.executable, "-m", "groundstation", *argv],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
        preexec_fn=_limited(1_000_000),
    )
    out = r.stdout
    assert r.returncode == 0, (out[-3000:], r.stderr[-3000:])
    assert "Traceback" not in r.stderr and "mocap stale" not in out, out
    lines = out.splitlines()
    said = [ln for ln in lines if " LOG " in ln and "recording stopped at" in ln]
    assert len(said) == 1 and "(EFBIG: File too large)" in said[0], out
    said_at, stopped_at = float(said[0].split()[0]), float(said[0].split()[5])
    assert 0.0 <= said_at - stopped_at < 1.0, said[0]
    descend = next(ln for ln in lines if " DESCEND " in ln and "operator: land" in ln)
    land = next(ln for ln in lines if " LAND " in ln)
    assert stopped_at < float(descend.split()[0]) < float(land.split()[0]), out
    assert lines[-1] == f"log: {log}"
    summary = [ln for ln in lines if ln.startswith("recording stopped at ")]
    assert len(summary) == 1 and summary[0].endswith("(EFBIG: File too large): the log ends there")
    assert log.stat().st_size <= 1_000_000
    text = log_info(log)
    assert "recovered: writer did not finish" in text
    assert "  source: frames " in text and ", dropped " in text  # QualisysStats' counters
