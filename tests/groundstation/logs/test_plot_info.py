"""`plot` and `info` on a small synthetic log written by the recorder (known numbers)."""

from __future__ import annotations

import json
import math
import re
import struct
from pathlib import Path

import matplotlib
import numpy as np
import pytest

from tests.support import REPO
from tests.support import recorder_synth as syn

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from groundstation.logs.info import log_info
from groundstation.logs.marks import Mark, log_marks
from groundstation.logs.plot import (
    load_series,
    load_tognon,
    pd_figure,
    plot_log,
    plot_logs,
    tognon_figure,
)
from groundstation.logs.read import LogError
from groundstation.logs.recorder import Recorder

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
    from groundstation.logs.read import read_messages

    layout = json.loads(
        (Path(__file__).resolve().parents[3] / "configs" / "foxglove_layout.json").read_text()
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


# --- the T Fig. 6 style figure, overlays, and phase / supervisor marks ------------------------

T_TICKS = 500  # 5 s at 100 Hz
PITCH_SET, YAW_SET = 0.3926990817, 0.4487989505  # T Table I


def _xyz(a) -> dict:
    return {"x": float(a[0]), "y": float(a[1]), "z": float(a[2])}


def tognon_msg(t: float, scale: float) -> dict:
    """A /tognon record decaying as exp(-t) from `scale` times the errors."""
    e = scale * math.exp(-t)
    return {
        "load": {"position": _xyz([0.3 + e, 0.3, 0.2]), "velocity": _xyz([-e, 0.0, 0.0]),
                 "pitch": PITCH_SET + 0.1 * e, "yaw": YAW_SET + 0.3 * e,
                 "axis": _xyz([0.83, 0.40, -0.38])},
        "setpoint": {"position": _xyz([0.3, 0.3, 0.2]), "pitch": PITCH_SET, "yaw": YAW_SET},
        "position_error": e,
        "attitude_error": 0.4 * e,
        "robots": [_xyz([1.0, 0.6, 1.2]), _xyz([0.0, -0.2, 1.8])],
        "cable_forces": [_xyz([1.2, 1.0, 4.0]), _xyz([-0.8, 0.0, 5.0])],
        "tensions": [4.0 + e, 5.0 - e],
        "internal_force": 1.5 - e,
        "internal_force_set": 1.5,
        "storage": 0.2 * e * e,
    }  # fmt: skip


def write_tognon_log(path: Path, scale: float, events: bool = True) -> Path:
    config = {
        "controller": {"type": "admittance", "admittance": {"internal_force": 1.5}},
        "sim": {"elastic": {"initial": {"position": [0.3 + scale, 0.3, 0.2],
                                        "euler_zyx": [0.0, 0.6, 0.85]}}},
    }  # fmt: skip
    with Recorder(path) as rec:
        rec.write_config(0.0, config)
        for k in range(T_TICKS):
            t = k / 100.0
            if events and k == 200:
                rec.write_event(t, "info", "mission", "phase 2: p*=(4.5, 4.5, 5)")
            if events and k == 300:
                rec.write_event(t, "warning", "hold", "uav2 frame stale")
            rec.write_json("/tognon", t, tognon_msg(t, scale), "groundstation.Tognon")
    return path


@pytest.fixture(scope="module")
def tognon_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("tognon")
    return [
        write_tognon_log(d / f"start{i}.mcap", scale, events=i == 0)
        for i, scale in enumerate((0.3, 0.2, 0.45))
    ]


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def _data_lines(ax) -> list:
    """The plotted series of a panel (not the vertical marks, whose y spans the axes)."""
    return [ln for ln in ax.get_lines() if list(ln.get_ydata()) != [0, 1]]


def _mark_lines(ax) -> list[float]:
    return sorted(
        float(ln.get_xdata()[0]) for ln in ax.get_lines() if list(ln.get_ydata()) == [0, 1]
    )


def test_tognon_series_hold_the_recorded_numbers(tognon_logs: list[Path]) -> None:
    s = load_tognon(tognon_logs[0])
    assert s.t.shape == (T_TICKS,) and s.tensions.shape == (T_TICKS, 2)
    k = 123
    e = 0.3 * math.exp(-1.23)
    assert s.t[k] == pytest.approx(1.23, abs=1e-9)
    assert s.position_error[k] == pytest.approx(e, rel=1e-12)
    assert s.attitude_error[k] == pytest.approx(0.4 * e, rel=1e-12)  # rad, as recorded
    assert s.storage[k] == pytest.approx(0.2 * e * e, rel=1e-12)
    assert np.all(s.internal_force_set == 1.5) and s.internal_force_law == 1.5
    assert s.yaw[k] - s.yaw_set[k] == pytest.approx(0.3 * e, rel=1e-9)
    assert s.label == "start0.mcap: p0=(0.6, 0.3, 0.2) m θ0=34° ψ0=49° t_L=1.5 N"
    assert s.marks == (
        Mark(2.0, "phase", "phase 2: p*=(4.5, 4.5, 5)"),
        Mark(3.0, "hold", "hold: uav2 frame stale"),
    )


def test_plot_of_a_tognon_log_is_the_fig6_figure(tognon_logs: list[Path], tmp_path: Path) -> None:
    out = plot_log(tognon_logs[0], tmp_path / "t.png")  # chosen by the log's content
    assert _png_size(out) == (1300, 1000)
    fig = tognon_figure(tognon_logs[:1])
    try:
        assert len(fig.axes) == 6
        ax_pos, ax_att, ax_v, ax_int, ax_ten, ax_ang = fig.axes
        assert "position error" in ax_pos.get_title() and ax_pos.get_ylabel() == "error (m)"
        assert ax_att.get_ylabel() == "error (deg)" and ax_v.get_ylabel() == "V (J)"
        assert ax_v.get_yscale() == "log"  # V > 0 throughout
        (pos,) = _data_lines(ax_pos)
        assert pos.get_ydata()[0] == pytest.approx(0.3)
        (att,) = _data_lines(ax_att)
        assert att.get_ydata()[0] == pytest.approx(math.degrees(0.12))  # 0.4 * 0.3 rad
        measured, wanted = _data_lines(ax_int)
        assert wanted.get_linestyle() == "--" and np.all(wanted.get_ydata() == 1.5)
        assert measured.get_ydata()[0] == pytest.approx(1.2)
        assert len(_data_lines(ax_ten)) == 2 and len(_data_lines(ax_ang)) == 4
        for ax in fig.axes:  # the phase and the hold on every panel
            assert _mark_lines(ax) == [2.0, 3.0]
        legend = {t.get_text() for t in fig.legends[0].get_texts()}
        assert legend == {"mission phase", "supervisor: hold"}
    finally:
        plt.close(fig)


def test_overlay_of_several_starts_one_colour_each(tognon_logs: list[Path], tmp_path: Path) -> None:
    out = plot_logs(tognon_logs, tmp_path / "overlay.png")
    assert _png_size(out) == (1300, 1000)
    fig = tognon_figure(tognon_logs)
    try:
        lines = _data_lines(fig.axes[0])
        assert [ln.get_ydata()[0] for ln in lines] == pytest.approx([0.3, 0.2, 0.45])
        assert len({ln.get_color() for ln in lines}) == 3
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert [lb.split(":")[0] for lb in labels] == ["start0.mcap", "start1.mcap", "start2.mcap"]
        assert "3 logs" in fig._suptitle.get_text() and "t_L = 1.5 N" in fig._suptitle.get_text()
    finally:
        plt.close(fig)
    with pytest.raises(LogError, match="only logs with /tognon overlay"):
        plot_logs([tognon_logs[0], syn.write_log(tmp_path / "pd.mcap", 50)])
    with pytest.raises(LogError, match="no /tognon"):
        load_tognon(tmp_path / "pd.mcap")


def test_marks_from_events_mission_and_config() -> None:
    events = [
        (1.0, 2, "fly", "armed; mission starts at +3.0 s"),
        (5.0, 3, "hold", "uav2 frame stale"),
        (6.0, 2, "descend", "operator: land (bar to the floor)"),
        (7.0, 4, "land", "uav1 tilt 50 deg"),
        (8.0, 4, "killed", "operator: kill (disarm both)"),
        (8.5, 4, "loop", "deadline"),
        (8.6, 2, "loop", "note"),
    ]
    mission = {
        "duration": 20.0,
        "targets": [{"t": 3.0, "position": [0, 0, 0.4], "direction": [0, 1, 0]},
                    {"t": 63.0, "position": None, "direction": [1, 0, 0]}],
        "disturbances": [{"t": 93.0, "body": "bar", "impulse": [0, 0.4, 0]}],
    }  # fmt: skip
    marks = log_marks(events, mission)
    assert [(m.t, m.kind) for m in marks] == [
        (1.0, "fly"), (5.0, "hold"), (6.0, "descend"), (7.0, "land"), (8.0, "killed"),
        (8.5, "error"), (8.6, "event"), (63.0, "phase"),
    ]  # fmt: skip
    # a flight's /mission: its disturbances never happen (simulation only), so no mark
    assert marks[-1].label == "ψ*=0°"
    sim_events = [(90.0, 2, "mission", "impulse on bar: (0, 0.4, 0) N s")]
    assert log_marks(sim_events)[0].kind == "disturbance"
    # "mission" events are the phases when present: /mission is then not used
    with_phase = log_marks([(4.0, 2, "mission", "phase 1")], mission)
    assert with_phase == (Mark(4.0, "phase", "phase 1"),)
    # neither: the mission file the config names (the paper's experiment)
    from groundstation.config import load_config, to_plain

    config = to_plain(load_config(REPO / "configs" / "paper_experiment.yaml"))
    marks = log_marks([], None, json.loads(json.dumps(config)))
    assert [(m.t, m.kind, m.label) for m in marks] == [
        (60.0, "phase", "ψ*=0°"),
        (70.0, "phase", "p*=(0, 1, 0.5)"),
        (90.0, "disturbance", "impulse bar (0, 0.4, 0) N s"),
        (100.0, "disturbance", "impulse uav1 (0, 1, 0) N s"),
    ]
    assert log_marks([], None, {**config, "mission": "gone.yaml"}) == ()


def test_flight_log_plot_marks_supervisor_events_and_mission_phases(tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    mission = {
        "duration": 4.0,
        "targets": [{"t": 0.0, "position": [0, 0, 0.4], "direction": [0, 1, 0], "euler_zyx": None},
                    {"t": 1.0, "position": None, "direction": [1, 0, 0], "euler_zyx": None},
                    {"t": 2.0, "position": [0, 1, 0.5], "direction": None, "euler_zyx": None},
                    {"t": 50.0, "position": [0, 0, 0.1], "direction": None, "euler_zyx": None}],
        "disturbances": [],
    }  # fmt: skip
    sup = [(150, "warning", "hold"), (170, "info", "fly"), (250, "info", "descend"),
           (300, "error", "land"), (330, "error", "killed")]  # fmt: skip
    with Recorder(path) as rec:
        rec.write_config(0.0, syn.CONFIG)
        rec.write_json("/mission", 0.0, mission, "groundstation.Mission")
        for k in range(400):
            for tick, level, state in sup:
                if k == tick:
                    rec.write_event(syn.loop_time(k), level, state, f"to {state}")
            t = syn.loop_time(k)
            rec.write_frame(t, syn.frame(k))
            for cmd in syn.rc(k):
                rec.write_rc(cmd)
            rec.write_control(t, syn.state(k), syn.setpoint(k), syn.output(k))
    s = load_series(path)
    assert [(m.kind, round(m.t, 4)) for m in s.marks] == sorted(
        [("phase", 1.0), ("phase", 2.0), ("phase", 50.0)]
        + [(st, round(syn.loop_time(k), 4)) for k, _, st in sup],
        key=lambda m: m[1],
    )
    out = plot_log(path, tmp_path / "flight.png")
    assert _png_size(out) == (1300, 1000)
    fig = pd_figure(path)
    try:
        assert len(fig.axes) == 6
        for ax in fig.axes:  # the target at 50 s is past the log's end (4 s): not drawn
            assert len(_mark_lines(ax)) == 7 and ax.get_xlim()[1] < 5.0
        legend = {t.get_text() for t in fig.legends[0].get_texts()}
        assert legend == {"mission phase"} | {f"supervisor: {st}" for _, _, st in sup}
        assert fig.axes[2].get_ylabel() == "PWM (µs)" and fig.axes[0].get_ylabel().endswith(
            "(m, world)"
        )
    finally:
        plt.close(fig)


def test_info_reads_the_mocap_counters_of_either_source(tmp_path: Path) -> None:
    """``/mocap/health`` as each flight source records it: the Qualisys source counts its
    drops as one number (`mocap.qualisys.QualisysStats`), the UDP source by reason
    (`mocap.udp.UdpStats`); `info` reports both (a ``sim --wire`` log is a Qualisys one)."""
    from mocap.qualisys import QualisysStats

    qtm = QualisysStats(1200, 7, 3, 0, 2, 1, 0, True, ("bar", "uav1", "uav2"))
    udp = {"received": 900, "accepted": 880, "dropped": {"nan": 15, "truncated": 5, "source": 0}}
    texts = []
    for name, source in (("qtm", vars(qtm)), ("udp", udp)):
        path = tmp_path / f"{name}.mcap"
        with Recorder(path) as rec:
            health = {"frames": 1190, "timer_ticks": 4, "bad_frames": 1, "rate_limited": 0}
            health |= {"gate": {"jump": 2, "arena": 0}, "source": source}
            rec.write_json("/mocap/health", 1.0, health, "groundstation.MocapHealth")
        texts.append(log_info(path))
    qtm_text, udp_text = texts
    assert "mocap: 1190 frames ticked, 4 timer ticks, 1 bad frames, 0 over the rate" in qtm_text
    assert "  source: frames 1200, dropped 7, skipped 3," in qtm_text
    assert "plausibility: jump 2" in qtm_text
    assert "  source: received 900, accepted 880" in udp_text
    assert "  source dropped: nan 15, truncated 5" in udp_text
