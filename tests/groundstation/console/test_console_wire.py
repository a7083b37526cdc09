"""The operator console in a real terminal, on the real flight path: `groundstation sim
--wire --yes` under a pty, keys move the set-point and the panel shows it (issue: the
flight)."""

from __future__ import annotations

import re
import sys

import pytest

from tests.support.console_pty import PtySession

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

HEADER = "groundstation console"


def _setpoint(panel: str) -> tuple[float, float, float]:
    m = re.search(r"set-pt\s+x ([+-][\d.]+)\s+y ([+-][\d.]+)\s+z ([+-][\d.]+)", panel)
    assert m, panel
    return tuple(float(v) for v in m.groups())


def _wait_setpoint(session: PtySession, expected, timeout: float = 30.0):
    """Panels until the shown set-point reaches `expected` (the shaper blends steps)."""
    import time

    deadline = time.monotonic() + timeout
    shown = None
    while time.monotonic() < deadline:
        panel = session.panel(timeout=2.0)
        if panel and "set-pt" in panel:
            shown = _setpoint(panel)
            if all(abs(a - b) < 1.5e-3 for a, b in zip(shown, expected, strict=True)):
                return shown
        session.read(0.2)
    raise AssertionError(f"set-point {shown} never reached {expected}")


def test_keys_move_the_setpoint_on_the_wire(tmp_path) -> None:
    argv = [
        sys.executable,
        "-m",
        "groundstation.cli",
        "sim",
        "--wire",
        "--yes",
        "--duration",
        "40",
        "--log",
        str(tmp_path / "console.mcap"),
    ]
    session = PtySession(argv, header=HEADER)
    try:
        # flying: the mission's first set-point (0, 0, 0.4) has been reached by the shaper
        _wait_setpoint(session, (0.0, 0.0, 0.4), timeout=60)
        session.send("ww")  # +x twice: 0.1 m each
        session.send("r")  # +z 0.05 m
        _wait_setpoint(session, (0.2, 0.0, 0.45))
        session.send("h")  # hold: the panel says so
        session.wait_for(r"hold", timeout=15)
        session.send("l")  # land: descends, lands, disarms, exits
        # the vehicles' own news is shown as events: the switch to LAND from the heartbeat
        session.wait_for(r"UAV[12] +mode STABILIZE -> LAND", timeout=90)
        assert session.wait_exit(timeout=90) == 0
    finally:
        session.close()
