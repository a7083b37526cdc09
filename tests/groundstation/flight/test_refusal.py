"""A refused arm's log (groundstation/flight/refusal.py): the config and the mission, each
vehicle's STATUSTEXT lines as events, then fly's own line; `groundstation info` reads it.
(The links are stand-ins here; tests/sitl/firmware/test_firmware_words.py refuses an arm
on the real firmware through `fly`.)"""

from __future__ import annotations

from pathlib import Path

from groundstation.config import load_config, load_mission
from groundstation.flight.refusal import record_refusal
from groundstation.logs.info import log_info
from groundstation.logs.read import read_messages


class _Link:
    """What `record_refusal` reads of a link: its name, mode and STATUSTEXT lines."""

    def __init__(self, name: str, texts: tuple[str, ...]) -> None:
        self.name = name
        self._texts = texts
        self.polled = 0

    def poll(self) -> None:
        self.polled += 1

    def health(self):
        return type("Health", (), {"mode": "STABILIZE"})()

    def status_texts(self) -> tuple[int, tuple[str, ...]]:
        return len(self._texts), self._texts


def test_a_refused_arm_writes_the_vehicles_words_and_fly_s_to_a_log(tmp_path: Path) -> None:
    config = load_config(None)
    mission = load_mission(config.mission_path())
    refusal = "Arm: Battery 1 below minimum arming voltage"
    links = [_Link("uav1", ("PreArm: Battery 1 below minimum arming voltage", refusal))]
    links.append(_Link("uav2", (refusal,)))
    said: list[str] = []
    reason = f"arming failed: uav1 (sysid 1): arm refused: MAV_RESULT_FAILED ({refusal})"
    log = tmp_path / "refused" / "fly.mcap"
    events = record_refusal(config, mission, log, links, 12.5, reason, said.append)  # type: ignore[arg-type]
    assert all(link.polled == 1 for link in links)
    assert [(e.state, e.reason) for e in events] == [
        ("uav1", "PreArm: Battery 1 below minimum arming voltage"),
        ("uav1", refusal),
        ("uav2", refusal),
        ("arm", reason),
    ]
    assert said == ["   12.50 UAV1    PreArm: Battery 1 below minimum arming voltage"] + [
        f"   12.50 {name:<7} {refusal}" for name in ("UAV1", "UAV2")
    ]
    logged = [(m["name"], m["message"]) for _, _, _, m in read_messages(log, ["/events"])]
    assert logged == [(e.state, e.reason) for e in events]
    assert {topic for topic, _, _, _ in read_messages(log, ["/config", "/mission"])} == {
        "/config",
        "/mission",
    }
    assert "/events" in log_info(log)
