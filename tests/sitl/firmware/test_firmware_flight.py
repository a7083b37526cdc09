"""ArduPilot's own ArduCopter flies the dry run: ``groundstation sim --wire --firmware PATH``
(two real firmware processes on the project's world, flown by the unchanged `fly` path)
takes off from the floor, flies the whole paper experiment with every phase within 5 cm /
3 deg, lands and disarms both, exit 0; no firmware process is left behind.

Needs ARDUPILOT_ARDUCOPTER (skips without); about 3 minutes of wall-clock time."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from groundstation.cli import main
from tests.support.firmware import arducopter_binary, firmware_processes

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("firmware")]

_ROW = re.compile(r"^\s*([\d.]+)-\s*([\d.]+) s\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)")


def _phases(text: str) -> list[tuple[float, float, float, float]]:
    """(start s, end s, |p - p*| cm, |n, n*| deg) of each row of the printed summary."""
    rows = [_ROW.match(line) for line in text.splitlines()]
    return [(float(m[1]), float(m[2]), float(m[4]), float(m[5])) for m in rows if m]


def test_the_firmware_flies_the_paper_experiment(tmp_path: Path, capsys) -> None:
    binary = arducopter_binary()
    log = tmp_path / "fw.mcap"
    args = ["sim", "--wire", "--yes", "--no-console", "--firmware", str(binary)]
    code = main([*args, "--log", str(log)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "firmware: both vehicles' pre-arm checks pass" in out
    assert "PASS  params uav1          41 read, as the config" in out
    phases = _phases(out)
    # lift-off (the set-point rising from the floor), then the mission's five phases
    assert len(phases) == 7, out
    for start, end, err_cm, err_deg in phases[2:]:
        assert err_cm < 5.0 and err_deg < 3.0, f"{start}-{end} s: {err_cm} cm, {err_deg} deg"
    assert "lockstep:" in out and log.exists()
    assert firmware_processes() == []
