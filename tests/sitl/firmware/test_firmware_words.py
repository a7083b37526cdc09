"""ArduPilot's own firmware, flown by `fly`, says what it does in its own words, and the
console and the log's /events repeat them as it said them:

- an arming refusal: the pack is below the arming voltage the vehicle is set to
  (BATT_ARM_VOLT above SITL's 12.6 V pack): the firmware refuses the arm command with
  "Arm: Battery 1 below minimum arming voltage" (libraries/AP_BattMonitor/
  AP_BattMonitor_Backend.cpp ``arming_checks``: "below minimum arming voltage", composed as
  "Battery %d %s" by AP_BattMonitor.cpp ``arming_checks``; AP_Arming.cpp ``battery_checks``
  and ``check_failed``: "Arm" while an arm command runs the checks, "PreArm" otherwise);
  `fly` prints it, records it and exits 1, no traceback, no summary;
- the radio failsafe in flight: uav1's uplink is cut in the world's radio
  (sitl/firmware/radio.py); with no receiver and its overrides gone it holds its sticks
  FS_RADIO_RC_OVERRIDE_TIMEOUT_MS (1 s), then says "Radio Failsafe" (ArduCopter/radio.cpp
  ``read_radio`` -> events.cpp ``failsafe_radio_on_event``) and, without a position for RTL,
  LANDs ("Mode change to RTL failed: requires position"); the pair supervisor then has uav2
  follow it and land with it; both land and say "Disarming motors" (AP_Arming_Copter.cpp
  ``disarm``, SITL builds).

Needs ARDUPILOT_ARDUCOPTER (skips without); about 1.5 minutes of wall-clock time."""

from __future__ import annotations

import re
import time
from argparse import Namespace
from pathlib import Path

import pytest

from groundstation.config import load_mission
from groundstation.flight.command import run_fly_command
from groundstation.flight.ends import call_quietly, open_links
from groundstation.flight.params import set_params
from groundstation.logs.read import read_messages
from groundstation.sim.firmware import prepare_firmware, prepare_links
from tests.support.firmware import arducopter_binary, firmware_processes
from tests.support.wire import At, WireSim, fly_wire, log_events, stamp_seconds

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("firmware")]

ARM_VOLT = 13.5  # V: above the 12.6 V of SITL's pack (SIM_BATT_VOLTAGE)
REFUSAL = "Arm: Battery 1 below minimum arming voltage"
RC_OVERRIDE_TIMEOUT = 1.0  # s: ArduCopter/radio.cpp FS_RADIO_RC_OVERRIDE_TIMEOUT_MS
REACTION = 0.25 + 0.3  # s: a 4 Hz HEARTBEAT's period, and the tick and the load's slack


def _firmware_sim() -> WireSim:
    return WireSim(sitl_args=["--firmware", str(arducopter_binary())])


def test_an_arming_refusal_is_the_firmwares_own_words_on_the_console_and_in_the_log(
    tmp_path: Path, capfd
) -> None:
    log = tmp_path / "refused.mcap"
    with _firmware_sim() as wire:
        config = wire.config()
        links = open_links(config, time.monotonic)
        try:  # the firmware as `sim --wire --firmware` prepares it, then the low pack's limit
            assert prepare_links(config, links, print)
            stored = set_params(links, [{"BATT_ARM_VOLT": ARM_VOLT}] * len(links))
            assert [s.get("BATT_ARM_VOLT") for s in stored] == [pytest.approx(ARM_VOLT)] * 2
        finally:
            for link in links:
                call_quietly(link.release_rc)
                call_quietly(link.close)
        capfd.readouterr()
        args = Namespace(yes=True, no_console=True, log=str(log), duration=None, live=None)
        code = run_fly_command(config, load_mission(config.mission_path()), args)
        out, err = capfd.readouterr()
    assert firmware_processes() == []
    assert code == 1, out + err
    assert "Traceback" not in out + err
    # the console: fly's line with the firmware's own reason, and the vehicles' own lines
    failed = re.search(r"^arming failed: (uav[12]) \(sysid \d\): arm refused: (.*)$", out, re.M)
    assert failed is not None, out
    assert failed.group(2).startswith("MAV_RESULT_FAILED (") and REFUSAL in failed.group(2)
    said = [line for line in out.splitlines() if line.endswith(REFUSAL)]
    assert any(re.fullmatch(rf"\s*\d+\.\d\d UAV1\s+{REFUSAL}", s) for s in said), out
    assert any(re.fullmatch(rf"\s*\d+\.\d\d UAV2\s+{REFUSAL}", s) for s in said), out
    # no summary of a flight that never flew; the log is named
    assert "ticks, tick latency" not in out and "|p-p*| cm" not in out
    assert f"log: {log}" in out.splitlines()
    # the log: the config and mission to know the flight by, the vehicles' words, fly's
    topics = {topic for topic, _, _, _ in read_messages(log, ["/config", "/mission", "/events"])}
    assert {"/config", "/mission", "/events"} <= topics
    events = [(e["name"], e["message"]) for e in log_events(log)]
    assert ("uav1", REFUSAL) in events and ("uav2", REFUSAL) in events, events
    assert events[-1] == ("arm", failed.group(0))
    print(failed.group(0))  # with -s


def test_the_radio_failsafe_is_the_firmwares_own_and_the_pair_follows_it(tmp_path: Path) -> None:
    said: list[str] = []
    with _firmware_sim() as wire:
        assert prepare_firmware(wire.config(), said.append), said
        cut = At(30.0, lambda tick: wire.inject("link uav1 uplink down"))
        _, result, log = fly_wire(wire, tmp_path, observers=(cut,), duration=60.0, said=said)
    final = wire.sitl.final_output  # what the world printed at its end
    assert firmware_processes() == []
    assert cut.fired_at is not None
    assert result.exit_code == 0, said
    # the world's radio dropped what the ground station sent uav1 from the cut on
    assert re.search(r"^uav1 radio: \d+ datagrams down, \d+ up; dropped 0 down, [1-9]", final, re.M)
    events = log_events(log)

    def first(name: str, message: str, since: float) -> dict:
        found = [e for e in events if e["name"] == name and e["message"].startswith(message)]
        later = [e for e in found if stamp_seconds(e) >= since]
        assert later, sorted({(e["name"], e["message"]) for e in events})
        return later[0]

    failsafe = first("uav1", "Radio Failsafe", cut.fired_at)
    delay = stamp_seconds(failsafe) - cut.fired_at
    assert RC_OVERRIDE_TIMEOUT - 0.05 < delay < RC_OVERRIDE_TIMEOUT + REACTION, delay
    land = first("uav1", "mode STABILIZE -> LAND", cut.fired_at)
    assert abs(stamp_seconds(land) - stamp_seconds(failsafe)) < REACTION
    # the pair supervisor's reaction comes after the firmware's own
    follow = first("follow", "uav1 mode LAND, not commanded: uav2 follows", cut.fired_at)
    assert stamp_seconds(follow) >= max(stamp_seconds(failsafe), stamp_seconds(land))
    first("uav2", "mode STABILIZE -> LAND", stamp_seconds(follow))
    for name in ("uav1", "uav2"):
        first(name, "Disarming motors", stamp_seconds(follow))
        last = [m for _, _, _, m in read_messages(log, [f"/link/{name}"])][-1]
        assert last["armed"] is False and last["mode"] == "LAND"
    print(  # the docs' numbers, with -s
        f"cut at {cut.fired_at:.2f} s: {failsafe['message']!r} +{delay:.2f} s, LAND "
        f"+{stamp_seconds(land) - cut.fired_at:.2f} s, follow "
        f"+{stamp_seconds(follow) - cut.fired_at:.2f} s"
    )
    # the console said the same, in the same order: the firmware's words, then the reaction
    lines = [s.split(None, 2) for s in said if re.match(r"\s*\d+\.\d\d [A-Z]", s)]
    words = [(state, text) for _, state, text in (w for w in lines if len(w) == 3)]
    assert ("UAV1", "Radio Failsafe") in words, said
    assert words.index(("UAV1", "Radio Failsafe")) < next(
        k for k, (state, _) in enumerate(words) if state == "FOLLOW"
    )
    assert ("UAV1", "Disarming motors") in words and ("UAV2", "Disarming motors") in words
