"""The live view: the log's channels over the Foxglove WebSocket protocol (foxglove-sdk),
read by a real `websockets` client speaking the protocol."""

from __future__ import annotations

import asyncio
import json
import re
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from websockets.exceptions import ConnectionClosed  # noqa: E402

from groundstation.logs.live import LiveServer, RealTimePacer, parse_live  # noqa: E402
from groundstation.logs.recorder import Recorder, load_schema  # noqa: E402
from mocap.frames import BodyPose, PoseFrame  # noqa: E402

MESSAGE_DATA = 0x01  # Foxglove WebSocket protocol: binary opcode of a message


def test_parse_live() -> None:
    assert parse_live("8765") == parse_live("127.0.0.1:8765")
    end = parse_live("0.0.0.0:0")
    assert (end.host, end.port) == ("0.0.0.0", 0)
    assert parse_live("[::1]:9000").host == "::1"
    for bad in ("x", "host:", "1:70000"):
        with pytest.raises(ValueError):
            parse_live(bad)


async def _subscribe(
    url: str, topics: set[str], protocols: list[str], timeout: float = 20.0
) -> dict:
    """Connect offering `protocols` (the server picks foxglove.sdk.v1), wait until every topic
    is advertised, subscribe: the socket, channels by topic, topics by subscription id."""
    ws = await websockets.connect(url, subprotocols=protocols, max_size=None)
    assert ws.subprotocol == "foxglove.sdk.v1"
    channels: dict[str, dict] = {}
    deadline = time.monotonic() + timeout
    while not topics <= set(channels):
        msg = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
        if isinstance(msg, str):
            m = json.loads(msg)
            if m["op"] == "advertise":
                channels.update({c["topic"]: c for c in m["channels"]})
    subs = [{"id": k, "channelId": channels[t]["id"]} for k, t in enumerate(sorted(topics))]
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    by_sub = {s["id"]: t for s, t in zip(subs, sorted(topics), strict=True)}
    return {"ws": ws, "channels": channels, "by_sub": by_sub}


async def _receive(session: dict, want: dict[str, int], timeout: float = 60.0) -> dict:
    """Messages per topic (log time ns, JSON) until each topic has `want[topic]` of them."""
    got: dict[str, list[tuple[int, dict]]] = {t: [] for t in want}
    deadline = time.monotonic() + timeout
    while any(len(got[t]) < n for t, n in want.items()):
        msg = await asyncio.wait_for(session["ws"].recv(), max(0.1, deadline - time.monotonic()))
        if isinstance(msg, bytes) and msg[0] == MESSAGE_DATA:
            sub, log_ns = struct.unpack_from("<IQ", msg, 1)
            got[session["by_sub"][sub]].append((log_ns, json.loads(msg[13:])))
    return got


def _validate(session: dict, got: dict) -> None:
    """Each channel advertises the log's schema (same name, same bytes) and each message
    validates against it."""
    for topic, messages in got.items():
        channel = session["channels"][topic]
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        shipped = load_schema(channel["schemaName"])
        assert shipped is not None and json.loads(channel["schema"]) == json.loads(shipped)
        validator = jsonschema.Draft202012Validator(json.loads(shipped))
        for _, m in messages:
            validator.validate(m)


def _frame(k: int) -> PoseFrame:
    q = np.array([0.0, 0.0, 0.0, 1.0])
    bodies = tuple(BodyPose(n, np.array([0.1 * k, 0.0, 1.0]), q) for n in ("bar", "uav1", "uav2"))
    return PoseFrame(k, 0.01 * k, 0.01 * k, bodies)


@pytest.mark.parametrize(
    "protocols",
    [["foxglove.sdk.v1"], ["foxglove.websocket.v1", "foxglove.sdk.v1"]],  # the SDK; the app
)
def test_recorder_tees_into_the_live_server(tmp_path: Path, protocols: list[str]) -> None:
    live = LiveServer("127.0.0.1", 0)
    rec = Recorder(tmp_path / "live.mcap", live=live)

    async def run() -> dict:
        s = await _subscribe(live.url, {"/mocap/bar", "/events"}, protocols)
        await asyncio.sleep(0.3)  # the subscription reaches the server
        for k in range(1, 21):
            rec.write_frame(0.01 * k, _frame(k))
        rec.write_event(0.2, "warning", "supervisor", "hold: mocap stale")
        got = await _receive(s, {"/mocap/bar": 20, "/events": 1}, timeout=10)
        await s["ws"].close()
        _validate(s, got)
        return got

    try:
        got = asyncio.run(run())
    finally:
        rec.close()
        live.close()
    # the same bytes and log times as the log
    assert [t for t, _ in got["/mocap/bar"]] == [round(0.01 * k * 1e9) for k in range(1, 21)]
    assert got["/mocap/bar"][-1][1]["pose"]["position"]["x"] == pytest.approx(2.0)
    assert got["/events"][0][1]["message"] == "hold: mocap stale"
    assert live.dropped == 0 and live.published == 21


def test_publish_never_blocks_and_counts_what_it_drops(tmp_path: Path) -> None:
    """Nobody subscribed: nothing queued. A full queue: dropped and counted, at once."""
    live = LiveServer("127.0.0.1", 0, queue_size=0)
    rec = Recorder(tmp_path / "drop.mcap", live=live)
    try:
        rec.write_frame(0.01, _frame(1))
        assert (live.published, live.dropped) == (0, 0)  # no client: not even queued

        async def run() -> None:
            s = await _subscribe(live.url, {"/mocap/bar"}, ["foxglove.sdk.v1"])
            deadline = time.monotonic() + 5
            while "/mocap/bar" not in live.subscribed_topics and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            started = time.perf_counter()
            for k in range(2, 502):
                rec.write_frame(0.01 * k, _frame(k))
            assert time.perf_counter() - started < 5.0  # (loose: never waits on the client)
            await s["ws"].close()

        asyncio.run(run())
        assert live.dropped == 500 and live.published == 0
    finally:
        rec.close()
        live.close()


def test_realtime_pacer_holds_the_loop_to_wall_time() -> None:
    now = [0.0]
    slept: list[float] = []

    class Tick:
        def __init__(self, t: float) -> None:
            self.t = t

    pacer = RealTimePacer(clock=lambda: now[0])
    import groundstation.logs.live as live_module

    real_sleep = live_module.time.sleep
    live_module.time.sleep = slept.append  # type: ignore[assignment]
    try:
        pacer(Tick(5.0))  # the first tick sets the offset
        now[0] = 0.25
        pacer(Tick(5.5))
        now[0] = 2.0
        pacer(Tick(6.0))  # late: no sleep
    finally:
        live_module.time.sleep = real_sleep
    assert slept == [pytest.approx(0.25)]


def _live_dry_run(tmp_path: Path) -> tuple[dict | None, str]:
    """One `sim --wire --live 127.0.0.1:0` with a Foxglove client on /mocap/bar and /scene:
    (the messages, "") or (None, what the dry run printed) when it ended before the client
    had them (a real-time flight that did not get going on a loaded machine)."""
    log = tmp_path / "wire.mcap"
    argv = [sys.executable, "-m", "groundstation", "sim", "--wire", "--yes", "--duration", "30"]
    argv += ["--log", str(log), "--live", "127.0.0.1:0"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = None
        deadline = time.monotonic() + 60
        assert proc.stdout is not None
        while port is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line, f"exited before serving: {proc.stderr.read() if proc.stderr else ''}"
            m = re.match(r"live: foxglove websocket ws://127\.0\.0\.1:(\d+) port (\d+)$", line)
            if m:
                assert m.group(1) == m.group(2)
                port = int(m.group(2))
        assert port is not None and port > 0

        async def run() -> dict:
            s = await _subscribe(
                f"ws://127.0.0.1:{port}", {"/mocap/bar", "/scene"}, ["foxglove.sdk.v1"]
            )
            got = await _receive(s, {"/mocap/bar": 200, "/scene": 20}, timeout=90)
            await s["ws"].close()
            _validate(s, got)
            return got

        try:
            return asyncio.run(run()), ""
        except ConnectionClosed:
            out, err = proc.communicate(timeout=30)
            return None, out + err
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.mark.slow
@pytest.mark.xdist_group("wire")
def test_sim_wire_serves_the_flight_live(tmp_path: Path) -> None:
    """`sim --wire --live 127.0.0.1:0`: a Foxglove client sees /mocap/bar and /scene live,
    messages valid against the log's schemas. A dry run that ended before the client had
    them (the server closes with it) is tried once more, and its output shown if it fails."""
    got, why = _live_dry_run(tmp_path / "first")
    if got is None:
        got, why2 = _live_dry_run(tmp_path / "again")
        assert got is not None, f"the dry run ended twice under the client:\n{why}\n{why2}"
    bar_times = [t for t, _ in got["/mocap/bar"]]
    assert bar_times == sorted(bar_times)
    scene = got["/scene"][-1][1]
    assert {e["id"] for e in scene["entities"]} >= {"bar"}


def test_a_port_in_use_is_one_line_exit_2(tmp_path: Path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        argv = [sys.executable, "-m", "groundstation", "sim", "--duration", "0.1"]
        argv += ["--log", str(tmp_path / "x.mcap"), "--live", str(port)]
        out = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--live 127.0.0.1:{port}: cannot listen" in lines[0]
    assert not (tmp_path / "x.mcap").exists()


def test_a_vanished_client_costs_nothing(tmp_path: Path) -> None:
    """A client that disappears without a goodbye (its TCP connection aborted) while
    subscribed: writing goes on without waiting, and its subscription is dropped."""
    live = LiveServer("127.0.0.1", 0)
    rec = Recorder(tmp_path / "gone.mcap", live=live)
    try:

        async def run() -> None:
            s = await _subscribe(live.url, {"/mocap/bar"}, ["foxglove.sdk.v1"])
            deadline = time.monotonic() + 5
            while "/mocap/bar" not in live.subscribed_topics and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            assert "/mocap/bar" in live.subscribed_topics
            s["ws"].transport.abort()  # gone: no close frame

        asyncio.run(run())
        started = time.perf_counter()
        for k in range(1, 2001):
            rec.write_frame(0.01 * k, _frame(k))
        assert time.perf_counter() - started < 10.0  # (loose: a blocked write would hang)
        deadline = time.monotonic() + 10
        while live.subscribed_topics and time.monotonic() < deadline:
            time.sleep(0.05)
        assert live.subscribed_topics == frozenset()
    finally:
        rec.close()
        live.close()
