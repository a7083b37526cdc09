"""McapPoseSource: recorded PoseFrames come back identical (values, times, frame numbers,
lost bodies), from a finished log and from the log of a SIGKILLed writer."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from groundstation.logs.recorder import Recorder, load_schema
from mocap.frames import MocapSource, PoseFrame
from mocap.mcap_source import McapPoseSource, RawMessage
from tests.support import recorder_synth as syn
from tests.support.recorder_synth import kill_child

TICKS = 300


def _same(a: PoseFrame, b: PoseFrame) -> bool:
    """Exact equality: every float bit for bit (NaN where lost), numbers, names, flags."""
    if (a.frame_number, a.capture_time, a.receive_time) != (
        b.frame_number,
        b.capture_time,
        b.receive_time,
    ):
        return False
    if len(a.bodies) != len(b.bodies):
        return False
    return all(
        x.name == y.name
        and x.valid == y.valid
        and np.array_equal(x.position, y.position, equal_nan=True)
        and np.array_equal(x.orientation, y.orientation, equal_nan=True)
        for x, y in zip(a.bodies, b.bodies, strict=True)
    )


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return syn.write_log(tmp_path_factory.mktemp("replay") / "synth.mcap", TICKS)


def test_finished_log_reproduces_every_frame_exactly(log: Path) -> None:
    src: MocapSource = McapPoseSource(log, syn.BODIES)
    frames = list(src.frames())
    src.close()
    assert len(frames) == TICKS
    assert all(_same(f, syn.frame(k)) for k, f in enumerate(frames))
    # the lost bodies (uav2 in every 50th frame) come back lost, NaN
    lost = [k for k, f in enumerate(frames) if not f.body("uav2").valid]
    assert lost == list(range(49, TICKS, 50))
    assert np.isnan(frames[49].body("uav2").position).all()
    # frame numbers with their gaps, capture and receive times to the bit
    assert [f.frame_number for f in frames[98:102]] == [1196, 1198, 1201, 1203]
    assert frames[7].receive_time == syn.frame(7).receive_time


def test_body_selection_and_order(log: Path) -> None:
    frames = list(McapPoseSource(log, ("uav2", "bar", "ghost")).frames())
    f = frames[10]
    assert [b.name for b in f.bodies] == ["uav2", "bar", "ghost"]
    assert not f.body("ghost").valid and np.isnan(f.body("ghost").position).all()
    assert np.array_equal(f.body("bar").position, syn.frame(10).body("bar").position)


def test_killed_log_reproduces_a_prefix_exactly(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    reported = kill_child(path, "paced", until=2.0)
    frames = list(McapPoseSource(path, syn.BODIES).frames())
    assert all(_same(f, syn.frame(k)) for k, f in enumerate(frames))
    # everything but at most the last flush period (1 s)
    assert frames[-1].receive_time >= reported - 1.0


class _SimClock:
    """A simulated clock: sleep advances it (what a lockstep replay does)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += dt


def test_recorded_pace_keeps_the_receive_time_spacing(log: Path) -> None:
    clock = _SimClock()
    out = []
    for f in McapPoseSource(log, syn.BODIES, pace="recorded", clock=clock).frames():
        out.append((clock.now(), f.receive_time))
        if len(out) == 50:
            break
    t0, r0 = out[0]
    for t, r in out:
        assert t - t0 == pytest.approx(r - r0, abs=1e-9)
    assert sum(clock.sleeps) == pytest.approx(out[-1][1] - r0, abs=1e-9)


def test_log_without_side_channel_is_regrouped_by_capture_time(tmp_path: Path) -> None:
    """A foreign log with only /mocap/<body> PoseInFrame: frames by publish (capture) time,
    sequence as frame number, log time as receive time."""
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        sid = w.register_schema(
            "foxglove.PoseInFrame", "jsonschema", load_schema("foxglove.PoseInFrame")
        )
        ch = {b: w.register_channel(f"/mocap/{b}", "json", sid) for b in ("bar", "uav1")}
        for k in range(5):
            for j, b in enumerate(("bar", "uav1")):
                pose = {
                    "position": {"x": k + 0.5 * j, "y": 0.0, "z": 1.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                }
                msg = json.dumps(
                    {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "world", "pose": pose}
                )
                w.add_message(
                    ch[b], 10_000_000 * k + 7_000_000, msg.encode(), 10_000_000 * k, 40 + k
                )
        w.finish()
    frames = list(McapPoseSource(path, ("bar", "uav1")).frames())
    assert [f.frame_number for f in frames] == [40, 41, 42, 43, 44]
    assert frames[3].capture_time == pytest.approx(0.03) and frames[
        3
    ].receive_time == pytest.approx(0.037)
    assert frames[3].body("uav1").position[0] == 3.5 and frames[3].body("uav1").valid


def test_replay_prefix_topic(tmp_path: Path) -> None:
    """Frames written under another prefix (e.g. a replayed stream) read back from it."""
    path = tmp_path / "prefix.mcap"
    with Recorder(path) as rec:
        for k in range(3):
            rec.write_frame(syn.loop_time(k), syn.frame(k), prefix="/replay/mocap")
    frames = list(McapPoseSource(path, syn.BODIES, prefix="/replay/mocap").frames())
    assert [_same(f, syn.frame(k)) for k, f in enumerate(frames)] == [True] * 3
    assert list(McapPoseSource(path, syn.BODIES).frames()) == []
    assert math.isfinite(frames[0].capture_time)


def test_bad_arguments(tmp_path: Path, log: Path) -> None:
    with pytest.raises(FileNotFoundError):
        McapPoseSource(tmp_path / "missing.mcap", syn.BODIES)
    with pytest.raises(ValueError, match="needs a clock"):
        McapPoseSource(log, syn.BODIES, pace="recorded")
    with pytest.raises(ValueError, match="pace"):
        McapPoseSource(log, syn.BODIES, pace="slow")  # type: ignore[arg-type]


def test_side_topics_come_in_the_same_pass_before_their_frame(log: Path) -> None:
    """With side topics, the frames are the same, and when frame k comes out the side
    messages of tick k (written after its frame) have been handed over, none of tick k + 1."""
    seen: list[RawMessage] = []
    src = McapPoseSource(
        log, syn.BODIES, side_topics=["/loop/tick", "/rc/uav1"], on_side=seen.append
    )
    frames = []
    for f in src.frames():
        k = len(frames)
        frames.append(f)
        ns = round(syn.loop_time(k) * 1e9)
        assert [m.log_time for m in seen if m.topic == "/loop/tick"][-1] == ns
        assert max(m.log_time for m in seen) == ns
    assert len(frames) == TICKS and all(_same(f, syn.frame(k)) for k, f in enumerate(frames))
    assert len([m for m in seen if m.topic == "/loop/tick"]) == TICKS
