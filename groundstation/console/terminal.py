"""The operator console: a live status panel and single-key commands, off the control loop.

The fly loop calls only two methods, both O(1) and never blocking: `Console.publish` (a
reference swap of the newest `ConsoleStatus`) and `Console.commands` (drains the keys pressed
since the last tick as `OperatorCommand`\\ s). Two daemon threads do the terminal work: a reader
that waits on the keyboard with ``select()`` and never writes (so a stalled terminal cannot
delay the kill key), and a renderer that redraws the panel at `refresh_hz`.

On a tty the console puts stdin in cbreak mode (no line buffering, no echo, no XON/XOFF so
Ctrl-S cannot freeze the console; Ctrl-C still sends SIGINT) and draws on the alternate
screen; `stop` restores both, also when the loop raised (use ``with console:``). When stdin is
not a tty (a pipe) its bytes are read as keys all the same (``printf 'wwr' | ...``); when it
has no file descriptor there are no keys. When stdout is not a tty only new supervisor events
are printed, one per line, without escapes.

Keys and the safety meaning of each command: docs/operator.md. ``python -m
groundstation.console --demo`` runs a fake 100 Hz loop for trying the console and for
tests/groundstation/console/test_console.py."""

from __future__ import annotations

import argparse
import codecs
import math
import os
import select
import sys
import termios
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import IO

import numpy as np

from groundstation.config import SupervisorConfig
from groundstation.console.keys import (
    KEY_LABELS,
    KEYMAP,
    HeldSetpoint,
    OperatorCommand,
    apply_command,
    make_keymap,
    parse_keys,
)
from groundstation.console.panel import EVENT_LINES, ConsoleStatus, format_event, render_panel
from groundstation.flight.failsafe import FailsafeMachine, LinkStatus
from groundstation.loop import WallClock
from groundstation.signals import Setpoint, SystemState
from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import heading


def _fileno(stream: object) -> int | None:
    try:
        return stream.fileno()  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError):
        return None


def _isatty(fd: int | None) -> bool:
    return fd is not None and os.isatty(fd)


class Console:
    """The terminal console (see the module docstring); ``with Console() as c:`` starts and
    always stops it.

    stream_in, stream_out: the keyboard and the screen (default the process's).
    refresh_hz: panel redraws per second.  keymap: key name -> command (`make_keymap`).
    `error` holds an exception that ended the key reader (then no keys arrive: the runner
    should treat it as a lost operator and hold or land).
    """

    def __init__(
        self,
        stream_in: IO | None = None,
        stream_out: IO | None = None,
        refresh_hz: float = 5.0,
        keymap: Mapping[str, OperatorCommand] = KEYMAP,
    ) -> None:
        self._in = sys.stdin if stream_in is None else stream_in
        self._out = sys.stdout if stream_out is None else stream_out
        self.refresh_hz = refresh_hz
        self.keymap = keymap
        self.error: BaseException | None = None
        self._status: ConsoleStatus | None = None
        self._queue: deque[OperatorCommand] = deque()
        self._note = ""
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._saved_tty: list | None = None
        self._in_fd = _fileno(self._in)
        self._out_tty = _isatty(_fileno(self._out))
        self._wake_r, self._wake_w = -1, -1
        self._printed: deque[str] = deque(maxlen=64)

    # --- the loop's side: O(1), never blocks ---------------------------------------------
    def publish(self, status: ConsoleStatus) -> None:
        """Offer the newest status to the panel (a reference swap)."""
        self._status = status

    def commands(self) -> list[OperatorCommand]:
        """The commands typed since the last call, oldest first (drain before arming to
        discard keys pressed during the checks)."""
        q = self._queue
        if not q:
            return []
        out = []
        while q:
            out.append(q.popleft())
        return out

    # --- life cycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Set the tty to cbreak mode (when stdin is one) and start the reader and renderer."""
        if self._threads:
            return
        self._stop.clear()
        if _isatty(self._in_fd):
            assert self._in_fd is not None
            self._saved_tty = termios.tcgetattr(self._in_fd)
            mode = termios.tcgetattr(self._in_fd)
            mode[0] &= ~termios.IXON  # iflag: Ctrl-S must not freeze the console
            mode[3] &= ~(termios.ICANON | termios.ECHO)  # lflag: byte at a time, no echo
            mode[6][termios.VMIN] = 1
            mode[6][termios.VTIME] = 0
            termios.tcsetattr(self._in_fd, termios.TCSANOW, mode)
        if self._out_tty:
            self._write("\x1b[?1049h\x1b[?25l\x1b[2J")  # alternate screen, hide cursor
        self._wake_r, self._wake_w = os.pipe()
        self._threads = [
            threading.Thread(target=self._read_keys, name="console-keys", daemon=True),
            threading.Thread(target=self._draw, name="console-panel", daemon=True),
        ]
        for th in self._threads:
            th.start()

    def stop(self) -> None:
        """Stop the threads and restore the terminal (idempotent)."""
        self._stop.set()
        if self._wake_w >= 0:
            os.write(self._wake_w, b"x")
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads = []
        for fd in (self._wake_r, self._wake_w):
            if fd >= 0:
                os.close(fd)
        self._wake_r = self._wake_w = -1
        try:
            if self._out_tty:
                self._write("\x1b[?25h\x1b[?1049l")  # cursor back, leave the alternate screen
        finally:
            if self._saved_tty is not None and self._in_fd is not None:
                termios.tcsetattr(self._in_fd, termios.TCSADRAIN, self._saved_tty)
                self._saved_tty = None

    def __enter__(self) -> Console:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- the threads -----------------------------------------------------------------------
    def _read_keys(self) -> None:
        fd = self._in_fd
        if fd is None:
            return
        decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        pending = ""
        try:
            while not self._stop.is_set():
                # a cut-off escape sequence waits at most 50 ms for its tail
                timeout = 0.05 if pending else None
                ready, _, _ = select.select([fd, self._wake_r], [], [], timeout)
                if self._wake_r in ready:
                    return
                if not ready:
                    keys, pending = parse_keys(pending, final=True)
                else:
                    data = os.read(fd, 1024)
                    if not data:  # end of input (a pipe closed): no more keys
                        self._note = "input closed: no more keys"
                        return
                    keys, pending = parse_keys(pending + decoder.decode(data))
                for key in keys:
                    self._key(key)
        except BaseException as exc:  # keep the reason for the runner
            self.error = exc
            self._note = f"KEY READER FAILED: {exc!r}"

    def _key(self, key: str) -> None:
        cmd = self.keymap.get(key)
        if cmd is not None:
            self._queue.append(cmd)
            self._note = f"{KEY_LABELS.get(key, key)} -> {cmd.describe()}"
        elif key not in ("\n", "\r"):
            hint = " (kill is shift-K)" if key == "k" else ""
            self._note = f"key {key!r} is not bound{hint}"

    def _draw(self) -> None:
        period = 1.0 / self.refresh_hz
        while not self._stop.wait(period):
            status = self._status
            if status is None:
                continue
            try:
                if self._out_tty:
                    text = render_panel(status, self.keymap, self._note, colour=True)
                    self._write("\x1b[H" + text.replace("\n", "\x1b[K\n") + "\x1b[K\x1b[J")
                else:
                    new = [e for e in status.events if e not in self._printed]
                    self._printed.extend(new)
                    if new:
                        self._write("".join(e + "\n" for e in new))
            except Exception as exc:  # a bad status must not end the panel
                self._write(f"\x1b[H\x1b[2Jconsole: cannot draw: {exc!r}\n")

    def _write(self, text: str) -> None:
        self._out.write(text)
        self._out.flush()


# --- the demo: a fake 100 Hz loop for trying the console and for the terminal test -----------


def run_demo(
    duration: float | None = None,
    rate: float = 100.0,
    refresh_hz: float = 10.0,
    keymap: Mapping[str, OperatorCommand] = KEYMAP,
    out: IO | None = None,
) -> list[str]:
    """Run a fake loop at `rate` Hz with the real `FailsafeMachine` and `apply_command`.

    The bar follows the set-point with a 0.3 s lag; hold, land (descent at 0.15 m/s), abort
    and kill act through the supervisor, and kill "disarms" both fake vehicles at once.  Ends
    on ``quit`` (x), Ctrl-C, or after `duration` s; returns (and prints to `out` after the
    panel closes) the log of commands and the final set-point.
    """
    out = sys.stdout if out is None else out
    clock = WallClock()
    sup = FailsafeMachine(SupervisorConfig())
    operator = HeldSetpoint(Setpoint(0.0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])))
    sp = operator.value
    p, yaw = sp.p.copy(), 0.0
    armed = True
    events: deque[str] = deque(maxlen=EVENT_LINES)
    log: list[str] = []
    costs: deque[float] = deque(maxlen=500)
    p50 = p99 = math.nan
    dt = 1.0 / rate
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    console = Console(refresh_hz=refresh_hz, keymap=keymap)
    k = 0
    with console:
        try:
            while duration is None or clock.now() < duration:
                started = time.perf_counter()
                t = clock.now()
                quit_now = False
                for cmd in console.commands():
                    log.append(f"t={t:.2f} {cmd.describe()}")
                    if cmd.name == "quit":
                        quit_now = True
                        break
                    evs = apply_command(cmd, t, sp, sup, operator)
                    sp = operator.value
                    events.extend(format_event(e) for e in evs)
                if quit_now:
                    break
                n = np.array([math.cos(yaw), math.sin(yaw), 0.0])
                bodies = tuple(BodyPose(b, p.copy(), quat) for b in ("bar", "uav1", "uav2"))
                frame = PoseFrame(k, t, t, bodies)
                up = np.array([0.0, 0.0, 1.0])
                p_uav = np.stack([p - 0.5 * n + up, p + 0.5 * n + up])
                x = SystemState(
                    t, t, p.copy(), np.zeros(3), n, np.zeros(3), p_uav, np.zeros((2, 3)),
                    np.array([yaw, yaw]), np.stack([up, up]),
                )  # fmt: skip
                links = {v: LinkStatus(0.05, 15.8) for v in ("uav1", "uav2")}
                verdict = sup.step(t, frame, x, sp, links)
                events.extend(format_event(e) for e in verdict.events)
                if verdict.disarm and armed:
                    armed = False
                    log.append(f"t={t:.2f} disarm both (kill)")
                target = verdict.setpoint if verdict.setpoint is not None else sp
                if verdict.land or not armed:  # LAND mode / falling: straight down
                    target = replace(target, p=np.array([p[0], p[1], 0.0]))
                if sup.state == "descend" and sup.descent_done(t) and armed:
                    armed = False
                    log.append(f"t={t:.2f} landed, disarm both")
                gain = min(1.0, dt / 0.3)
                p = p + gain * (np.asarray(target.p) - p)
                yaw += gain * math.remainder(heading(target.n) - yaw, 2 * math.pi)
                mode = "LAND" if verdict.land else "STABILIZE"
                link: dict[str, float | str | bool | None] = {
                    "heartbeat_age": 0.05,
                    "loss_ratio": 0.0,
                    "armed": armed,
                }
                link |= {"mode": mode, "battery_voltage": 15.8}
                if k % 50 == 0 and costs:
                    p50, p99 = (float(v) for v in np.percentile(costs, [50, 99]))
                console.publish(
                    ConsoleStatus(
                        t=t,
                        state=sup.state,
                        mission_phase="demo (no vehicles)",
                        mocap_rate=rate,
                        mocap_age=0.0,
                        body_ages={b.name: 0.0 for b in bodies},
                        links={"uav1": link, "uav2": link},
                        bar_position=(float(p[0]), float(p[1]), float(p[2])),
                        bar_yaw=yaw,
                        bar_pitch=0.0,
                        setpoint_position=tuple(float(v) for v in sp.p),  # type: ignore[arg-type]
                        setpoint_yaw=heading(sp.n),
                        position_error=float(np.linalg.norm(p - sp.p)),
                        cable_angles=(0.0, 0.0),
                        integral=(0.0, 0.0),
                        latency_p50=p50,
                        latency_p99=p99,
                        events=tuple(events),
                    )
                )
                costs.append(time.perf_counter() - started)
                k += 1
                time.sleep(max(0.0, k * dt - clock.now()))
        except KeyboardInterrupt:
            log.append("Ctrl-C")
    px, py, pz = map(float, sp.p)
    log.append(
        f"final set-point x {px:+.3f} y {py:+.3f} z {pz:+.3f} m "
        f"yaw {math.degrees(heading(sp.n)):+.1f} deg, state {sup.state}"
    )
    for line in log:
        out.write(f"demo: {line}\n")
    out.flush()
    return log


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m groundstation.console --demo [--duration S] [--refresh-hz HZ] [--step-xy M]
    [--step-z M] [--step-yaw DEG]``."""
    ap = argparse.ArgumentParser(
        prog="python -m groundstation.console",
        description="The operator console on a fake 100 Hz loop, to try the keys and panel.",
        epilog="example:\n  python -m groundstation.console --demo --step-xy 0.05",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--demo", action="store_true", help="run the console on a fake 100 Hz loop")
    ap.add_argument("--duration", type=float, default=None, help="s; default: until x")
    ap.add_argument("--refresh-hz", type=float, default=10.0, help="panel redraws per s")
    ap.add_argument("--step-xy", type=float, default=0.1, help="set-point step in x, y (m)")
    ap.add_argument("--step-z", type=float, default=0.05, help="set-point step in z (m)")
    ap.add_argument("--step-yaw", type=float, default=15.0, help="bar yaw step (deg)")
    args = ap.parse_args(argv)
    if not args.demo:
        ap.print_help()
        return 2
    keymap = make_keymap(args.step_xy, args.step_z, math.radians(args.step_yaw))
    run_demo(args.duration, refresh_hz=args.refresh_hz, keymap=keymap)
    return 0
