"""The MCAP recorder: Foxglove schema conformance, recorded values, crash safety (real files,
a real SIGKILLed child process), determinism, and reading killed and truncated files."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import recorder_synth as syn
from mcap.reader import NonSeekingReader, make_reader

from groundstation.logread import is_complete, read_config, read_messages
from groundstation.recorder import REQUIRED_TOPICS, Recorder, load_schema
from groundstation.signals import Setpoint, SystemState
from mocap.replay import iter_raw

SHARED_SCHEMAS = Path(__file__).resolve().parents[2] / "shared" / "foxglove-schemas"
if not SHARED_SCHEMAS.is_dir():
    SHARED_SCHEMAS = Path("/work/shared/foxglove-schemas")
TICKS = 400  # 4 s at 100 Hz: every event, lost bodies, both set-points


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return syn.write_log(tmp_path_factory.mktemp("rec") / "synth.mcap", TICKS)


def _schema_for(name: str) -> dict:
    """Foxglove's published schema (the shared copy) for foxglove.*, ours for the rest."""
    if name.startswith("foxglove."):
        return json.loads((SHARED_SCHEMAS / f"{name.split('.', 1)[1]}.json").read_text())
    return json.loads(load_schema(name))


def _strict(data: bytes) -> dict:
    """Parse as strict JSON (NaN / Infinity are not JSON)."""
    return json.loads(data, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))


def test_every_message_validates_against_its_published_schema(log: Path) -> None:
    validators: dict[str, jsonschema.Draft202012Validator] = {}
    counts: dict[str, int] = {}
    with open(log, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            if schema.name not in validators:
                # the schema registered in the file is the published text, byte for byte
                if schema.name.startswith("foxglove."):
                    leaf = schema.name.split(".", 1)[1]
                    assert schema.data == (SHARED_SCHEMAS / f"{leaf}.json").read_bytes()
                validators[schema.name] = jsonschema.Draft202012Validator(_schema_for(schema.name))
            validators[schema.name].validate(_strict(message.data))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert set(REQUIRED_TOPICS) <= set(counts)
    assert counts["/mocap/bar"] == TICKS
    assert counts["/mocap/uav2"] == TICKS - TICKS // 50  # lost every 50th frame: no message
    assert counts["/mocap/frame"] == counts["/control/state"] == counts["/rc/uav1"] == TICKS
    assert counts["/config"] == 1 and counts["/events"] == 3
    # /scene and /tf at 20 Hz: one per 50 ms slot of loop time that holds a tick (81 in
    # 0.01 s .. 4.0005 s)
    slots = {math.floor(syn.loop_time(k) * 20.0 + 1e-6) for k in range(TICKS)}
    assert counts["/scene"] == counts["/tf"] == len(slots) == 81
    assert {"foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.FrameTransforms"} <= set(
        validators
    )
    assert "foxglove.Log" in validators and "groundstation.ControlState" in validators


def test_shipped_foxglove_schemas_are_the_published_files() -> None:
    for name in ("PoseInFrame", "FrameTransforms", "SceneUpdate", "Log"):
        assert load_schema(f"foxglove.{name}") == (SHARED_SCHEMAS / f"{name}.json").read_bytes()


def test_recorded_values(log: Path) -> None:
    msgs: dict[str, list] = {}
    for topic, log_ns, pub_ns, msg in read_messages(log):
        msgs.setdefault(topic, []).append((log_ns, pub_ns, msg))
    k = 123
    f = syn.frame(k)
    log_ns, pub_ns, pose = msgs["/mocap/uav1"][k]
    assert log_ns == round(syn.loop_time(k) * 1e9) and pub_ns == round(f.capture_time * 1e9)
    assert pose["frame_id"] == "world"
    pos = pose["pose"]["position"]
    assert [pos["x"], pos["y"], pos["z"]] == f.body("uav1").position.tolist()  # exact
    assert pose["timestamp"] == {"sec": pub_ns // 10**9, "nsec": pub_ns % 10**9}
    side = msgs["/mocap/frame"][49][2]
    assert (
        side["valid"] == [True, True, False] and side["frame_number"] == syn.frame(49).frame_number
    )
    rc = msgs["/rc/uav2"][k][2]
    assert rc["vehicle"] == "uav2" and rc["channels"] == list(syn.rc(k)[1].channels)
    assert len(rc["channels"]) == 18
    # /control/state: pitch and yaw of n = (c_th c_psi, c_th s_psi, s_th); cable angles from
    # vertical; integral states and forces as given
    ctl = msgs["/control/state"][k][2]
    th, psi = syn.bar_angles(k)
    assert ctl["bar"]["pitch"] == pytest.approx(th, abs=1e-12)
    assert ctl["bar"]["yaw"] == pytest.approx(psi, abs=1e-12)
    t = syn.loop_time(k)
    assert ctl["uav1"]["cable_angle"] == pytest.approx(0.1 + 0.02 * math.sin(t), abs=1e-12)
    assert ctl["uav2"]["cable_angle"] == pytest.approx(0.15, abs=1e-12)
    assert ctl["uav1"]["integral"] == pytest.approx(0.05 * t) and ctl["uav2"]["force"]["z"] == 16.5
    assert ctl["setpoint"]["yaw"] == pytest.approx(math.pi / 2)
    assert ctl["extra"] == {"tension1": pytest.approx(8.0 + 0.001 * k)}
    ev = [m for _, _, m in msgs["/events"]]
    assert [(e["level"], e["name"]) for e in ev] == [
        (2, "mission"),
        (2, "mission"),
        (3, "supervisor"),
    ]
    assert read_config(log) == syn.CONFIG


def test_scene_geometry(log: Path) -> None:
    scenes = [(ln, m) for _, ln, _, m in read_messages(log, ["/scene"])]
    log_ns, scene = scenes[10]
    k = next(i for i in range(TICKS) if round(syn.loop_time(i) * 1e9) == log_ns)
    s = syn.state(k)
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {"bar", "cables", "uav1", "uav2", "setpoint"}
    pts = [[p["x"], p["y"], p["z"]] for p in ents["cables"]["lines"][0]["points"]]
    # cable i runs from the attachment point p + d_i n to vehicle i
    for i, d in enumerate(syn.ATTACHMENTS):
        np.testing.assert_allclose(pts[2 * i], s.p + d * s.n, atol=1e-12)
        np.testing.assert_allclose(pts[2 * i + 1], s.p_uav[i], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(s.p_uav[i] - pts[2 * i]), syn.CABLE, atol=1e-12)
    assert ents["bar"]["cubes"][0]["size"]["x"] == 2.0
    assert ents["setpoint"]["cubes"][0]["color"]["a"] < 1.0  # the ghost
    tfs = next(m for _, ln, _, m in read_messages(log, ["/tf"]) if ln == log_ns)["transforms"]
    bar = next(x for x in tfs if x["child_frame_id"] == "bar")
    q = [bar["rotation"][c] for c in "xyzw"]
    # the bar frame's body x-axis is n
    from mocap.geometry import quat_to_matrix

    np.testing.assert_allclose(quat_to_matrix(np.array(q))[:, 0], s.n, atol=1e-12)


def test_non_finite_values_are_written_as_null(tmp_path: Path) -> None:
    nan3 = np.full(3, np.nan)
    x = SystemState(
        0.1,
        0.1,
        nan3,
        nan3,
        nan3,
        nan3,
        np.full((2, 3), np.nan),
        np.full((2, 3), np.nan),
        np.full(2, np.nan),
        np.full((2, 3), np.nan),
        False,
    )
    sp = Setpoint(0.1, np.zeros(3), np.array([0.0, 1.0, 0.0]))
    with Recorder(tmp_path / "nan.mcap") as rec:
        rec.write_control(0.1, x, sp, syn.output(0))
        rec.write_scene(0.1, x, sp)  # invalid state: no scene
    (m,) = list(iter_raw(tmp_path / "nan.mcap", ["/control/state"]))
    ctl = _strict(m.data)
    assert ctl["valid"] is False and ctl["bar"]["position"]["x"] is None
    assert ctl["uav1"]["cable_angle"] is None and ctl["bar"]["pitch"] is None
    jsonschema.validate(ctl, _schema_for("groundstation.ControlState"))
    assert list(iter_raw(tmp_path / "nan.mcap", ["/scene"])) == []


def test_same_inputs_give_identical_files_threaded_or_not(tmp_path: Path) -> None:
    a = syn.write_log(tmp_path / "a.mcap", 150)
    b = syn.write_log(tmp_path / "b.mcap", 150)
    c = syn.write_log(tmp_path / "c.mcap", 150, threaded=True)
    assert a.read_bytes() == b.read_bytes() == c.read_bytes()


def _reference(tmp_path: Path, ticks: int) -> list[tuple]:
    ref = syn.write_log(tmp_path / "ref.mcap", ticks)
    return [(m.topic, m.log_time, m.publish_time, m.data) for m in iter_raw(ref)]


def _library_messages(path: Path) -> list[tuple]:
    """What mcap's own footer-less reader recovers (up to its first torn record)."""
    out = []
    with open(path, "rb") as f:
        try:
            for _, ch, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                out.append((ch.topic, m.log_time, m.publish_time, m.data))
        except Exception:  # the torn end of a killed file
            pass
    return out


def _kill_child(path: Path, mode: str, until: float) -> float:
    """Run recorder_synth as a child writing `path`; SIGKILL it once it reports loop time
    `until`; return the last loop time it reported (all of it written before the report)."""
    script = Path(syn.__file__)
    child = subprocess.Popen(
        [sys.executable, str(script), str(path), mode], stdout=subprocess.PIPE, text=True
    )
    try:
        last = -1.0
        assert child.stdout is not None
        for line in child.stdout:
            last = float(line.split()[-1])
            if last >= until:
                break
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    return last


@pytest.mark.parametrize("mode", ["ready", "paced"])
def test_sigkilled_writer_loses_at_most_the_last_second(tmp_path: Path, mode: str) -> None:
    path = tmp_path / f"killed_{mode}.mcap"
    # at 4 s a 1 MiB chunk holds about 2.3 s of data: without the flush the loss would be >1 s
    reported = _kill_child(path, mode, until=4.0)
    assert reported >= 4.0
    assert not is_complete(path)
    got = [(m.topic, m.log_time, m.publish_time, m.data) for m in iter_raw(path)]
    last_ns = max(m[1] for m in got)
    # everything up to one flush period (1 s of log time) before the last reported tick
    assert last_ns >= round((reported - 1.0) * 1e9)
    # ... and exactly what an unkilled writer writes, in order: a clean prefix
    ref = _reference(tmp_path, int(reported * syn.RATE) + 200)
    assert got == ref[: len(got)]
    assert read_config(path) == syn.CONFIG
    # mcap's own recovery path reads the same file to the same messages
    assert _library_messages(path) == got


def test_flushed_bytes_on_disk_while_writing(tmp_path: Path) -> None:
    """Without a kill: while the recorder is open, the bytes already on disk hold every tick
    up to within flush_period of the newest (what a kill would leave)."""
    path = tmp_path / "open.mcap"
    rec = Recorder(path, flush_period=0.5)
    worst = 0.0
    for k in range(300):
        syn.write_tick(rec, k)
        if k % 17 == 0:
            on_disk = [m.log_time for m in iter_raw(path)]
            worst = max(worst, syn.loop_time(k) - max(on_disk) * 1e-9)
    rec.close()
    assert worst <= 0.5


def test_truncated_file_reads_a_prefix_at_every_cut(tmp_path: Path) -> None:
    path = syn.write_log(tmp_path / "small.mcap", 60, chunk_size=2048)
    full = path.read_bytes()
    everything = [(m.topic, m.data) for m in iter_raw(path)]
    cut_path = tmp_path / "cut.mcap"
    sizes = set()
    for cut in range(0, len(full), 331):
        cut_path.write_bytes(full[:cut])
        got = [(m.topic, m.data) for m in iter_raw(cut_path)]
        assert got == everything[: len(got)]
        sizes.add(len(got))
    assert len(sizes) > 20  # the cuts land in many different chunks
    assert [(m.topic, m.data) for m in iter_raw(path)] == everything
