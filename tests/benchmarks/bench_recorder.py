"""Recorder cost per loop tick, and log read / replay speed. Reports numbers only.

Run: ``pytest tests/benchmarks/bench_recorder.py -s -m benchmark`` (or run the file).
A tick writes what the loop writes: 3 mocap poses + the frame side message, 3 truth poses,
2 RC commands, /control/state, /loop/tick, and /scene + /tf at 20 Hz (12 messages, 100 Hz).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from groundstation.logs.read import read_messages
from groundstation.logs.recorder import Recorder
from mocap.mcap_source import McapPoseSource
from tests.support import recorder_synth as syn

TICKS = 3000


def _inputs(ticks: int) -> list[tuple]:
    return [
        (
            syn.loop_time(k),
            syn.frame(k),
            syn.truth(k),
            syn.rc(k),
            syn.state(k),
            syn.setpoint(k),
            syn.output(k),
            syn.latency(k),
        )
        for k in range(ticks)
    ]


def recorder_cost(path: Path, threaded: bool, ticks: int = TICKS) -> dict[str, float]:
    """us per tick spent in Recorder calls (inputs prebuilt), by stage, and in close()."""
    data = _inputs(ticks)
    parts = dict.fromkeys(("frame", "truth", "rc", "control", "tick", "scene"), 0.0)
    clock = time.perf_counter
    rec = Recorder(path, threaded=threaded)
    rec.write_config(0.0, syn.CONFIG)
    start = clock()
    for t, frame, truth, rcs, x, sp, out, lat in data:
        a = clock()
        rec.write_frame(t, frame)
        b = clock()
        rec.write_truth(t, truth)
        c = clock()
        for cmd in rcs:
            rec.write_rc(cmd)
        d = clock()
        rec.write_control(t, x, sp, out)
        e = clock()
        rec.write_json(
            "/loop/tick", t, {"latency": lat, "deadline_miss": False}, "groundstation.Tick"
        )
        f = clock()
        rec.write_scene(t, x, sp)
        g = clock()
        for key, dt in zip(parts, (b - a, c - b, d - c, e - d, f - e, g - f), strict=True):
            parts[key] += dt
    hot = clock() - start
    rec.close()
    total = clock() - start
    out = {k: 1e6 * v / ticks for k, v in parts.items()}
    out["hot path"] = 1e6 * hot / ticks
    out["incl. close"] = 1e6 * total / ticks
    return out


def read_speed(path: Path) -> dict[str, float]:
    """Seconds of log per second of wall time: every message decoded; mocap replay frames."""
    duration = syn.loop_time(TICKS - 1)
    a = time.perf_counter()
    n = sum(1 for _ in read_messages(path))
    b = time.perf_counter()
    frames = sum(1 for _ in McapPoseSource(path, syn.BODIES).frames())
    c = time.perf_counter()
    assert frames == TICKS and n > 10 * TICKS
    return {
        "read all (x real time)": duration / (b - a),
        "replay frames (x real time)": duration / (c - b),
    }


@pytest.mark.benchmark
def test_bench_recorder(tmp_path: Path) -> None:
    for threaded in (False, True):
        cost = recorder_cost(tmp_path / f"bench_{threaded}.mcap", threaded)
        print(
            f"\nrecorder threaded={threaded}: "
            + ", ".join(f"{k} {v:.1f} us" for k, v in cost.items())
        )
    size = (tmp_path / "bench_False.mcap").stat().st_size
    print(f"log size {size / 1e6:.2f} MB for {TICKS / 100:.0f} s ({size / TICKS:.0f} B/tick)")
    for k, v in read_speed(tmp_path / "bench_False.mcap").items():
        print(f"{k}: {v:.0f}")


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        test_bench_recorder(Path(d))
