"""`groundstation bench`: the flight loop over loopback with its log teed to a live Foxglove
client subscribed to every channel (docs/live.md), beside the same loop without one."""

from __future__ import annotations

from typing import Any

from groundstation.bench.loop_wire import LoopWireResult, measure_loop_wire
from groundstation.bench.table import Row
from groundstation.config import Config, Mission

__all__ = ["live_client_rows"]


class _LiveClient:
    """A Foxglove WebSocket client (`websockets`, subprotocol foxglove.sdk.v1) on a thread:
    subscribes to every channel the server advertises and counts the messages it gets."""

    def __init__(self, url: str) -> None:
        import threading

        self.received = 0
        self._url = url
        self._ws: Any = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-client", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._ws is None:
            raise RuntimeError(f"cannot connect to {url}")

    def _run(self) -> None:
        import json

        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        try:
            protocols = [Subprotocol("foxglove.sdk.v1")]
            with connect(self._url, subprotocols=protocols, max_size=None) as ws:
                self._ws = ws
                self._ready.set()
                for msg in ws:
                    if isinstance(msg, bytes):
                        self.received += 1
                        continue
                    m = json.loads(msg)
                    if m.get("op") == "advertise":
                        subs = [{"id": c["id"], "channelId": c["id"]} for c in m["channels"]]
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        except Exception:  # refused, or the server went away: the count stands
            return
        finally:
            self._ready.set()

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
        self._thread.join(timeout=5.0)


def live_client_rows(
    config: Config, mission: Mission, duration: float, without: LoopWireResult
) -> list[Row]:
    """The 100 Hz loop over loopback with its log teed to a `LiveServer` and a client
    subscribed to every channel, beside `without` (the same loop, no live server)."""
    from groundstation.extras import MissingExtraError, import_extra
    from groundstation.logs.live import LiveServer

    name = "loop tick latency, 100 Hz, live client: p50 / p99"
    try:
        import_extra("websockets", "dev", "the live-client benchmark")
        live = LiveServer("127.0.0.1", 0)
    except MissingExtraError as exc:
        return [(name, "--", "ms", f"skipped: {exc}")]
    try:
        client = _LiveClient(live.url)
        try:
            r = measure_loop_wire(config, mission, 100.0, duration, live=live)
        finally:
            client.close()
    finally:
        live.close()
    return [
        (
            name,
            f"{r.latency_p50 * 1e3:.3f} / {r.latency_p99 * 1e3:.3f}",
            "ms",
            f"a Foxglove client subscribed to every channel ({client.received} messages "
            f"received, {live.dropped} dropped at the queue); without: "
            f"{without.latency_p50 * 1e3:.3f} / {without.latency_p99 * 1e3:.3f} ms",
        )
    ]
