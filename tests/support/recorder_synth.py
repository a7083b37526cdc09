"""A deterministic synthetic flight for the recorder, replay and plot/info tests.

Every record is a pure function of the tick index k, so a child process that is killed and
the test that checks its file generate identical data. Run as a script it writes ticks to
an MCAP file until told to stop (the kill tests): ``python recorder_synth.py FILE MODE``.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from groundstation.logs.recorder import Recorder
from groundstation.signals import ControlOutput, RcCommand, Setpoint, SystemState
from mocap.frames import BodyPose, PoseFrame
from mocap.geometry import quat_from_axis_yaw

BODIES = ("bar", "uav1", "uav2")
RATE = 100.0
ATTACHMENTS = (1.0, -1.0)
CABLE = 1.4
CONFIG = {
    "controller": {"type": "pid", "bar_mass": 0.0, "gains": {"kp": [2.9, 2.9, 1.0], "ki_z": 0.5}},
    "sim": {"bar_mass": 0.33, "seed": 7},
    "mocap": {"source": "sim", "rate": RATE},
}


def loop_time(k: int) -> float:
    """Loop time (s) of tick k: the receive time of frame k."""
    return frame(k).receive_time


def bar_angles(k: int) -> tuple[float, float]:
    """(pitch theta, yaw psi) of the bar at tick k, rad."""
    t = k / RATE
    return 0.05 * math.sin(0.7 * t), 0.3 + 0.2 * math.sin(0.2 * t)


def bar_axis(k: int) -> np.ndarray:
    th, psi = bar_angles(k)
    return np.array([math.cos(th) * math.cos(psi), math.cos(th) * math.sin(psi), math.sin(th)])


def frame(k: int) -> PoseFrame:
    """Frame k: numbers with gaps, irregular capture and receive times; uav2 lost every 50th."""
    capture = k / RATE + 0.003 + 1e-4 * math.sin(1.3 * k)
    receive = capture + 0.007 + 5e-4 * (1.0 + math.sin(2.1 * k))
    bodies = []
    for j, name in enumerate(BODIES):
        if name == "uav2" and k % 50 == 49:
            bodies.append(BodyPose(name, np.full(3, np.nan), np.full(4, np.nan), False))
            continue
        p = np.array([math.sin(0.01 * k + j), math.cos(0.013 * k) / 3.0, 0.4 + j + 1e-3 * k / 7])
        q = np.array([0.1 * math.sin(k), 0.0, 0.2 * math.cos(k), 1.0])
        bodies.append(BodyPose(name, p, q / np.linalg.norm(q)))
    return PoseFrame(1000 + 2 * k + (k // 100), capture, receive, tuple(bodies))


def state(k: int) -> SystemState:
    t = loop_time(k)
    n = bar_axis(k)
    p = np.array([0.01 * math.sin(t), 0.02 * t / 10.0, 0.4 + 0.01 * math.cos(t)])
    ang = (0.1 + 0.02 * math.sin(t), 0.15)
    dirs = np.array([[math.sin(a), 0.0, math.cos(a)] for a in ang])
    p_uav = np.array([p + d * n + CABLE * dirs[i] for i, d in enumerate(ATTACHMENTS)])
    return SystemState(
        t=t,
        capture_time=frame(k).capture_time,
        p=p,
        v=np.array([0.01, 0.0, -0.02]),
        n=n,
        omega=np.array([0.0, 0.0, 0.01]),
        p_uav=p_uav,
        v_uav=np.zeros((2, 3)),
        yaw_uav=np.array([0.0, 0.1]),
        cable_dirs=dirs,
    )


def setpoint(k: int) -> Setpoint:
    n = np.array([0.0, 1.0, 0.0]) if loop_time(k) < 2.0 else np.array([1.0, 0.0, 0.0])
    return Setpoint(loop_time(k), np.array([0.0, 0.0, 0.4]), n)


def output(k: int) -> ControlOutput:
    t = loop_time(k)
    force = np.array([[0.1, -0.2, 16.0 + math.sin(t)], [0.0, 0.3, 16.5]])
    err = np.array([[0.01, 0.02, -0.03], [0.0, -0.01, 0.02]])
    return ControlOutput(t, force, np.array([0.05 * t, -0.02 * t]), err, 0.5 * err)


def rc(k: int) -> tuple[RcCommand, RcCommand]:
    t = loop_time(k)
    out = []
    for i, name in enumerate(("uav1", "uav2")):
        ch = [1500 + (k + 7 * i) % 40, 1490, 1400 + (k // 10) % 300, 1500] + [0] * 4 + [65535] * 10
        out.append(RcCommand(t, name, tuple(ch)))
    return out[0], out[1]


def truth(k: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    s = state(k)
    return {
        "bar": (s.p + 1e-3, quat_from_axis_yaw(s.n)),
        "uav1": (s.p_uav[0], np.array([0.0, 0.0, 0.0, 1.0])),
        "uav2": (s.p_uav[1], np.array([0.0, 0.0, 0.0, 1.0])),
    }


def latency(k: int) -> float:
    """Tick latency (s): 1 ms, with a 6 ms spike every 97th tick (a deadline miss)."""
    return 0.006 if k % 97 == 96 else 0.001 + 1e-5 * (k % 10)


def events(k: int) -> list[tuple[str, str, str]]:
    """(level, name, message) written at tick k."""
    out = []
    if k == 0:
        out.append(("info", "mission", "phase 1: p*=(0,0,0.4) n*=e2"))
    if k == 200:
        out.append(("info", "mission", "phase 2: n*=e1"))
    if k == 300:
        out.append(("warning", "supervisor", "uav2 frame stale: hold"))
    return out


def write_tick(rec: Recorder, k: int) -> None:
    """Everything the loop writes in tick k, in the loop's order."""
    t = loop_time(k)
    if k == 0:
        rec.write_config(t, CONFIG)
    for level, name, message in events(k):
        rec.write_event(t, level, name, message)
    rec.write_frame(t, frame(k))
    rec.write_truth(t, truth(k))
    for cmd in rc(k):
        rec.write_rc(cmd)
    rec.write_control(t, state(k), setpoint(k), output(k), {"tension1": 8.0 + 0.001 * k})
    miss = latency(k) > 0.005
    rec.write_json(
        "/loop/tick", t, {"latency": latency(k), "deadline_miss": miss}, "groundstation.Tick"
    )
    rec.write_scene(t, state(k), setpoint(k), ATTACHMENTS, 2.0)


def write_log(path: Path, ticks: int, **kwargs: object) -> Path:
    with Recorder(path, **kwargs) as rec:
        for k in range(ticks):
            write_tick(rec, k)
    return path


def _child(path: str, mode: str, flush_period: float, writer: str = "inline") -> None:
    """Kill-test child: 'ready' writes to 4.5 s and waits; 'paced' writes at 5x real time,
    printing each tick's loop time, until killed. Chunks are mcap's default 1 MiB (about 4 s
    of this data), so only the recorder's periodic flush bounds the loss. `writer`: the
    Recorder's (with "process", the writer process is this child's own child)."""
    rec = Recorder(Path(path), chunk_size=1 << 20, flush_period=flush_period, writer=writer)
    k = 0
    while True:
        write_tick(rec, k)
        if mode == "paced":
            print(f"{loop_time(k)!r}", flush=True)
            time.sleep(0.002)
        elif loop_time(k) >= 4.5:
            print(f"READY {loop_time(k)!r}", flush=True)
            time.sleep(120.0)
        k += 1


def kill_child(
    path: Path, mode: str, until: float, writer: str = "inline", group: bool = False
) -> float:
    """Run recorder_synth as a child writing `path`; SIGKILL it once it reports loop time
    `until` (`group`: it and every process it started, at once); return the last loop time it
    reported (all of it written before the report)."""
    script = Path(__file__)
    child = subprocess.Popen(
        [sys.executable, str(script), str(path), mode, "1.0", writer],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=group,
    )
    try:
        last = -1.0
        assert child.stdout is not None
        for line in child.stdout:
            last = float(line.split()[-1])
            if last >= until:
                break
        if group:
            os.killpg(child.pid, signal.SIGKILL)
        else:
            os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    return last


if __name__ == "__main__":
    _child(
        sys.argv[1],
        sys.argv[2],
        float(sys.argv[3]) if len(sys.argv) > 3 else 1.0,
        sys.argv[4] if len(sys.argv) > 4 else "inline",
    )
