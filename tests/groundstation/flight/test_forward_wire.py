"""A second ground station on `--forward` during a `sim --wire` dry run (pymavlink as the
station, `python -m sitl` as the vehicles): it sees both vehicles' heartbeats (their own
sysids) and its PARAM_REQUEST_LIST answered in full, while its RC overrides and arm and
disarm commands reach neither vehicle: the vehicles' own record of what they received says so,
the flight lands normally, no COMMAND_ACK ever answers the station, and `info` counts them."""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass, field

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from groundstation.cli import main
from groundstation.cli_parser import build_parser
from groundstation.config import load_mission
from groundstation.flight.command import run_fly_command
from tests.support.wire import WireSim

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wire")]

STATION_SYSID = 254  # not SYSID_MYGCS (255): the vehicles tell its messages from ours
ROUNDS = 15  # command rounds the station sends while the vehicles fly


@dataclass
class Station:
    """One vehicle's second station: listens on a free loopback port (the ground station's
    ``udpout:`` target); once the vehicle reports armed it sends ROUNDS rounds of an RC
    override (throttle low), a forced disarm and an arm, 0.1 s apart; a heartbeat each second
    and one PARAM_REQUEST_LIST from its first sight of the vehicle."""

    conn: mavutil.mavudp = field(init=False)
    seen: dict[tuple[int, str], int] = field(default_factory=dict)
    param_indices: set[int] = field(default_factory=set)
    param_count: int | None = None
    acks_to_us: int = 0
    rounds: int = 0

    def __post_init__(self) -> None:
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=STATION_SYSID, dialect="ardupilotmega"
        )

    @property
    def port(self) -> int:
        return int(self.conn.port.getsockname()[1])

    def run(self, stop: threading.Event) -> None:
        mav = self.conn.mav
        next_hb, next_round, asked, armed = 0.0, 0.0, False, False
        while not stop.is_set():
            m = self.conn.recv_msg()
            while m is not None:
                key = (m.get_srcSystem(), m.get_type())
                self.seen[key] = self.seen.get(key, 0) + 1
                if key[1] == "HEARTBEAT" and m.get_srcComponent() == 1:
                    armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
                elif key[1] == "PARAM_VALUE":
                    self.param_indices.add(int(m.param_index))
                    self.param_count = int(m.param_count)
                elif key[1] == "COMMAND_ACK" and m.target_system == STATION_SYSID:
                    self.acks_to_us += 1
                m = self.conn.recv_msg()
            now = time.monotonic()
            if self.seen and now >= next_hb:  # the station knows where to answer
                next_hb = now + 1.0
                mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 4)
                if not asked:
                    mav.param_request_list_send(0, 0)
                    self.conn.write(b"\xfd\x20not a MAVLink frame")  # malformed: dropped
                    asked = True
            if armed and self.rounds < ROUNDS and now >= next_round:
                next_round = now + 0.1
                mav.rc_channels_override_send(0, 0, 1500, 1500, 1000, 1500, 0, 0, 0, 0)
                arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
                mav.command_long_send(0, 0, arm, 0, 0, 21196, 0, 0, 0, 0, 0)
                mav.command_long_send(0, 0, arm, 0, 1, 0, 0, 0, 0, 0, 0)
                self.rounds += 1
            time.sleep(0.005)


def _vehicle_counters(output: str, name: str) -> dict[str, int]:
    line = next(ln for ln in output.splitlines() if ln.startswith(f"{name}: received"))
    return {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", line.partition(": ")[2])}


def test_a_second_station_sees_both_vehicles_and_commands_neither(tmp_path, capsys) -> None:
    stations = [Station(), Station()]
    stop = threading.Event()
    threads = [threading.Thread(target=s.run, args=(stop,), daemon=True) for s in stations]
    log = tmp_path / "dry.mcap"
    argv = ["sim", "--wire", "--yes", "--no-console", "--duration", "12", "--log", str(log)]
    for name, s in zip(("uav1", "uav2"), stations, strict=True):
        argv += ["--forward", f"{name}=udpout:127.0.0.1:{s.port}"]
    args = build_parser().parse_args(argv)
    for t in threads:
        t.start()
    try:
        with WireSim() as wire:
            config = wire.config()
            code = run_fly_command(config, load_mission(config.mission_path()), args, dry_run=True)
    finally:
        stop.set()
        for t in threads:
            t.join(5.0)
        for s in stations:
            s.conn.close()
    out = capsys.readouterr().out
    assert code == 0, out  # the dry run flew and landed
    for k, (s, v) in enumerate(zip(stations, config.vehicles, strict=True)):
        # the vehicle's own messages, its own sysid, and no other system's
        assert s.seen.get((v.sysid, "HEARTBEAT"), 0) >= 5, s.seen
        assert {sysid for sysid, _ in s.seen} == {v.sysid}
        # the station's PARAM_REQUEST_LIST answered: every index (more than fly reads itself)
        assert s.param_count is not None and s.param_count > 41
        assert s.param_indices == set(range(s.param_count))
        assert s.rounds == ROUNDS
        assert s.acks_to_us == 0  # the vehicle acks every command it gets: it got none
        sim = _vehicle_counters(wire.sitl.final_output, v.name)
        assert sim["other_sysid_commands"] == 0, sim
        assert sim["rc_wrong_sysid"] == 0, sim
        assert sim["other_sysid"] > 0  # heartbeats and the list request did reach it
        # what the ground station let through is exactly what the vehicle got from the station
        capsys.readouterr()
        assert main(["info", str(log)]) == 0
        info = capsys.readouterr().out
        line = next(ln for ln in info.splitlines() if ln.startswith(f"  forward {v.name} "))
        counts = dict(re.findall(r"(\w+) (\d+)", line))
        assert int(counts["passed"]) == sim["other_sysid"], line
        assert int(counts["malformed"]) == 1, line
        assert int(counts["RC_CHANNELS_OVERRIDE"]) == ROUNDS, line
        assert int(counts["MAV_CMD_COMPONENT_ARM_DISARM"]) == 2 * ROUNDS, line
        assert int(counts["sent"]) >= sum(s.seen.values()), (k, line)
