"""The MCAP recorder: Foxglove schema conformance, recorded values, crash safety (real files,
a real SIGKILLed child process), determinism, and reading killed and truncated files."""

from __future__ import annotations

import dataclasses
import gzip
import hashlib
import json
import math
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader

from groundstation.logs import scene
from groundstation.logs.channels import REQUIRED_TOPICS, load_schema
from groundstation.logs.read import is_complete, read_config, read_messages
from groundstation.logs.recorder import Recorder
from groundstation.logs.templates import finite_or_none
from groundstation.loop import Decision, Tick
from groundstation.signals import Setpoint, SystemState
from mocap.mcap_source import iter_raw
from tests.support import REPO
from tests.support import recorder_synth as syn

# SHA-256 of Foxglove's published JSON schemas (foxglove/foxglove-sdk, schemas/jsonschema,
# commit ca8a1ce): the recorder ships and registers these files byte for byte
PUBLISHED_SHA256 = {
    "PoseInFrame": "608bb6dfe9fc59cd285b71756304b9ed27a412f9612031d88e81b9821d213d42",
    "SceneUpdate": "d06db9b671fee79f44bade5853a76e4ac3dce1902b6f619a241c802b7d06d138",
    "Log": "9602ec5df10d88c9da8b73b1979f9eeaa32802de744ba1f7887dfc3a09b4d932",
    "FrameTransforms": "95a598789fd7e5a588448cd527fce6a90830a64613ed0daa514a954f7c597099",
}
TICKS = 400  # 4 s at 100 Hz: every event, lost bodies, both set-points
# The records (but /scene) of `syn.write_log(path, RECORDS_TICKS)` as this log format writes
# them: topic, log and publish time, and the decoded JSON (run this module as a script to write
# it again after a change of the format that is meant, and say so in the log-schema doc)
RECORDS_GOLDEN = REPO / "tests" / "data" / "records_golden.jsonl.gz"
RECORDS_TICKS = 250  # every kind of record, both set-points, a lost body, a frame-number gap
# The synthetic flight's inputs come from libm and numpy (sin, norm), whose last bits may move
# between releases; a record's number is the same to 1e-9 relative (times: 1 ns).
RECORD_RTOL, RECORD_ATOL = 1e-9, 1e-12


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return syn.write_log(tmp_path_factory.mktemp("rec") / "synth.mcap", TICKS)


def _schema_for(name: str) -> dict:
    """The schema the recorder ships (Foxglove's published file for foxglove.*)."""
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
                    assert hashlib.sha256(schema.data).hexdigest() == PUBLISHED_SHA256[leaf]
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
    for name, digest in PUBLISHED_SHA256.items():
        assert hashlib.sha256(load_schema(f"foxglove.{name}")).hexdigest() == digest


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
    # each body is drawn at the origin of its own /tf frame (its pose is written once, there)
    origin = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
              "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}  # fmt: skip
    for name, kind in (("bar", "cubes"), ("uav1", "cylinders"), ("setpoint", "cubes")):
        assert ents[name]["frame_id"] == name and ents[name][kind][0]["pose"] == origin
    assert ents["cables"]["frame_id"] == "world"
    tfs = next(m for _, ln, _, m in read_messages(log, ["/tf"]) if ln == log_ns)["transforms"]
    tf = {x["child_frame_id"]: x for x in tfs}
    assert {x["parent_frame_id"] for x in tfs} == {"world"}
    q = [tf["bar"]["rotation"][c] for c in "xyzw"]
    # the bar frame's body x-axis is n, its origin p; the vehicles' frames at p_uav
    from mocap.geometry import quat_to_matrix

    np.testing.assert_allclose(quat_to_matrix(np.array(q))[:, 0], s.n, atol=1e-12)
    assert [tf["bar"]["translation"][c] for c in "xyz"] == s.p.tolist()
    assert [tf["uav2"]["translation"][c] for c in "xyz"] == s.p_uav[1].tolist()
    assert [tf["setpoint"]["translation"][c] for c in "xyz"] == syn.setpoint(k).p.tolist()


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
    # a writer process writes the same messages (its chunks end a tenth of flush_period
    # earlier, so the chunking differs), and a file every reader takes
    d = syn.write_log(tmp_path / "d.mcap", 150, writer="process")
    assert _messages(d) == _messages(a) and is_complete(d)
    # threaded with a writer process (flight): a thread hands the numbers to the process
    e = syn.write_log(tmp_path / "e.mcap", 150, writer="process", threaded=True)
    assert _messages(e) == _messages(a) and is_complete(e)
    assert _library_messages(d) == [(t, lt, pt, data) for t, lt, pt, _, data in _messages(a)]


def _messages(path: Path) -> list[tuple]:
    return [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in iter_raw(path)]


def _records(path: Path) -> list[dict]:
    return [
        {"topic": m.topic, "log_time": m.log_time, "publish_time": m.publish_time,
         "data": json.loads(m.data)}
        for m in iter_raw(path)
        if m.topic != "/scene"
    ]  # fmt: skip


def _same_record(got: object, want: object, where: str) -> None:
    """The same JSON: keys in the same order, the same types, strings, integers, flags and
    nulls equal, floats to RECORD_RTOL."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and list(got) == list(want), where
        for k in want:
            _same_record(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _same_record(g, w, f"{where}[{i}]")
    elif isinstance(want, float):
        assert isinstance(got, float), where
        assert math.isclose(got, want, rel_tol=RECORD_RTOL, abs_tol=RECORD_ATOL), (where, got)
    else:
        assert type(got) is type(want) and got == want, (where, got, want)


def test_records_keep_the_log_format(tmp_path: Path) -> None:
    """Templates and the writer process change how records are encoded, not what: every
    message of the synthetic flight (but /scene) has the recorded topic, times, keys in their
    order, types and values, whatever the writer."""
    with gzip.open(RECORDS_GOLDEN, "rt") as f:
        want = [json.loads(line) for line in f]
    for writer in ("inline", "process"):
        got = _records(syn.write_log(tmp_path / f"{writer}.mcap", RECORDS_TICKS, writer=writer))
        assert [r["topic"] for r in got] == [r["topic"] for r in want]
        for k, (g, w) in enumerate(zip(got, want, strict=True)):
            where = f"{writer} #{k} {w['topic']}"
            assert abs(g["log_time"] - w["log_time"]) <= 1, where
            assert abs(g["publish_time"] - w["publish_time"]) <= 1, where
            _same_record(g["data"], w["data"], where)


def test_templates_write_what_orjson_writes_of_the_record(tmp_path: Path) -> None:
    """`Template.json(values)` is byte for byte `orjson.dumps(Template.fill(values))`, for
    every hot record and the inputs a fast path could get wrong (NaN, inf, integers, clamps)."""
    import orjson

    from groundstation.logs.templates import CONTROL_TEMPLATE, control_values

    for x, sp, u, extra in _variants():
        values = control_values(x, sp, u)
        tail = {k: float(v) for k, v in extra.items()} if extra else {}
        want = orjson.dumps(CONTROL_TEMPLATE.fill([*values, tail]))
        assert CONTROL_TEMPLATE.json(values, orjson.dumps(tail)) == want
        if x.valid:
            poses = scene.scene_poses(x, sp)
            values = scene.scene_values(5_000_000_007, x, syn.ATTACHMENTS)
            got = scene.scene_json(5_000_000_007, x, sp, syn.ATTACHMENTS, 2.0)
            want_scene = scene.scene_update(5_000_000_007, x, sp, syn.ATTACHMENTS, 2.0)
            assert got == (orjson.dumps(want_scene), orjson.dumps(scene.frame_transforms(
                5_000_000_007, x, sp)))  # fmt: skip
            assert len(values) == scene.scene_template(2.0).leaves
            assert len(scene.tf_values(1, poses)) == scene.TF_TEMPLATE.leaves


def test_truth_rate_keeps_one_truth_per_period(tmp_path: Path) -> None:
    path = syn.write_log(tmp_path / "truth.mcap", 100, truth_rate=20.0)
    times = [m.log_time for m in iter_raw(path, ["/sim/truth/bar"])]
    slots = {math.floor(syn.loop_time(k) * 20.0 + 1e-6) for k in range(100)}
    assert len(times) == len(slots) == 21
    every = [
        m.log_time for m in iter_raw(syn.write_log(tmp_path / "all.mcap", 100), ["/sim/truth/bar"])
    ]
    assert set(times) <= set(every) and len(every) == 100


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


@pytest.mark.parametrize(
    ("mode", "writer", "group"),
    [
        ("ready", "inline", False),
        ("paced", "inline", False),
        ("paced", "process", False),  # the recorder's process killed, its writer process not
        ("paced", "process", True),  # both killed at once
    ],
)
def test_sigkilled_writer_loses_at_most_the_last_second(
    tmp_path: Path, mode: str, writer: str, group: bool
) -> None:
    path = tmp_path / f"killed_{mode}_{writer}.mcap"
    # at 4 s a 1 MiB chunk holds about 2.3 s of data: without the flush the loss would be >1 s
    reported = syn.kill_child(path, mode, until=4.0, writer=writer, group=group)
    assert reported >= 4.0
    if writer == "process" and not group:
        # the writer process sees its pipe close, writes what it got and finishes the file
        deadline = time.monotonic() + 30.0
        while not is_complete(path) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert is_complete(path)
    else:
        assert not is_complete(path)
    got = [(m.topic, m.log_time, m.publish_time, m.data) for m in iter_raw(path)]
    last_ns = max(m[1] for m in got)
    # everything up to one flush period (1 s of log time) before the last reported tick; with
    # only the caller killed, all but its last batch (a tenth of flush_period at most)
    lost = 0.1 if writer == "process" and not group else 1.0
    assert last_ns >= round((reported - lost) * 1e9)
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


# --- the channels other stages write, write_raw, write_control(topic=), the fast paths -------


def _validator(name: str) -> jsonschema.Draft202012Validator:
    schema = json.loads(load_schema(name))
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _written(tmp_path: Path, topic: str, message: dict, schema_name: str) -> tuple[str, dict]:
    """Write one `write_json` record; (the schema name in the file, the message read back)."""
    path = tmp_path / f"{schema_name}.mcap"
    with Recorder(path) as rec:
        rec.write_json(topic, 2.5, message, schema_name)
    with open(path, "rb") as f:
        ((schema, _, m),) = list(make_reader(f).iter_messages(topics=[topic]))
    assert schema.data == load_schema(schema_name)  # the shipped schema, not a bare object
    return schema.name, _strict(m.data)


def test_mission_channel_validates_and_the_schema_rejects_a_bad_mission(tmp_path: Path) -> None:
    from groundstation.config import load_mission, to_plain

    mission = to_plain(load_mission(REPO / "configs" / "missions" / "paper_experiment.yaml"))
    name, msg = _written(tmp_path, "/mission", mission, "groundstation.Mission")
    assert name == "groundstation.Mission"
    v = _validator(name)
    v.validate(msg)
    assert msg["timestamp"] == {"sec": 2, "nsec": 500_000_000}
    assert [t["t"] for t in msg["targets"]] == [0.0, 60.0, 70.0]
    assert msg["targets"][1]["position"] is None and msg["targets"][2]["direction"] is None
    assert [(d["t"], d["body"], d["impulse"]) for d in msg["disturbances"]] == [
        (90.0, "bar", [0.0, 0.4, 0.0]),
        (100.0, "uav1", [0.0, 1.0, 0.0]),
    ]
    # the T mission gives its attitude as euler_zyx: direction R e1 beside it
    tognon = to_plain(load_mission(REPO / "configs" / "missions" / "tognon_table1.yaml"))
    v.validate({**tognon, "timestamp": {"sec": 0, "nsec": 0}})
    bad = json.loads(json.dumps(msg))
    bad["disturbances"][0]["body"] = "uav3"
    assert not v.is_valid(bad)
    bad = json.loads(json.dumps(msg))
    bad["targets"][0]["position"] = [0.0, 0.4]
    assert not v.is_valid(bad)
    assert not v.is_valid({k: msg[k] for k in ("timestamp", "duration", "disturbances")})


def test_link_health_channel_validates(tmp_path: Path) -> None:
    # as the FlightSupervisor writes it; before the first HEARTBEAT the ages are null
    health = {
        "heartbeat_age": None,
        "last_message_age": 0.12,
        "loss_ratio": 0.025,
        "armed": True,
        "mode": "STABILIZE",
        "battery_voltage": None,
    }
    name, msg = _written(tmp_path, "/link/uav1", health, "groundstation.LinkHealth")
    v = _validator(name)
    v.validate(msg)
    assert msg["heartbeat_age"] is None and msg["loss_ratio"] == 0.025
    v.validate({**msg, "heartbeat_age": 0.4, "battery_voltage": 11.7})
    assert not v.is_valid({**msg, "loss_ratio": 1.5})
    assert not v.is_valid({**msg, "armed": "yes"})
    assert not v.is_valid({k: x for k, x in msg.items() if k != "mode"})


def test_tognon_channel_validates_with_table_i_numbers(tmp_path: Path) -> None:
    from groundstation.config import load_config, load_mission
    from groundstation.control.admittance import admittance_params
    from groundstation.sim.elastic import build_elastic_world, tognon_record

    config = load_config(REPO / "configs" / "tognon_table1.yaml")
    mission = load_mission(config.mission_path())
    world = build_elastic_world(config, mission)
    tg = mission.targets[0]
    sp = Setpoint(0.0, np.array(tg.position), np.array(tg.direction))
    record = tognon_record(world, sp, admittance_params(config))
    name, msg = _written(tmp_path, "/tognon", record, "groundstation.Tognon")
    _validator(name).validate(msg)
    # released at rest 0.3 m and (0.6 - pi/8) + (0.85 - 0.4488) rad off the Table I pose
    assert msg["position_error"] == pytest.approx(0.3, abs=1e-12)
    assert msg["attitude_error"] == pytest.approx(0.6 - 0.3926990817 + 0.85 - 0.4487989505)
    assert msg["internal_force_set"] == pytest.approx(1.5, abs=1e-12)  # t_L of Table I
    assert msg["storage"] > 0.0 and len(msg["tensions"]) == 2


def test_write_raw_copies_messages_and_schemas_verbatim(log: Path, tmp_path: Path) -> None:
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {
        c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].data)
        for c in summary.channels.values()
    }
    own = b'{"title":"x.Custom","type":"object","properties":{"a":{"type":"number"}}}'
    copy = tmp_path / "copy.mcap"
    with Recorder(copy) as rec:
        for m in iter_raw(log):
            name, data = schemas[m.topic]
            rec.write_raw(m.topic, name, data, m.log_time, m.publish_time, m.sequence, m.data)
        rec.write_raw("/custom", "x.Custom", own, 7, 5, 3, b'{"a":1.5}')
    original = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in iter_raw(log)]
    copied = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in iter_raw(copy)]
    # 11 records a tick, less uav2's 8 lost poses, 81 /scene + /tf, /config, 3 events
    assert len(original) == 11 * TICKS - TICKS // 50 + 2 * 81 + 4
    assert copied[:-1] == original
    assert copied[-1] == ("/custom", 7, 5, 3, b'{"a":1.5}')
    with open(copy, "rb") as f:
        s = make_reader(f).get_summary()
    got = {c.topic: (s.schemas[c.schema_id].name, s.schemas[c.schema_id].data)
           for c in s.channels.values()}  # fmt: skip
    assert got == {**schemas, "/custom": ("x.Custom", own)}


def test_write_control_on_another_topic_writes_the_same_bytes(tmp_path: Path) -> None:
    path = tmp_path / "two.mcap"
    with Recorder(path) as rec:
        for k in range(5):
            args = (syn.loop_time(k), syn.state(k), syn.setpoint(k), syn.output(k))
            rec.write_control(*args)
            rec.write_control(*args, topic="/replay/control/state")
    by: dict[str, list[bytes]] = {}
    for m in iter_raw(path, ["/control/state", "/replay/control/state"]):
        by.setdefault(m.topic, []).append(m.data)
    assert len(by["/control/state"]) == 5 and by["/replay/control/state"] == by["/control/state"]
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    names = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}
    assert names["/replay/control/state"] == "groundstation.ControlState"


def _reference_text(msg: dict) -> bytes:
    """What the recorder wrote before orjson: the dict, JSON-encoded compactly by the standard
    library, with non-finite numbers as null."""
    text = json.dumps(msg, separators=(",", ":"))
    if "NaN" in text or "Infinity" in text:
        text = json.dumps(finite_or_none(msg), separators=(",", ":"))
    return text.encode()


class _Same:
    """Equal to JSON bytes that decode to the same values, key order included (orjson and the
    standard library spell some floats differently, e.g. 1e-05 and 0.00001)."""

    def __init__(self, data: bytes) -> None:
        self.items = json.loads(data, object_pairs_hook=list)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, bytes) and json.loads(other, object_pairs_hook=list) == self.items


def _variants() -> list[tuple]:
    """(state, setpoint, output, extra): the synthetic ticks plus non-finite, integer and
    clamped inputs that a fast path could get wrong."""
    out = [(syn.state(k), syn.setpoint(k), syn.output(k), None) for k in range(0, 400, 37)]
    x, sp, u = syn.state(3), syn.setpoint(3), syn.output(3)
    p_uav = x.p_uav.copy()
    p_uav[1, 2] = np.inf
    dirs = x.cable_dirs.copy()
    dirs[0] = [0.0, 0.0, 1.0 + 1e-15]  # just over 1: the clamp
    out += [
        (dataclasses.replace(x, p=np.array([0.0, np.nan, 0.4]), valid=False), sp, u, None),
        (dataclasses.replace(x, p_uav=p_uav), sp, u, None),
        (dataclasses.replace(x, n=np.array([0, 1, 0])), sp, u, None),  # an integer array
        (dataclasses.replace(x, cable_dirs=dirs), sp, u, {"a": 1.0, 'q"uote': 2}),
        (x, sp, u, {"t1": float("nan")}),
        (x, dataclasses.replace(sp, p=np.array([1e300, 1e300, 1e300]) * 10), u, None),
    ]
    return out


def test_records_hold_the_reference_values(tmp_path: Path) -> None:
    """Every hot record decodes to exactly the values (and key order) of the reference dict
    as the standard library's JSON wrote it before, non-finite numbers as null."""
    import dataclasses as dc

    from groundstation.logs.templates import control_message, pose_message

    cases = _variants()
    path = tmp_path / "fast.mcap"
    frames = [syn.frame(k) for k in (0, 49, 123)]
    nan_pose = dc.replace(frames[0].bodies[0], position=np.array([np.nan, 0.0, 0.0]))
    frames.append(dc.replace(frames[0], bodies=(nan_pose, *frames[0].bodies[1:])))
    with Recorder(path) as rec:
        for x, sp, u, extra in cases:
            rec.write_control(1.0, x, sp, u, extra)
        for f in frames:
            rec.write_frame(1.0, f)
        rec.write_truth(1.0, {"bar": ([1, 2, 3], [0.0, 0.0, 0.0, 1.0])})
        rec.write_rc(syn.rc(5)[1])
    got = {}
    for m in iter_raw(path):
        got.setdefault(m.topic, []).append(m.data)
    want = [_reference_text(control_message(x, sp, u, extra)) for x, sp, u, extra in cases]
    assert [_Same(w) for w in want] == got["/control/state"]
    assert b"null" in want[-6] and b"null" in want[-5] and b"null" in want[-2]
    for f, data in zip(frames, got["/mocap/frame"], strict=True):
        side = {
            "timestamp": scene.stamp(round(f.capture_time * 1e9)),
            "frame_number": f.frame_number,
            "capture_time": f.capture_time,
            "receive_time": f.receive_time,
            "bodies": [b.name for b in f.bodies],
            "valid": [bool(b.valid) for b in f.bodies],
        }
        assert _Same(_reference_text(side)) == data
    ts = scene.stamp(round(frames[-1].capture_time * 1e9))
    nan_msg = pose_message(ts, np.asarray(nan_pose.position), np.asarray(nan_pose.orientation))
    assert got["/mocap/bar"][-1] == _Same(_reference_text(nan_msg))
    assert b'"x":null' in got["/mocap/bar"][-1]
    one = {"sec": 1, "nsec": 0}
    assert got["/sim/truth/bar"] == [
        _Same(
            _reference_text(pose_message(one, np.array([1, 2, 3]), np.array([0.0, 0.0, 0.0, 1.0])))
        )
    ]
    cmd = syn.rc(5)[1]
    assert got["/rc/uav2"] == [
        _Same(_reference_text(
            {"timestamp": scene.stamp(round(cmd.t * 1e9)), "vehicle": "uav2",
             "channels": list(cmd.channels)}
        ))
    ]  # fmt: skip


def test_the_recorders_mcap_writer_writes_the_library_writers_bytes(tmp_path: Path) -> None:
    """The recorder's `McapWriter` (mcap's public records, one struct pack per message)
    produces the very file `mcap.writer.Writer` does of the same calls: records, chunk
    indexes, message indexes and statistics, whatever the compression, one message a call or
    in batches."""
    from mcap.writer import CompressionType, Writer

    from groundstation.logs.mcap_writer import McapWriter

    def stock(f: object, compression: str) -> Writer:
        kind = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}[compression]
        return Writer(f, chunk_size=4096, compression=kind)  # type: ignore[arg-type]

    def ours(f: object, compression: str) -> McapWriter:
        return McapWriter(f, chunk_size=4096, compression=compression)  # type: ignore[arg-type]

    files = []
    # lz4, then zstd at the library's level 3 through the reused compressor
    writers = [
        (stock, "lz4", 0),
        (ours, "lz4", 0),
        (stock, "zstd", 0),
        (ours, "zstd", 0),
        (ours, "zstd", 7),  # add_messages, in batches of 7
    ]
    for n, (make, compression, batch) in enumerate(writers):
        path = tmp_path / f"{n}.mcap"
        with path.open("wb") as f:
            w = make(f, compression)
            w.start(profile="", library="test")
            sid = w.register_schema("s", "jsonschema", b"{}")
            cids = [w.register_channel(f"/c{i}", "json", sid) for i in range(3)]
            pending: list = []  # batches of 7 (chunks end inside some), cut at the flushes
            for k in range(2000):
                cid = cids[k % 3]
                message = (cid, 1000 * k + (7 if k % 5 == 0 else 0), k, b'{"k":%d}' % k, k)
                if batch:
                    pending.append(message)
                    if len(pending) == batch or k % 500 == 0:
                        w.add_messages(pending)  # type: ignore[union-attr]
                        pending = []
                else:
                    w.add_message(message[0], message[1], message[3], message[2], message[4])
                if k % 500 == 0:
                    w.flush()
                if k == 1500:  # a schema and a channel registered in the middle of a chunk
                    cids[0] = w.register_channel("/late", "json", w.register_schema(
                        "late", "jsonschema", b'{"type":"object"}'))  # fmt: skip
            if pending:
                w.add_messages(pending)  # type: ignore[union-attr]
            w.finish()
        files.append(path.read_bytes())
    assert files[0] == files[1] and files[2] == files[3] == files[4] and files[0] != files[2]


def _tick_inputs(k: int) -> tuple:
    """Tick k as the loop records it: a set-point with rates on some ticks, a supervisor's own
    commands (a release) on others, an invalid state now and then."""
    sp = syn.setpoint(k)
    if k % 3 == 1:
        sp = dataclasses.replace(
            sp, v=np.array([0.1, -0.2, 0.3 * k]), n_dot=np.array([0.0, 1e-3, 0.0])
        )
    elif k % 3 == 2:
        sp = dataclasses.replace(sp, v=np.array([0.5, 0.0, -1.5]))
    x = syn.state(k)
    if k % 37 == 36:
        x = dataclasses.replace(x, valid=False)
    own = syn.rc(k) if k % 11 == 10 else None
    return syn.loop_time(k), syn.frame(k), x, sp, syn.output(k), syn.rc(k), own


def test_write_tick_writes_what_the_per_record_calls_write(tmp_path: Path) -> None:
    """`write_tick` (the loop's one recording call per tick) writes the very messages of the
    per-record calls (`write_frame`, `write_truth`, `write_rc`, `write_control`, the
    /loop/tick record, `write_scene` when the scene is due), with every writer, the truth
    read only when `truth_rate` keeps it."""
    ref = tmp_path / "calls.mcap"
    with Recorder(ref, truth_rate=20.0) as rec:
        for k in range(250):
            t, frame, x, sp, out, sent, own = _tick_inputs(k)
            rec.write_frame(t, frame)
            rec.write_truth(t, syn.truth(k))
            for cmd in sent:
                rec.write_rc(cmd, "/replay/rc")
            rec.write_control(t, x, sp, out)
            floats = lambda a: None if a is None else a.tolist()  # noqa: E731
            rec.write_json(
                "/loop/tick",
                t,
                {
                    "latency": syn.latency(k),
                    "deadline_miss": syn.latency(k) > 0.005,
                    "valid": x.valid,
                    "integrate": k % 5 != 0,
                    "released": own is not None,
                    **(
                        {}
                        if own is None
                        else {"commands": {c.vehicle: list(c.channels) for c in own}}
                    ),
                    "setpoint": {
                        "p": floats(sp.p),
                        "n": floats(sp.n),
                        "v": floats(sp.v),
                        "n_dot": floats(sp.n_dot),
                    },
                },
                "groundstation.Tick",
            )
            if k % 4 == 0:
                rec.write_scene(t, x, sp)
    want = _messages(ref)
    assert len([m for m in want if m[0] == "/sim/truth/bar"]) == 51
    assert len([m for m in want if m[0] == "/scene"]) > 40
    for writer, threaded in (("inline", False), ("process", False), ("process", True)):
        path = tmp_path / f"tick_{writer}_{threaded}.mcap"
        reads = []
        with Recorder(path, truth_rate=20.0, writer=writer, threaded=threaded) as rec:
            for k in range(250):
                t, frame, x, sp, out, sent, own = _tick_inputs(k)
                lat = syn.latency(k)
                word = Decision(integrate=k % 5 != 0, commands=own)
                rec.write_tick(
                    Tick(t, frame, x, sp, out, tuple(sent), word, lat, lat > 0.005),
                    truth=lambda k=k, r=reads: r.append(k) or syn.truth(k),
                    rc_prefix="/replay/rc",
                    scene=k % 4 == 0,
                )
        assert _messages(path) == want, (writer, threaded)
        assert len(reads) == (51 if not threaded else 250)


if __name__ == "__main__":  # write the records' golden file again (a format change that is meant)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        records = _records(syn.write_log(Path(d) / "golden.mcap", RECORDS_TICKS))
    with gzip.open(RECORDS_GOLDEN, "wt") as f:
        f.writelines(json.dumps(r) + "\n" for r in records)
    print(f"wrote {RECORDS_GOLDEN}: {len(records)} records")
