"""`plot` and `info` on a small synthetic log written by the recorder (known numbers)."""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import recorder_synth as syn

from groundstation.info import log_info
from groundstation.logread import LogError
from groundstation.plot import load_series, plot_log

TICKS = 600  # 6 s at 100 Hz


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return syn.write_log(tmp_path_factory.mktemp("plot") / "synth.mcap", TICKS)


def test_series_hold_the_recorded_numbers(log: Path) -> None:
    s = load_series(log)
    assert s.t.shape == (TICKS,) and s.uav_p.shape == (TICKS, 2, 3)
    k = 321
    th, psi = syn.bar_angles(k)
    assert s.pitch[k] == pytest.approx(th, abs=1e-12) and s.yaw[k] == pytest.approx(psi, abs=1e-12)
    t = syn.loop_time(k)
    assert s.t[k] == pytest.approx(t, abs=1e-9)
    assert s.cable_angle[k, 0] == pytest.approx(0.1 + 0.02 * math.sin(t), abs=1e-12)
    np.testing.assert_allclose(s.integral[k], [0.05 * t, -0.02 * t])
    np.testing.assert_allclose(s.uav_p[k], syn.state(k).p_uav)
    assert s.yaw_set[0] == pytest.approx(math.pi / 2) and s.yaw_set[-1] == 0.0
    assert s.rc["uav2"].shape == (TICKS, 18) and s.rc["uav1"][k, 2] == 1400 + (k // 10) % 300
    assert [(round(e[0], 3), e[2]) for e in s.events] == [
        (round(syn.loop_time(0), 3), "mission"),
        (round(syn.loop_time(200), 3), "mission"),
        (round(syn.loop_time(300), 3), "supervisor"),
    ]


def test_plot_writes_a_png(log: Path, tmp_path: Path) -> None:
    out = plot_log(log, tmp_path / "fig.png")
    head = out.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", head[16:24])
    assert (width, height) == (1300, 1000)  # 13 x 10 in at 100 dpi


def test_info_reports_counts_rates_config_events_latency(log: Path) -> None:
    text = log_info(log)
    assert "(complete)" in text
    dur = syn.loop_time(TICKS - 1) - syn.loop_time(0)
    assert f"duration: {dur:.2f} s" in text
    assert re.search(r"/control/state\s+600\s+100\.0 Hz", text)
    assert re.search(r"/mocap/uav2\s+588\s", text)  # 12 lost frames have no pose
    assert re.search(r"/scene\s+121\s+20\.0 Hz", text)
    assert "true bar mass (kg): 0.33" in text and "ki_z: 0.5" in text
    assert "WARNING supervisor: uav2 frame stale: hold" in text
    lat = np.array([syn.latency(k) for k in range(TICKS)]) * 1e3
    misses = int((lat > 5.0).sum())
    assert misses == 6
    assert f"mean {lat.mean():.3f} ms" in text and f"max {lat.max():.3f} ms" in text
    assert f"deadline misses {misses} (1.00 %)" in text


def test_info_on_a_killed_log_and_errors(log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    text = log_info(cut)
    assert "recovered" in text
    n = int(re.search(r"/control/state\s+(\d+)", text).group(1))
    assert 0 < n < TICKS
    with pytest.raises(LogError, match="not found"):
        log_info(tmp_path / "none.mcap")
    with pytest.raises(LogError, match="not found"):
        plot_log(tmp_path / "none.mcap")


def test_foxglove_layout_plots_resolve_in_a_log(log: Path) -> None:
    """Every message path of configs/foxglove_layout.json names a number the log carries."""
    import json

    from groundstation.logread import read_messages

    layout = json.loads(
        (Path(__file__).resolve().parents[1] / "configs" / "foxglove_layout.json").read_text()
    )
    first: dict[str, dict] = {}
    for topic, _, _, msg in read_messages(log):
        first.setdefault(topic, msg)
    paths = [
        p["value"]
        for k, c in layout["configById"].items()
        if k.startswith("Plot!")
        for p in c["paths"]
    ]
    assert len(paths) >= 15
    for path in paths:
        topic, *fields = re.split(r"\.(?![^\[]*\])", path)
        node = first[topic]
        for part in fields:
            name, *idx = re.split(r"[\[\]]+", part.strip("]"))
            node = node[name]
            for i in idx:
                node = node[int(i)]
        assert isinstance(node, int | float), path
    assert layout["configById"]["RosOut!events"]["topicToRender"] == "/events"
    assert layout["configById"]["3D!scene"]["topics"]["/scene"]["visible"]
