"""The live view: the log's channels served to Foxglove over its WebSocket protocol.

`LiveServer` is a sink the `Recorder` tees into: every message the recorder writes to the
MCAP file (same topic, same JSON bytes, same Foxglove or groundstation schema, same log time)
is also offered to the official `foxglove-sdk` WebSocket server, so the Foxglove app shows the
flight live with `configs/foxglove_layout.json` unchanged (docs/live.md).

The loop never waits for it: `publish` is O(1) and never blocks. It drops a message at once
when no client is subscribed to its topic, else puts it on a bounded queue that a server
thread drains into the SDK (which keeps its own bounded backlog per client and drops the
oldest for a slow one); when the queue is full the message is dropped and counted.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

from groundstation.config import ConfigError
from groundstation.extras import MissingExtraError, import_extra

__all__ = [
    "DEFAULT_HOST",
    "LiveEndpoint",
    "LiveServer",
    "LiveTee",
    "RealTimePacer",
    "parse_live",
    "start_live",
]

#: Where the server listens unless a host is given: this machine only.
DEFAULT_HOST = "127.0.0.1"


@dataclass(frozen=True)
class LiveEndpoint:
    """``--live [HOST:]PORT``: where to listen (port 0: a free port)."""

    host: str
    port: int


def parse_live(text: str) -> LiveEndpoint:
    """``PORT`` or ``HOST:PORT`` (``[::1]:PORT`` for IPv6) -> LiveEndpoint; ValueError if bad."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"expected [HOST:]PORT, got {text!r}") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"port {number} is not in 0..65535")
    return LiveEndpoint(host, number)


class _Subscriptions:
    """The SDK's ServerListener: which topics some client is subscribed to (a set of names,
    replaced whole on each change so `publish` reads it without a lock)."""

    def __init__(self) -> None:
        self.topics: frozenset[str] = frozenset()
        self._pairs: set[tuple[int, str]] = set()  # (client id, topic)
        self._lock = threading.Lock()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._pairs.add((client.id, channel.topic))
            self.topics = frozenset(topic for _, topic in self._pairs)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """Also called when a client disconnects."""
        with self._lock:
            self._pairs.discard((client.id, channel.topic))
            self.topics = frozenset(topic for _, topic in self._pairs)


class LiveServer:
    """A Foxglove WebSocket server fed by `publish` (the recorder's tee: `tee`).

    host, port: where to listen (port 0: a free one; `port` is then the bound one).
    queue_size: messages waiting for the server thread before `publish` drops (counted in
        `dropped`).
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = 0,
        queue_size: int = 4096,
        name: str = "groundstation",
    ) -> None:
        foxglove = import_extra("foxglove", "live", "the live view (--live)")
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._subscriptions = _Subscriptions()
        self._server = foxglove.start_server(
            name=name,
            host=host,
            port=port,
            context=self._context,
            server_listener=self._subscriptions,
        )
        self.host = host
        self.port = int(self._server.port)
        self.queue_size = queue_size
        self.published = 0
        self.dropped = 0
        self._queue: queue.SimpleQueue[tuple[str, int, bytes] | None] = queue.SimpleQueue()
        self._channels: dict[str, Any] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="live", daemon=True)
        self._thread.start()

    @property
    def subscribed_topics(self) -> frozenset[str]:
        """Topics some client is subscribed to now."""
        return self._subscriptions.topics

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def add_channel(self, topic: str, schema_name: str, schema: bytes) -> None:
        """Advertise `topic` with its JSON schema (as the log registers it), once."""
        if topic in self._channels:
            return
        fox = self._foxglove
        self._channels[topic] = fox.Channel(
            topic,
            schema=fox.Schema(name=schema_name, encoding="jsonschema", data=schema)
            if schema_name
            else None,
            message_encoding="json",
            context=self._context,
        )

    def publish(self, topic: str, log_ns: int, data: bytes) -> None:
        """Offer one JSON message (log time in ns); never blocks, drops when nobody listens
        or the queue is full."""
        if topic not in self._subscriptions.topics:
            return
        if self._queue.qsize() >= self.queue_size:
            self.dropped += 1
            return
        self.published += 1
        self._queue.put((topic, log_ns, data))

    def tee(self, writer: Any) -> LiveTee:
        """`writer` (an mcap Writer) wrapped so every message it writes is also published."""
        return LiveTee(writer, self)

    def _serve(self) -> None:
        while (item := self._queue.get()) is not None:
            topic, log_ns, data = item
            self._channels[topic].log(data, log_time=log_ns)

    def close(self) -> None:
        """Stop the server thread and the WebSocket server. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._thread.join(timeout=5.0)
        self._server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LiveTee:
    """An mcap `Writer` that also publishes what it writes to a `LiveServer` (the recorder's
    hook: it writes through this instead of the bare writer when a live server is given)."""

    def __init__(self, writer: Any, live: LiveServer) -> None:
        self._writer = writer
        self._live = live
        self._schemas: dict[int, tuple[str, bytes]] = {}
        self._topics: dict[int, str] = {}

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid: int = self._writer.register_schema(name, encoding, data)
        self._schemas[sid] = (name, data)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, **kw: Any) -> int:
        cid: int = self._writer.register_channel(topic, message_encoding, schema_id, **kw)
        self._topics[cid] = topic
        self._live.add_channel(topic, *self._schemas.get(schema_id, ("", b"")))
        return cid

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        self._writer.add_message(channel_id, log_time, data, publish_time, sequence)
        self._live.publish(self._topics[channel_id], log_time, data)

    def __getattr__(self, name: str) -> Any:  # start, finish, ... of the wrapped writer
        return getattr(self._writer, name)


def start_live(endpoint: LiveEndpoint | None, out: TextIO | None = None) -> LiveServer | None:
    """The server ``--live`` asks for, its address printed as one line on `out` (stdout):
    ``live: foxglove websocket ws://HOST:PORT port PORT``; None without ``--live``. A port
    that cannot be bound is a ConfigError naming it."""
    if endpoint is None:
        return None
    try:
        server = LiveServer(endpoint.host, endpoint.port)
    except MissingExtraError:
        raise
    except (OSError, RuntimeError) as exc:
        raise ConfigError(
            f"--live {endpoint.host}:{endpoint.port}: cannot listen ({exc})"
        ) from None
    print(f"live: foxglove websocket {server.url} port {server.port}", file=out or sys.stdout)
    (out or sys.stdout).flush()
    return server


class RealTimePacer:
    """A tick observer that sleeps until wall time catches up with the tick's time, so a
    fast simulation runs at real time (`sim --realtime`, to watch it live)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._offset: float | None = None  # wall time - tick time

    def __call__(self, tick: Any) -> None:
        now = self._clock()
        if self._offset is None:
            self._offset = now - tick.t
            return
        wait = tick.t + self._offset - now
        if wait > 0.0:
            time.sleep(wait)
