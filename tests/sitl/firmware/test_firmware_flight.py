"""ArduPilot's own ArduCopter flies the dry run: ``groundstation sim --wire --duration 60
--firmware PATH`` (two real firmware processes on the project's world, flown by the unchanged
`fly` path) takes off from the floor, holds the bar within 5 cm of the first target 1 s
before the descent, lands and disarms both, exit 0, no traceback; no firmware process is left
behind. The numbers are read from the flight's log. The whole paper experiment (no
``--duration``) keeps every phase of the paper's mission within 5 cm / 3 deg, as the
summary `fly` prints says.

Needs ARDUPILOT_ARDUCOPTER (skips without); about 2.5 minutes of wall-clock time for the
60 s flight, 4 for the paper experiment."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.config import load_config, load_mission
from groundstation.logs.read import read_json_messages
from groundstation.summary import phase_bounds
from tests.support.firmware import arducopter_binary, firmware_processes
from tests.support.wire import log_events

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("firmware")]


def _seconds(stamp: dict) -> float:
    return stamp["sec"] + 1e-9 * stamp["nsec"]


def _vec(v: dict) -> np.ndarray:
    return np.array([v["x"], v["y"], v["z"]])


def test_the_firmware_takes_off_holds_the_first_target_and_lands(tmp_path: Path, capfd) -> None:
    binary = arducopter_binary()
    log = tmp_path / "fw.mcap"
    args = ["sim", "--wire", "--yes", "--no-console", "--duration", "60"]
    code = main([*args, "--firmware", str(binary), "--log", str(log)])
    out, err = capfd.readouterr()
    assert code == 0, out + err
    assert "Traceback" not in out + err
    assert "firmware: both vehicles' pre-arm checks pass" in out
    # fly's own pre-flight parameter check finds both firmwares as the config says
    assert re.search(r"PASS  params uav1 +\d+ read, as the config", out), out
    assert re.search(r"PASS  params uav2 +\d+ read, as the config", out), out
    assert firmware_processes() == []
    check_the_flight(log)


def check_the_flight(log: Path) -> None:
    """The 60 s flight's log: the bar within 5 cm / 3 deg of the first target 1 s before
    the descent, lifted from the floor, back on it, both vehicles in LAND and disarmed as their
    heartbeats and STATUSTEXT say."""
    topics = ["/mission", "/events", "/control/state", "/link/uav1", "/link/uav2"]
    by_topic: dict[str, list[dict]] = {t: [] for t in topics}
    for topic, _, _, msg in read_json_messages(log, topics=topics):
        by_topic[topic].append(msg)
    events = by_topic["/events"]
    descent = next(_seconds(e["timestamp"]) for e in events if e["name"] == "descend")
    # the lift-off mission: rest, up, the mission's first target, ... (flight/setpoints.py)
    first = by_topic["/mission"][0]["targets"][2]
    states = [s for s in by_topic["/control/state"] if s["valid"]]
    at = min(states, key=lambda s: abs(s["t"] - (descent - 1.0)))
    assert abs(at["t"] - (descent - 1.0)) < 0.05
    bar = at["bar"]
    error = np.linalg.norm(_vec(bar["position"]) - np.array(first["position"]))
    tilt = np.degrees(np.arccos(np.clip(_vec(bar["n"]) @ np.array(first["direction"]), -1, 1)))
    assert error < 0.05, f"bar {100 * error:.1f} cm from the first target 1 s before descent"
    assert tilt < 3.0, f"bar axis {tilt:.1f} deg from the first target's"
    # it took off: the bar rose from the floor to the target's height
    assert states[0]["bar"]["position"]["z"] < 0.05 and bar["position"]["z"] > 0.35
    check_landed(log, by_topic)


def check_landed(log: Path, by_topic: dict[str, list[dict]] | None = None) -> None:
    """Both vehicles landed and disarmed, as their heartbeats say, the bar on the floor, and
    the log says so in the firmware's own words: its modes and its STATUSTEXT."""
    if by_topic is None:
        topics = ["/events", "/control/state", "/link/uav1", "/link/uav2"]
        by_topic = {t: [] for t in topics}
        for topic, _, _, msg in read_json_messages(log, topics=topics):
            by_topic[topic].append(msg)
    events = by_topic["/events"]
    states = [s for s in by_topic["/control/state"] if s["valid"]]
    for name in ("uav1", "uav2"):
        last = by_topic[f"/link/{name}"][-1]
        assert last["armed"] is False, f"{name} still armed at the log's end"
    assert states[-1]["bar"]["position"]["z"] < 0.05
    # ... and the log says so in the firmware's own words: its modes and its STATUSTEXT
    said = {(e["name"], e["message"]) for e in events}
    for name in ("uav1", "uav2"):
        assert (name, "mode STABILIZE -> LAND") in said, sorted(said)
        assert (name, "Disarming motors") in said, sorted(said)


POSITION_BOUND = 0.05  # m: the paper experiment's bar position error, every phase
AXIS_BOUND = 3.0  # deg: its axis error
# a row of `summary.format_phases`: the phase (s), at s, |p-p*| cm, |n,n*| deg, ...
_ROW = re.compile(r"^\s*(\d+\.\d)-\s*(\d+\.\d) s\s+\S+\s+(\d+\.\d\d)\s+(\d+\.\d\d)\s", re.M)


def test_the_firmware_flies_the_paper_experiment_within_5_cm_and_3_deg(
    tmp_path: Path, capfd
) -> None:
    """The whole mission of configs/missions/paper_experiment.yaml, the dry run's lift-off
    before it: each phase of the paper's mission within 5 cm / 3 deg in the summary (the
    bar's errors 1 s before the phase ends, `summary.PhaseStats`); the lift-off, not a phase
    of the paper's, is printed (with -s) and not held to the bound."""
    binary = arducopter_binary()
    log = tmp_path / "paper.mcap"
    began = time.monotonic()
    args = ["sim", "--wire", "--yes", "--no-console", "--firmware", str(binary)]
    code = main([*args, "--log", str(log)])
    wall = time.monotonic() - began
    out, err = capfd.readouterr()
    assert code == 0, out + err
    assert "Traceback" not in out + err
    assert firmware_processes() == []
    started = next(e["message"] for e in log_events(log) if e["name"] == "fly")
    starts = re.fullmatch(r"armed; mission starts at \+(\d+\.\d) s", started)
    assert starts is not None, started
    offset = float(starts.group(1))
    rows = [(float(a), float(b), float(cm), float(deg)) for a, b, cm, deg in _ROW.findall(out)]
    mission = [r for r in rows if r[0] >= offset - 0.05]
    paper = load_mission(load_config(None).mission_path())
    assert len(mission) == len(phase_bounds(paper, paper.duration)), out
    for a, b, cm, deg in mission:
        assert cm < 100 * POSITION_BOUND and deg < AXIS_BOUND, f"{a}-{b} s: {cm} cm, {deg} deg"
    print(f"paper experiment by the firmware: {wall:.0f} s wall; phases (s, cm, deg): {rows}")
    check_landed(log)
