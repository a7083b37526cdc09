"""The operator console: key parsing, the panel, commands through the real supervisor, and the
demo driven by keys in a real pseudo-terminal."""

from __future__ import annotations

import io
import math
import os
import re
import select
import sys
import termios
import time

import numpy as np
import pytest

from groundstation.config import SupervisorConfig
from groundstation.console.keys import (
    KEYMAP,
    HeldSetpoint,
    OperatorCommand,
    apply_command,
    help_lines,
    make_keymap,
    parse_keys,
)
from groundstation.console.panel import ConsoleStatus, format_event, render_panel
from groundstation.console.terminal import Console
from groundstation.flight.failsafe import Event, FailsafeMachine
from groundstation.signals import Setpoint, SystemState
from mocap.frames import BodyPose, PoseFrame
from tests.support.console_pty import PtySession, strip_ansi

HEADER = "groundstation console"


def step(dx: float, dy: float, dz: float) -> OperatorCommand:
    return OperatorCommand("step", (dx, dy, dz))


# --- keys ------------------------------------------------------------------------------------
def test_parse_keys_arrows_letters_and_cut_off_sequences() -> None:
    assert parse_keys("w\x1b[A\x1b[Bx\x1b[C\x1b[D") == (
        ("w", "up", "down", "x", "right", "left"),
        "",
    )
    assert parse_keys("\x1bOA\x1bOD") == (("up", "left"), "")  # application cursor mode
    # a sequence split across two reads waits for its tail
    keys, rest = parse_keys("r\x1b[")
    assert (keys, rest) == (("r",), "\x1b[")
    assert parse_keys(rest + "B") == (("down",), "")
    assert parse_keys("\x1b") == ((), "\x1b")
    assert parse_keys("\x1b", final=True) == (("esc",), "")
    # other sequences and Alt-<key> are consumed whole and bound to nothing
    assert parse_keys("\x1b[5~\x1b[1;5Aw") == (("esc:[5~", "esc:[1;5A", "w"), "")
    assert parse_keys("\x1bw") == (("alt-w",), "")
    assert all(k not in KEYMAP for k in ("esc:[5~", "esc:[1;5A", "alt-w", "esc"))


def test_default_keymap_steps_and_kill_guard() -> None:
    assert KEYMAP["w"] == KEYMAP["up"] == step(0.1, 0.0, 0.0)
    assert KEYMAP["s"] == KEYMAP["down"] == step(-0.1, 0.0, 0.0)
    assert KEYMAP["a"] == KEYMAP["left"] == step(0.0, 0.1, 0.0)
    assert KEYMAP["d"] == KEYMAP["right"] == step(0.0, -0.1, 0.0)
    assert KEYMAP["r"] == step(0.0, 0.0, 0.05)
    assert KEYMAP["f"] == step(0.0, 0.0, -0.05)
    assert KEYMAP["q"] == OperatorCommand("yaw", (math.radians(15.0),))
    assert KEYMAP["e"] == OperatorCommand("yaw", (-math.radians(15.0),))
    names = {k: c.name for k, c in KEYMAP.items() if c.name not in ("step", "yaw")}
    assert names == {
        "h": "hold",
        "m": "resume",
        "l": "land",
        "A": "abort",
        "K": "kill",
        "x": "quit",
    }
    # kill and abort need the shift key: their lower-case letters and space do nothing
    assert "k" not in KEYMAP and " " not in KEYMAP and KEYMAP["a"].name == "step"
    with pytest.raises(TypeError):
        KEYMAP["k"] = OperatorCommand("kill")  # type: ignore[index]


def test_make_keymap_configured_steps_show_in_help() -> None:
    km = make_keymap(step_xy=0.25, step_z=0.02, step_yaw=math.radians(5.0))
    assert km["a"] == step(0.0, 0.25, 0.0)
    assert km["f"] == step(0.0, 0.0, -0.02)
    assert km["e"].value == pytest.approx((-math.radians(5.0),))
    text = "  ".join(help_lines(km))
    for token in ("w/Up x+0.25", "d/Right y-0.25", "r z+0.02", "q yaw+5", "K KILL", "A abort"):
        assert token in text
    assert all(len(line) <= 72 for line in help_lines(km))
    with pytest.raises(ValueError, match="unknown operator command"):
        OperatorCommand("jump")


# --- the panel -------------------------------------------------------------------------------
def make_status(**kw: object) -> ConsoleStatus:
    base = dict(
        t=12.345,
        state="hold",
        mission_phase="waypoint 2/5",
        mocap_rate=100.0,
        mocap_age=0.004,
        body_ages={"bar": 0.004, "uav1": 0.012, "uav2": 0.25},
        links={
            "uav1": {
                "heartbeat_age": 0.2,
                "loss_ratio": 0.012,
                "armed": True,
                "mode": "STABILIZE",
                "battery_voltage": 15.8,
            },
            "uav2": {
                "heartbeat_age": math.inf,
                "loss_ratio": 0.0,
                "armed": False,
                "mode": "LAND",
                "battery_voltage": None,
            },
        },
        bar_position=(0.3, -0.1, 1.05),
        bar_yaw=math.radians(15.0),
        bar_pitch=math.radians(-2.0),
        setpoint_position=(0.25, 0.0, 1.0),
        setpoint_yaw=math.radians(-30.0),
        position_error=0.0123,
        cable_angles=(0.1, 0.2),
        integral=(0.01, -0.02),
        latency_p50=0.00021,
        latency_p99=0.00055,
        deadline_misses=3,
        events=tuple(f"{i:8.2f} hold    event {i}" for i in range(7)),
    )
    base.update(kw)
    return ConsoleStatus(**base)  # type: ignore[arg-type]


def test_render_panel_shows_every_field_in_panel_units() -> None:
    text = render_panel(make_status(), note="w -> x+0.10")
    lines = text.split("\n")
    assert lines[0].startswith(HEADER)
    assert "t    12.35 s" in lines[0] and "state HOLD" in lines[0]
    assert "waypoint 2/5" in lines[0]
    assert "100.0 Hz" in text and "newest   4 ms" in text
    assert "bar 4  uav1 12  uav2 250 ms" in text
    uav1 = next(ln for ln in lines if ln.startswith("uav1 "))
    assert re.search(r"hb +0\.2 s +loss +1\.2 % +ARMED +STABILIZE +15\.80 V", uav1)
    uav2 = next(ln for ln in lines if ln.startswith("uav2 "))
    assert re.search(r"hb +-- s .* disarmed +LAND +-- V", uav2)
    assert "bar      x +0.300  y -0.100  z +1.050 m   yaw  +15.0 deg  pitch  -2.0 deg" in text
    assert "set-pt   x +0.250  y +0.000  z +1.000 m   yaw  -30.0 deg" in text
    # cable angles in degrees: 0.1 rad = 5.7 deg, 0.2 rad = 11.5 deg
    assert "error    0.012 m   cables  5.7 / 11.5 deg   integral +0.010 / -0.020" in text
    assert "p50 0.21 ms  p99 0.55 ms  deadline misses 3" in text
    # the last five events, newest last, then the key help and the note
    ev = [ln for ln in lines if "event" in ln]
    assert [ln.split()[-1] for ln in ev] == ["2", "3", "4", "5", "6"]
    assert lines.index(ev[-1]) < lines.index(next(ln for ln in lines if ln.startswith("keys")))
    assert "K KILL" in text and "l land" in text and "h hold" in text
    assert lines[-1] == ">        w -> x+0.10"
    assert all(len(ln) <= 80 for ln in lines)
    assert "\x1b" not in text
    coloured = render_panel(make_status(state="killed"), colour=True)
    assert "\x1b[1;41mKILLED\x1b[0m" in coloured


def test_render_panel_before_anything_is_known() -> None:
    text = render_panel(ConsoleStatus(t=0.0, state="fly"))
    assert "set-pt   x     --  y     --  z     -- m   yaw     -- deg" in text
    assert "p50   -- ms  p99   -- ms" in text
    # the panel keeps its height whatever the number of events
    assert len(text.split("\n")) == len(render_panel(make_status(links={}, events=())).split("\n"))


# --- commands through the real supervisor ----------------------------------------------------
def _state(p: np.ndarray, t: float) -> tuple[PoseFrame, SystemState]:
    """A valid frame at time `t` with the bar at `p`, level, cables vertical."""
    up, n = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    frame = PoseFrame(0, t, t, tuple(BodyPose(b, p, quat) for b in ("bar", "uav1", "uav2")))
    p_uav = np.stack([p - 0.5 * n + up, p + 0.5 * n + up])
    x = SystemState(
        t, t, p, np.zeros(3), n, np.zeros(3), p_uav, np.zeros((2, 3)), np.zeros(2),
        np.stack([up, up]),
    )  # fmt: skip
    return frame, x


def test_apply_command_moves_setpoint_and_drives_the_supervisor() -> None:
    sup = FailsafeMachine(SupervisorConfig())
    held = HeldSetpoint(Setpoint(0.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])))
    for key in ("w", "w", "up", "r", "a", "q"):
        events = apply_command(KEYMAP[key], 0.5, held.value, sup, held)
        assert events == ()
    sp = held.value
    np.testing.assert_allclose(sp.p, [0.3, 0.1, 1.05], atol=1e-12)
    c, s = math.cos(math.radians(15.0)), math.sin(math.radians(15.0))
    np.testing.assert_allclose(sp.n, [c, s, 0.0], atol=1e-12)
    assert sp.t == 0.5
    sup.step(0.5, *_state(sp.p, 0.5), sp)

    # hold: the supervisor freezes the set-point and the integral; steps are refused
    events = apply_command(KEYMAP["h"], 1.0, sp, sup, held)
    assert events == (Event(1.0, "info", "hold", "operator: hold"),)
    v = sup.step(1.0, *_state(sp.p, 1.0), sp)
    assert (v.state, v.integrate) == ("hold", False)
    np.testing.assert_array_equal(v.setpoint.p, sp.p)
    events = apply_command(KEYMAP["w"], 1.1, sp, sup, held)
    assert held.value is sp and events[0].reason == "operator: x+0.10 refused (hold)"
    events = apply_command(KEYMAP["m"], 1.2, sp, sup, held)
    assert events[0].state == "fly"
    assert sup.step(1.2, *_state(sp.p, 1.2), sp).state == "fly"

    # kill: disarm both on the very next supervisor step
    events = apply_command(KEYMAP["K"], 2.0, sp, sup, held)
    assert [(e.state, e.reason) for e in events] == [("killed", "operator: kill (disarm both)")]
    v = sup.step(2.0, *_state(sp.p, 2.0), sp)
    assert v.disarm and not v.land
    assert format_event(events[0]) == "    2.00 KILLED  operator: kill (disarm both)"
    events = apply_command(KEYMAP["m"], 2.1, sp, sup, held)
    assert events == ()  # no resume after a kill


def test_apply_command_land_and_abort() -> None:
    sp = Setpoint(0.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    held = HeldSetpoint(sp)
    sup = FailsafeMachine(SupervisorConfig(), descent_rate=0.15)
    sup.step(0.5, *_state(sp.p, 0.5), sp)
    events = apply_command(KEYMAP["l"], 1.0, sp, sup, held)
    assert events[0].state == "descend"
    v = sup.step(3.0, *_state(sp.p, 3.0), sp)  # 2 s at 0.15 m/s: z* = 1.0 - 0.3
    assert not v.integrate and v.setpoint.p[2] == pytest.approx(0.7)
    events = apply_command(KEYMAP["A"], 3.5, sp, sup, held)
    assert events[0].reason == "operator: abort (both land now)"
    assert sup.step(3.5, *_state(sp.p, 3.5), sp).land


# --- the console's threads -------------------------------------------------------------------
def _drain(console: Console, count: int, timeout: float = 10.0) -> list[OperatorCommand]:
    got: list[OperatorCommand] = []
    deadline = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < deadline:
        got += console.commands()
        time.sleep(0.01)
    return got


def test_console_reads_keys_from_a_pipe_and_prints_events_plainly() -> None:
    r, w = os.pipe()
    out = io.StringIO()
    with os.fdopen(r, "rb", buffering=0) as fin:
        console = Console(stream_in=fin, stream_out=out, refresh_hz=50.0)
        assert console.commands() == []
        with console:
            os.write(w, b"w\x1b[Ar kK\n")
            got = _drain(console, 4)
            console.publish(make_status(events=("    1.00 hold    operator: hold",)))
            os.close(w)  # end of input: the reader ends, the renderer goes on
            deadline = time.monotonic() + 10.0
            while "operator: hold" not in out.getvalue() and time.monotonic() < deadline:
                time.sleep(0.01)
        assert console.error is None
    assert got == [step(0.1, 0, 0), step(0.1, 0, 0), step(0, 0, 0.05), OperatorCommand("kill")]
    assert out.getvalue() == "    1.00 hold    operator: hold\n"  # once, no escapes


def _read_until(fd: int, marker: bytes, timeout: float = 10.0) -> bytes:
    data = b""
    deadline = time.monotonic() + timeout
    while marker not in data and time.monotonic() < deadline:
        if select.select([fd], [], [], 0.05)[0]:
            data += os.read(fd, 65536)
    return data


def test_console_sets_cbreak_and_restores_the_tty_even_on_error() -> None:
    master, slave = os.openpty()
    before = termios.tcgetattr(slave)
    fin = open(slave, "rb", buffering=0, closefd=False)  # noqa: SIM115
    fout = open(slave, "w", closefd=False)  # noqa: SIM115
    console = Console(stream_in=fin, stream_out=fout, refresh_hz=50.0)
    try:
        with pytest.raises(RuntimeError, match="loop failed"), console:
            mode = termios.tcgetattr(slave)
            assert not mode[3] & (termios.ICANON | termios.ECHO)
            assert not mode[0] & termios.IXON
            assert mode[3] & termios.ISIG  # Ctrl-C still interrupts
            console.publish(make_status())
            os.write(master, b"\x1b[D")
            assert _drain(console, 1) == [step(0.0, 0.1, 0.0)]
            screen = _read_until(master, b"Left -> y+0.10")
            raise RuntimeError("loop failed")
        assert termios.tcgetattr(slave) == before
        screen += _read_until(master, b"\x1b[?1049l")
        text = screen.decode()
        assert text.startswith("\x1b[?1049h") and text.endswith("\x1b[?25h\x1b[?1049l")
        assert "Left -> y+0.10" in text and "state \x1b[33mHOLD\x1b[0m" in text
    finally:
        fin.close()
        fout.close()
        os.close(master)
        os.close(slave)


# --- the real terminal: the demo driven by keys through a pty --------------------------------
def test_demo_in_a_pty_keys_move_the_setpoint_and_kill_disarms() -> None:
    argv = [sys.executable, "-m", "groundstation.console", "--demo", "--refresh-hz", "20"]
    session = PtySession(argv, header=HEADER)
    try:
        session.wait_for(r"set-pt +x \+0\.000 +y \+0\.000 +z \+1\.000 m")
        assert "state FLY" in session.panel() and "K KILL" in session.panel()
        session.send("ww\x1b[Ar")  # w, w, Up arrow: x +0.3 m; r: z +0.05 m
        session.wait_for(r"set-pt +x \+0\.300 +y \+0\.000 +z \+1\.050 m +yaw +\+0\.0 deg")
        session.send("q")
        session.wait_for(r"set-pt +x \+0\.300 +y \+0\.000 +z \+1\.050 m +yaw +\+15\.0 deg")
        session.wait_for(r"bar +x \+0\.300 +y \+0\.000 +z \+1\.050 m +yaw +\+15\.0 deg")
        session.send("h")
        session.wait_for(r"state HOLD")
        session.send("w")
        session.wait_for(r"operator: x\+0\.10 refused \(hold\)")
        session.wait_for(r"set-pt +x \+0\.300 ")
        session.send("m")
        session.wait_for(r"state FLY")
        session.send("k")  # lower-case: not the kill
        session.wait_for(r"key 'k' is not bound \(kill is shift-K\)")
        assert "state FLY" in session.panel()
        session.send("K")
        session.wait_for(r"KILLED +operator: kill \(disarm both\)")
        m = session.wait_for(r"state KILLED.*\n(?:.*\n)*uav1 .* disarmed .*\nuav2 .* disarmed")
        assert m is not None
        session.send("x")
        assert session.wait_exit() == 0
        tail = strip_ansi(session.raw[session.mark :])
        log = [ln for ln in tail.split("\n") if ln.startswith("demo: ")]
        kinds = [ln.split(" ", 2)[2] for ln in log[:-1]]
        assert kinds == [
            *("x+0.10", "x+0.10", "x+0.10", "z+0.05", "yaw+15", "hold", "x+0.10", "resume"),
            *("KILL", "disarm both (kill)", "quit"),
        ]
        assert log[-1] == (
            "demo: final set-point x +0.300 y +0.000 z +1.050 m yaw +15.0 deg, state killed"
        )
        # kill and disarm in the same tick of the fake loop
        t_kill = next(ln for ln in log if ln.endswith(" KILL")).split()[1]
        t_disarm = next(ln for ln in log if ln.endswith("(kill)")).split()[1]
        assert t_kill == t_disarm
        # the terminal is back in its original mode
        assert termios.tcgetattr(session.slave) == session.tty_before
    finally:
        session.close()


def test_vehicle_mode_changes_and_statustext_become_events_once() -> None:
    from groundstation.console.panel import VehicleEvents

    news = VehicleEvents()
    news.update(1.0, "uav1", "STABILIZE", (0, ()))
    news.update(1.1, "uav1", "STABILIZE", (0, ()))
    assert news.events == []  # the first mode seen is no change
    news.update(2.0, "uav1", "LAND", (1, ("Radio Failsafe - Landing",)))
    news.update(2.1, "uav1", "LAND", (1, ("Radio Failsafe - Landing",)))
    news.update(2.2, "uav2", "UNKNOWN", (0, ()))
    lines = [format_event(e) for e in news.events]
    assert lines == [
        "    2.00 UAV1    mode STABILIZE -> LAND",
        "    2.00 UAV1    Radio Failsafe - Landing",
    ]
    # more texts than the link keeps: only the ones not shown yet, newest last
    news.update(3.0, "uav2", "LAND", (12, tuple(f"t{k}" for k in range(4, 12))))
    assert [e.reason for e in news.events[-8:]] == [f"t{k}" for k in range(4, 12)]


def test_phase_table_header_fits_its_rows() -> None:
    from types import SimpleNamespace

    from groundstation.summary import format_phases

    ph = SimpleNamespace(
        start=100.0, end=120.0, sampled_at=119.01, position_error=0.0085,
        attitude_error=0.049, max_cable_angle=0.3134, pwm_min=1457, pwm_max=1629,
        integral=(3.294, 3.296),
    )  # fmt: skip
    text = format_phases([ph, ph], note="estimated bar pose (mocap), over the wire")
    note, head, *rows = text.splitlines()
    assert note == "(estimated bar pose (mocap), over the wire)"
    assert all(len(r) == len(head) <= 80 for r in rows)
    # every title ends over the end of its column's numbers (right-aligned, none cut)
    titles = ["at s", "|p-p*| cm", "|n,n*| deg", "cable deg", "PWM range", "xi1", "xi2"]
    values = ["119.01", "0.85", "2.81", "17.96", "1457-1629", "3.294", "3.296"]
    for title, value in zip(titles, values, strict=True):
        end = head.index(title) + len(title)
        assert rows[0][:end].endswith(value), (title, rows[0])
