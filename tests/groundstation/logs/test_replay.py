"""`groundstation replay`: a sim log through the same Loop, open loop.

A 10 s log of the paper's experiment (100 Hz mocap: 1001 ticks, every one valid, so 1001
commands per vehicle) is replayed with its own config (every command equal) and with
kp = (2.0, 2.0, 1.0) instead of (2.9, 2.9, 1.0) (roll and pitch differ).
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from groundstation.cli import build_parser
from groundstation.config import ConfigError, config_from_plain, load_config, load_mission, to_plain
from groundstation.logs.read import LogError, read_config, read_messages
from groundstation.logs.recorder import Recorder
from groundstation.logs.replay import cmd_replay, format_replay, replay_log
from groundstation.sim.rigid import run_simulation
from mocap.mcap_source import iter_raw
from sitl.paths import default_config_path

DURATION = 10.0
TICKS = 1001  # 100 Hz, 0 s to 10 s inclusive
VEHICLES = ("uav1", "uav2")


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = load_config(None, [])
    mission = load_mission(config.mission_path())
    log = tmp_path_factory.mktemp("replay") / "sim.mcap"
    run_simulation(config, mission, log, duration=DURATION)
    return log


@pytest.fixture(scope="module")
def own(sim_log: Path):
    return replay_log(sim_log, progress=False)


@pytest.fixture(scope="module")
def changed(sim_log: Path):
    out = sim_log.with_name("kp.replay.mcap")
    return replay_log(sim_log, ["controller.gains.kp=[2.0,2.0,1.0]"], out=out, progress=False)


def _by_topic(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in iter_raw(path):
        out.setdefault(m.topic, []).append(m)
    return out


def _schemas(path: Path) -> dict[str, tuple[str, bytes]]:
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {
        c.topic: (s.schemas[c.schema_id].name, s.schemas[c.schema_id].data)
        for c in s.channels.values()
    }


def test_own_config_reproduces_every_recorded_command_exactly(sim_log: Path, own) -> None:
    recorded = {v: sum(1 for _ in read_messages(sim_log, [f"/rc/{v}"])) for v in VEHICLES}
    assert recorded == {"uav1": TICKS, "uav2": TICKS}
    assert own.ticks == TICKS
    assert own.duration == pytest.approx(DURATION, abs=1e-9)
    assert own.identical
    for v in own.vehicles:
        assert v.recorded == v.replayed == v.matched == recorded[v.vehicle] == own.ticks
        assert v.max_difference == 0
        assert v.differing_ticks == 0 and v.first_difference is None
        assert len(v.channels) == 18 and all(c.max_abs == 0 for c in v.channels)
    text = format_replay(own)
    assert "commands identical to the recording: max difference 0 us on every channel" in text


def test_recomputed_commands_and_state_equal_the_recorded_byte_for_byte(own) -> None:
    """Not only the PWM: estimate, set-point, errors, integrals and forces are all equal."""
    topics = _by_topic(own.out)
    pairs = [(f"/rc/{v}", f"/replay/rc/{v}") for v in VEHICLES]
    for recorded, replayed in [*pairs, ("/control/state", "/replay/control/state")]:
        rec = [(m.log_time, m.publish_time, m.data) for m in topics[recorded]]
        rep = [(m.log_time, m.publish_time, m.data) for m in topics[replayed]]
        assert len(rep) == TICKS
        assert rep == rec


def test_changed_gain_changes_roll_and_pitch(changed) -> None:
    assert not changed.identical
    assert changed.ticks == TICKS
    for v in changed.vehicles:
        assert v.matched == TICKS
        assert v.differing_ticks > 0 and v.first_difference is not None
        for stick in ("roll", "pitch"):
            c = v.channel(stick)
            assert c.max_abs > 0 and c.ticks > 0
            assert 0.0 <= c.first_time <= DURATION
        # the yaw stick is the heading hold, untouched by the position gains
        assert v.channel("yaw").max_abs == 0
    text = format_replay(changed)
    assert "commands differ from the recording" in text
    assert " roll " in text and " pitch " in text


def test_replay_log_holds_the_original_and_the_replay_channels(sim_log: Path, changed) -> None:
    original = _by_topic(sim_log)
    replay = _by_topic(changed.out)
    for topic, messages in original.items():
        key = [(m.log_time, m.publish_time, m.sequence, m.data) for m in messages]
        assert [(m.log_time, m.publish_time, m.sequence, m.data) for m in replay[topic]] == key
    assert set(replay) - set(original) == {
        "/replay/config",
        "/replay/control/state",
        "/replay/rc/uav1",
        "/replay/rc/uav2",
    }
    schemas = _schemas(changed.out)
    assert _schemas(sim_log).items() <= schemas.items()
    schema = json.loads(schemas["/rc/uav1"][1])
    for v in VEHICLES:
        assert schemas[f"/replay/rc/{v}"] == schemas[f"/rc/{v}"]
        assert schemas[f"/replay/rc/{v}"][0] == "groundstation.RcCommand"
        for m in replay[f"/replay/rc/{v}"][:50]:
            jsonschema.validate(json.loads(m.data), schema)
    # /config stays the flight's; /replay/config is what the replay computed with
    assert read_config(changed.out) == read_config(sim_log)
    used = config_from_plain(json.loads(replay["/replay/config"][0].data))
    assert used.controller.gains.kp == (2.0, 2.0, 1.0)
    assert schemas["/replay/control/state"] == schemas["/control/state"]
    # the estimate is the flight's (same frames), the forces are the other gains'
    rec = [json.loads(m.data) for m in replay["/control/state"]]
    rep = [json.loads(m.data) for m in replay["/replay/control/state"]]
    assert len(rep) == len(rec) == TICKS
    assert all(
        a["bar"] == b["bar"] and a["setpoint"] == b["setpoint"]
        for a, b in zip(rec, rep, strict=True)
    )
    assert any(a["uav1"]["force"] != b["uav1"]["force"] for a, b in zip(rec, rep, strict=True))


def test_config_file_and_cli(sim_log: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "cli.mcap"
    argv = ["replay", str(sim_log), "--config", str(default_config_path()), "--out", str(out)]
    assert cmd_replay(build_parser().parse_args(argv)) == 0
    printed = capsys.readouterr()
    assert "commands identical to the recording: max difference 0 us on every channel" in (
        printed.out
    )
    assert printed.err == ""  # the progress bar only on a terminal: none in a pipe
    assert out.is_file()
    argv = ["replay", str(tmp_path / "missing.mcap")]
    assert cmd_replay(build_parser().parse_args(argv)) == 2


def test_killed_log_replays_what_it_kept(sim_log: Path, tmp_path: Path) -> None:
    data = sim_log.read_bytes()
    torn = tmp_path / "killed.mcap"
    torn.write_bytes(data[: len(data) // 2])
    r = replay_log(torn, progress=False)
    assert 100 < r.ticks < TICKS
    for v in r.vehicles:
        assert v.max_difference == 0
        # a frame can be on disk while its tick's commands were still in the writer
        assert 0 <= v.replayed - v.matched <= 1 and v.recorded == v.matched


def test_log_without_config_needs_one(tmp_path: Path) -> None:
    bare = tmp_path / "bare.mcap"
    Recorder(bare).close()
    with pytest.raises(LogError, match="no /config"):
        replay_log(bare, progress=False)


def test_log_carrying_its_mission_replays_without_the_mission_file(
    sim_log: Path, tmp_path: Path
) -> None:
    """The mission comes from the log's /mission (if any), not from the config's file."""
    plain = read_config(sim_log)
    plain["source_path"] = str(tmp_path / "gone" / "setup.yaml")  # its mission file is gone
    mission = load_mission(load_config(None, []).mission_path())
    with_mission = tmp_path / "with_mission.mcap"
    without = tmp_path / "without.mcap"
    for path, carry in ((with_mission, True), (without, False)):
        rec = Recorder(path)
        rec.write_config(0.0, plain)
        if carry:
            rec.write_json("/mission", 0.0, to_plain(mission), "groundstation.Mission")
        for m in iter_raw(sim_log):
            if m.topic not in ("/config", "/mission"):  # sim logs carry /mission: drop it
                rec.write_raw(m.topic, "", b"", m.log_time, m.publish_time, m.sequence, m.data)
        rec.close()
    r = replay_log(with_mission, progress=False)
    assert r.identical and r.ticks == TICKS
    with pytest.raises(ConfigError, match="gone"):
        replay_log(without, progress=False)


def test_admittance_log_replays_exactly(tmp_path: Path) -> None:
    """Tognon et al.'s law (configs/tognon_table1.yaml) has its own state; it replays too."""
    config = load_config(Path(__file__).parents[3] / "configs" / "tognon_table1.yaml", [])
    assert config.controller.type == "admittance"
    log = tmp_path / "tognon.mcap"
    run_simulation(config, load_mission(config.mission_path()), log, duration=3.0)
    r = replay_log(log, progress=False)
    assert r.ticks == 301 and r.identical
    changed = replay_log(
        log, ["controller.admittance.damping=[4.0,4.0]"], out=tmp_path / "b.mcap", progress=False
    )
    assert not changed.identical


def test_commands_only_log_holds_config_recorded_and_replayed_commands(
    sim_log: Path, tmp_path: Path
) -> None:
    r = replay_log(sim_log, out=tmp_path / "lean.mcap", progress=False, commands_only=True)
    assert r.identical and r.ticks == TICKS
    topics = _by_topic(r.out)
    assert set(topics) == {
        "/config",
        "/mission",
        "/replay/config",
        "/rc/uav1",
        "/rc/uav2",
        "/replay/rc/uav1",
        "/replay/rc/uav2",
    }
    assert all(len(topics[f"{p}/{v}"]) == TICKS for p in ("/rc", "/replay/rc") for v in VEHICLES)


OLD_LOG = Path(__file__).resolve().parents[2] / "data" / "sim-lz4-stdlib-json.mcap"


def test_a_log_of_the_lz4_stdlib_json_format_still_reads_and_replays_exactly(
    tmp_path: Path,
) -> None:
    """tests/data/sim-lz4-stdlib-json.mcap: 0.3 s of `groundstation sim` in the recorder's
    earlier log format (lz4 chunks, records encoded by the standard library's JSON, truth at
    every tick, the scene's bodies drawn in `world`). It reads with today's readers and its
    replay recomputes every command exactly; today's recorder writes zstd."""
    old = OLD_LOG
    assert read_config(old)["sim"]["seed"] == 1
    topics = {topic for topic, *_ in read_messages(old)}
    assert {"/mocap/frame", "/control/state", "/rc/uav1", "/rc/uav2"} <= topics
    r = replay_log(old, out=tmp_path / "replay.mcap", progress=False)
    assert r.ticks == 31 and r.identical  # frames 0 to 30 (0.3 s at 100 Hz)
    with (tmp_path / "replay.mcap").open("rb") as f:
        chunks = {c.compression for c in make_reader(f).get_summary().chunk_indexes}
    assert chunks == {"zstd"}


def test_a_log_of_the_lz4_stdlib_json_format_reads_in_info_and_plot_and_keeps_its_scene(
    tmp_path: Path,
) -> None:
    """The old log's truth at the tick rate and its scene in `world` (today: truth at
    `recorder.truth_rate`, scene bodies in their /tf frames) read as before, and its replay
    (written by a writer process) carries them verbatim."""
    from groundstation.logs.info import log_info
    from groundstation.logs.plot import load_series

    old = OLD_LOG
    assert "/sim/truth/bar" in log_info(old) and len(load_series(old).t) == 31
    assert len(list(iter_raw(old, ["/sim/truth/bar"]))) == 31
    scenes = [json.loads(m.data) for m in iter_raw(old, ["/scene"])]
    assert scenes and {e["frame_id"] for e in scenes[0]["entities"]} == {"world"}
    r = replay_log(old, ["recorder.writer=process"], out=tmp_path / "r.mcap", progress=False)
    assert r.identical
    copied = {m.topic: m.data for m in iter_raw(tmp_path / "r.mcap", ["/scene", "/sim/truth/bar"])}
    assert copied["/scene"] == list(iter_raw(old, ["/scene"]))[-1].data


def test_replay_re_applies_the_supervisors_commands_and_old_flags_release() -> None:
    """A tick whose commands the supervisor replaced is replayed with the channels it sent
    (`commands`, since the landing streams sticks until disarm); a flight log written before
    that field carries only `released` and is replayed with the RC released, as it flew."""
    from groundstation.control.actuation import release_channels
    from groundstation.logs.replay import RecordedDecisions

    config = load_config(None)
    sticks = [1500, 1500, 1500, 1500] + [0] * 14
    new = {"integrate": False, "released": True, "commands": {"uav1": sticks, "uav2": sticks}}
    old = {"integrate": False, "released": True}
    ticks = {1_000_000_000: new, 2_000_000_000: old}
    decisions = RecordedDecisions(ticks, lambda t: None, config)
    frame, state, sp = None, None, None
    d_new = decisions.decide(1.0, frame, state, sp)  # type: ignore[arg-type]
    assert d_new.commands is not None and not d_new.integrate
    assert [c.channels for c in d_new.commands] == [tuple(sticks)] * 2
    d_old = decisions.decide(2.0, frame, state, sp)  # type: ignore[arg-type]
    assert d_old.commands is not None
    assert [c.channels for c in d_old.commands] == [tuple(release_channels())] * 2
